"""docs/family_robust.md: issue 42's goals for the family-robust seeds, rendered from saved results and held to them."""
import json
from pathlib import Path

from rabbit_lab.experiments.family_robust import NON_LEARNING, RUNS, best_non_learning, build_page, goals
from rabbit_lab.pages import read_page, render

DOCS = Path(__file__).resolve().parents[1] / "docs"


def _result(policy="p", walk=1.0, loss=0.5, peak=1.1, adaptive=None, io=0.0):
    adaptive = adaptive or {}
    q = {"policy": policy, "walk_rate": walk, "loss_ratio_exact_median": loss, "peak_torque_ratio_oracle_p90": peak,
         "oracle_walk_rate": 1.0, "io_walk_rate": io, "clf_qp_walk_rate": 0.0, "fall_causes": {}, "against": {}}
    for key in ("adaptive_io", "adaptive_io_damping", "adaptive_io_inertial", "adaptive_io_inertial_s2"):
        q[key] = {"walk_rate": 0.5, "loss_ratio_exact_median": 1.0, "peak_torque_ratio_oracle_p90": 1.0,
                  **adaptive.get(key, {})}
    return q


def test_the_rival_is_the_best_walker_that_does_not_learn_ties_to_the_lower_loss():
    lag = _result(adaptive={"adaptive_io_damping": {"walk_rate": 0.97}, "adaptive_io_inertial": {"walk_rate": 0.97}})
    rigid = _result(adaptive={"adaptive_io_damping": {"loss_ratio_exact_median": 2.0},
                              "adaptive_io_inertial": {"loss_ratio_exact_median": 1.5}})
    assert best_non_learning(lag, rigid) == "adaptive-io-inertial"
    assert "oracle" not in NON_LEARNING  # it is given each plant's model
    g = goals(lag, rigid, "p")
    assert g["rival"] == "adaptive-io-inertial" and g["checks"] == {
        "walks_99": True, "walks_as_rival": True, "loss_0.8_rival": True, "peak_p90_rival": False}
    assert not g["met"]  # the peak p90 1.1 is above the rival's 1.0
    assert goals(lag, _result(loss=1.3), "p")["checks"]["loss_0.8_rival"] is False  # 1.3 > 0.8 x 1.5 (rival's)


def test_the_page_is_its_saved_results_rendered():
    saved = read_page(DOCS / "family_robust.json")
    assert render(saved) == (DOCS / "family_robust.md").read_text()
    fresh = build_page(DOCS).as_dict()
    strip = [s for s in fresh["sections"]]
    assert [s["title"] for s in strip] == [s["title"] for s in saved["sections"]]
    assert fresh["data"]["goals"] == saved["data"]["goals"]


def test_the_saved_results_count_their_rows():
    """Every walk rate and fall count of the saved results is its rows'; on the robust gait the oracle walks every
    test plant, with the lag."""
    folder = DOCS / RUNS
    lag = json.loads((folder / "test100.json").read_text())
    rigid = json.loads((folder / "rigid100.json").read_text())
    for q in (lag, rigid):
        rows = q["rows"]
        assert q["plants"] == len(rows) == 100 and q["plant_seed"] == 2027
        assert q["setting"]["gait"] == "family_trajectory1"
        for name, causes in q["fall_causes"].items():
            walks = [r["controllers"][name]["walks"] for r in rows]
            assert sum(causes.values()) == walks.count(False), name
        assert q["walk_rate"] == sum(r["controllers"][q["policy"]]["walks"] for r in rows) / 100
        for name, s in q.get("against", {}).items():
            assert s["walk_rate"] == sum(r["controllers"][name]["walks"] for r in rows) / 100
    assert all(r["controllers"]["oracle"]["walks"] for r in lag["rows"])
    assert all("actuator_lag" not in r["plant"] for r in rigid["rows"])  # lag 0: not printed
    assert [r["plant"].split(",actuator_lag")[0] for r in lag["rows"]] == [r["plant"] for r in rigid["rows"]]
