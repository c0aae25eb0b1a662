"""Section 6 of docs/controllers.md: the torque-limit ladder's smallest walking limit and its 1 N m refinement."""
from rabbit_lab.experiments.controllers import LADDER, fine_limits, ladder_smallest, refined_smallest


def _rows(ctl, walked):
    return [{"controller": ctl, "torque_limit": lim, "steps_completed": n, "stop_reason": "x"}
            for lim, n in walked.items()]


def test_the_smallest_walking_limit_is_the_smallest_rung_walking_fifty_steps():
    rows = _rows("a", {130.0: 49, 140.0: 50, 150.0: 50}) + _rows("b", {130.0: 3, 140.0: 0})
    assert ladder_smallest(rows) == {"a": 140.0, "b": None}


def test_the_refinement_is_every_newton_between_a_rung_and_the_next_below():
    assert fine_limits(140.0) == [131.0 + k for k in range(9)]
    assert fine_limits(155.0) == [151.0, 152.0, 153.0, 154.0]  # 155 is a rung of its own beside 150
    assert fine_limits(50.0) == [46.0, 47.0, 48.0, 49.0]       # and 45
    assert fine_limits(LADDER[0]) == []
    assert all(lim not in LADDER for lim in fine_limits(110.0))


def test_the_refined_limit_is_a_threshold_never_above_the_rung():
    """The smallest newton from which every newton up to the rung walks: a limit that walks below one that
    falls does not count (docs/controllers.md: scale3-qp155c without the rows walks 142, falls at 143)."""
    grid = {"a": 140.0, "b": 140.0, "c": None, "d": 150.0}
    fine = (_rows("a", {139.0: 50, 138.0: 50, 137.0: 50, 136.0: 50, 135.0: 50, 134.0: 50, 133.0: 50, 132.0: 47})
            + _rows("b", {139.0: 12, 138.0: 50})
            + _rows("d", {149.0: 50, 148.0: 50, 147.0: 50, 146.0: 50, 145.0: 50, 144.0: 50, 143.0: 3, 142.0: 50}))
    assert refined_smallest(grid, fine) == {"a": 133.0, "b": 140.0, "c": None, "d": 144.0}
