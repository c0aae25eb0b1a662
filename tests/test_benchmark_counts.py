"""docs/benchmarks.md's counting figures are the counts the benchmarks produce (issue 45).

Field evaluations, controller periods and return-map evaluations do not depend on the machine, only on the
code and the configuration. ``docs/benchmark_counts.json`` holds those of the page's runs, as the benchmarks'
``--counts PATH`` wrote them, with the printed outputs, the CPU and the date (``python scripts/benchmark_counts.py``
runs both and renders the page's two blocks from the JSON). Here: the page's blocks are the stored outputs, every
count is in its row or its line, and the counts are regenerated and compared exactly: the
stance table and the RL path's whole, the 200-step walks for a sample of rows (the whole ladder takes about
15 s of our runs and 40 s of solve_ivp's: the benchmark's own run regenerates those). The pasted sections' counts
are held to fresh runs too: the gait optimizer's iterations, the CLF-QP walk's solves and its solver table's
states, the sweep's grid.
"""
from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
COUNTS = ROOT / "docs" / "benchmark_counts.json"
PAGE = ROOT / "docs" / "benchmarks.md"
WALK_SAMPLE = ("ours RK4 dt=1e-3 (default)", "ours RK4 dt=0.002", "ours DOP853 rtol=1e-05", "ours DOP853 rtol=1e-08")
"""The 200-step rows regenerated here (about 1 s together)."""


def _bench(name: str):
    """``benchmarks/NAME.py`` as a module (the folder is not a package)."""
    folder = str(ROOT / "benchmarks")
    if folder not in sys.path:
        sys.path.insert(0, folder)
    spec = importlib.util.spec_from_file_location(f"_bench_{name}", ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _section(title: str) -> list[str]:
    """The lines of the page's section ``## `python benchmarks/TITLE...```."""
    lines = PAGE.read_text().splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith(f"## `python benchmarks/{title}"))
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")), len(lines))
    return lines[start:end]


def _row_counts(lines: list[str], label: str) -> list[str]:
    """The last cell of every table row of ``lines`` labelled ``label``."""
    return [ln.split()[-1] for ln in lines if ln.strip().startswith(label + "  ")]


@pytest.fixture(scope="module")
def stored() -> dict:
    data = json.loads(COUNTS.read_text())
    for entry in ("simulator", "walking"):
        assert {"command", "cpu", "date", "counts", "output"} <= set(data[entry]), entry
    return data


def _script():
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import benchmark_counts
    finally:
        sys.path.remove(str(ROOT / "scripts"))
    return benchmark_counts


def test_the_pages_blocks_are_the_stored_outputs(stored):
    bc = _script()
    page = PAGE.read_text()
    learners = json.loads((ROOT / "docs" / bc.LEARNERS_JSON).read_text())
    assert bc.render(page, {**stored, "learners": learners}) == page


def _pieces(run: dict) -> list[str]:
    """What the page shows of a stored run: its fenced block, or each of its markdown tables."""
    if run["shown"] == "block":
        return [f"```\n{run['output']}```\n"]
    import re

    return re.findall(r"(?:^\|.*\n)+", run["output"], re.M)


def test_every_block_table_and_quoted_last_line_of_the_page_is_a_stored_run():
    """Issue 45, item 2: each section's code blocks and markdown tables are stored runs' outputs (each shown once, in
    the stored order), every last line its prose quotes (in backticks, or an indented line) is a stored run's or a
    quoted one's, and every stored run names its date, CPU and source, its date on its machine line where it has one."""
    import re

    bc = _script()
    stored = json.loads(COUNTS.read_text())
    page = PAGE.read_text()
    assert set(stored["sections"]) == set(bc.SECTIONS)
    learners = bc.learners_table(json.loads((ROOT / "docs" / bc.LEARNERS_JSON).read_text()))
    for entry, data in stored["sections"].items():
        s, e = bc.section_span(page, entry)
        body = page[s:e]
        pieces = [p for r in data["runs"] for p in _pieces(r)]
        assert data["runs"] or entry == "rl_learners", entry
        for r in data["runs"]:
            assert {"date", "cpu", "source", "shown", "output"} <= set(r) and r["shown"] in ("block", "tables"), entry
            first = r["output"].splitlines()[0]
            if first.startswith("machine: "):
                assert bc.machine_of(r["output"]) == (r["cpu"], r["date"]), entry
        at = [body.index(p) for p in pieces]
        assert at == sorted(at) and all(body.count(p) == 1 for p in pieces), entry
        rest = body
        for p in pieces + ([learners] if entry == "rl_learners" else []):
            rest = rest.replace(p, "")
        assert "```" not in rest, (entry, "a code block no stored run printed")
        assert not re.search(r"^\|", rest, re.M), (entry, "a table no stored run printed")
        lines = {ln for r in data["runs"] for ln in bc.run_last_lines(r)} | {q["line"] for q in data["quoted"]}
        quoted = [" ".join(m.split()) for m in re.findall(r"`([^`]+)`", rest) if bc.is_last_line(m)]
        quoted += [m.strip() for m in re.findall(r"^    (\S.*)$", rest, re.M) if bc.is_last_line(m)]
        for line in quoted:
            assert line in lines, (entry, line)
        for q in data["quoted"]:  # and every stored quote is on the page
            assert q["line"] in quoted and {"date", "note"} <= set(q), (entry, q["line"])
            if "of_run" in q:  # a quote of a stored run's last line (its output a table): that run's day
                assert data["runs"][q["of_run"]]["date"] == q["date"], (entry, q["line"])


def test_each_sections_summary_is_its_runs_ranges():
    """Each section ends in its run summary: the dates of its stored runs and the range of each of its ratios over
    them, rendered from the JSON (the runs' last lines), so a ratio's band on the page is what was measured."""
    bc = _script()
    stored = json.loads(COUNTS.read_text())
    page = PAGE.read_text()
    for entry, data in stored["sections"].items():
        s, e = bc.section_span(page, entry)
        text = bc.summary(entry, data)
        assert text in page[s:e], entry
        values = [bc.last_line_values(ln) for r in data["runs"] for ln in bc.run_last_lines(r)]
        values += [bc.last_line_values(q["line"]) for q in data["quoted"] if "command" not in q]
        for key in bc.SECTIONS[entry][3]:
            got = [v[key] for v in values if key in v]
            assert got, (entry, key)
            lo, hi = min(got), max(got)
            want = f"`{key}` {lo:g}-{hi:g} ({len(got)} runs)" if lo != hi else f"`{key}` {lo:g} ("
            assert want in text, (entry, key)


def test_a_run_added_to_a_section_is_stored_and_shown_before_its_summary(tmp_path):
    """``--entry NAME``'s bookkeeping (:func:`add_run`): the new run is the section's last, its block comes after the
    stored ones and before the summary, which counts it; a run without its machine line is refused."""
    bc = _script()
    stored = json.loads(COUNTS.read_text())
    page = PAGE.read_text()
    out = ("machine: Test CPU, 4 CPUs; 2031-01-02 10:00 UTC; Python 3.x, numpy 2.x\n"
           "mujoco_ratio=9.5 mujoco_python_ratio=1\n")
    ratios = [bc.last_line_values(ln)["mujoco_ratio"] for r in stored["sections"]["mujoco"]["runs"]
              for ln in bc.run_last_lines(r)] + [bc.last_line_values(q["line"])["mujoco_ratio"]
                                                  for q in stored["sections"]["mujoco"]["quoted"]]
    new = bc.add_run(page, stored, "mujoco", out, "a test")
    run = stored["sections"]["mujoco"]["runs"][-1]
    assert (run["date"], run["cpu"], run["output"]) == ("2031-01-02", "Test CPU", out)
    new = bc.render(new, stored)
    s, e = bc.section_span(new, "mujoco")
    body = new[s:e]
    assert body.index("```\n" + out + "```") < body.index("<!-- runs:mujoco -->")
    assert f"`mujoco_ratio` {min(ratios):g}-9.5 ({len(ratios) + 1} runs)" in body and "2026-12-25 to 2031-01-02" in body
    with pytest.raises(SystemExit, match="machine line"):
        bc.add_run(page, stored, "mujoco", "mujoco_ratio=1\n", "a test")


def test_the_page_shows_every_stored_count(stored):
    sim = _section("bench_simulator.py")
    for label, n in stored["simulator"]["counts"]["stance_f_evals"].items():
        assert _row_counts(sim, label) == [str(n)], label
    walk = _section("bench_walking.py")
    counts = stored["walking"]["counts"]
    for label, n in counts["walk200_f_evals"].items():
        assert _row_counts(walk, label) == [str(n)], label
    rl_start = next(i for i, ln in enumerate(walk) if ln.startswith("the RL environment's path"))
    rl_table = walk[rl_start:walk.index("", rl_start)]
    for label, n in counts["rl_path_f_evals"].items():
        assert _row_counts(rl_table, label) == [str(n)], label
    text = "\n".join(walk)
    assert f"{counts['hook_periods']} controller periods" in text
    assert f"20 steps, {counts['rl_path_periods']} periods;" in text
    assert f"{counts['poincare_evaluations']} return-map evaluations" in text
    # each section names the run its counts come from
    for entry, lines in (("simulator", sim), ("walking", walk)):
        assert stored[entry]["date"] in "\n".join(lines), entry


def test_the_stance_table_counts_regenerate_exactly(stored):
    from rabbit_hzd import RabbitModel, RabbitParams

    counts = _bench("bench_simulator").stance_counts(RabbitModel(RabbitParams()))
    assert counts == stored["simulator"]["counts"]["stance_f_evals"]


def test_the_walking_counts_regenerate_exactly(stored):
    want = stored["walking"]["counts"]
    got = _bench("bench_walking").count_figures(walk_rows=WALK_SAMPLE)
    assert got["walk200_f_evals"] == {k: want["walk200_f_evals"][k] for k in WALK_SAMPLE}
    for key in ("hook_periods", "rl_path_periods", "rl_path_f_evals", "poincare_evaluations"):
        assert got[key] == want[key], key


def test_the_gait_optimizer_sections_counts_are_the_solves_and_the_shipped_family_gait():
    """bench_gait_optimizer's section (a pasted output): the nominal gait's IPOPT iterations are a fresh solve's
    (IPOPT is deterministic here), and the family row's plants and last-solve iterations are those recorded in
    ``family_trajectory1``, which its command made."""
    import re

    from bezier_gaits.optimizer import GaitSpec, optimize_gait
    from rabbit_hzd.gait import load_gait

    text = "\n".join(_section("bench_gait_optimizer.py"))
    nominal = int(re.search(r"  IPOPT iterations: (\d+) \(all runs: \[(\d+)\]\)", text).group(1))
    assert nominal == optimize_gait(GaitSpec(speed=0.75, nodes=21)).solver["iterations"]
    fam = load_gait("family_trajectory1").solver
    first, last = (int(v) for v in re.search(r"(\d+) plants first, (\d+) at the end", text).groups())
    assert (first, last) == (fam["family"]["design"]["plants"], fam["family"]["plants"])
    assert int(re.search(r"IPOPT iterations \(last solve\): (\d+)", text).group(1)) == fam["iterations"]
    assert f"{len(fam['family']['rounds'])} solve(s)" in text


def test_the_clf_qp_sections_counts_are_a_fresh_walks_and_its_state_set():
    """bench_clf_qp's section (a pasted output): the 200-step compiled CLF-QP walk's solves, failed and relaxed
    solves (counted in C, the same on any machine) and the solver table's number of states are what the benchmark's
    own functions give now."""
    import re

    from rabbit_hzd.gait import load_gait

    bench = _bench("bench_clf_qp")
    gait = load_gait(bench.GAIT)
    text = "\n".join(_section("bench_clf_qp.py"))
    row = next(ln for ln in text.splitlines() if ln.startswith("| CLF-QP, compiled loop"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    solves, failed, relaxed = (int(c.replace(" ", "")) for c in cells[3:6])
    stats = bench.walking(gait, 200, 1, python=False)["stats"]
    assert (solves, failed, relaxed) == (stats["solves"], stats["failed"], stats["relaxed"])
    states = {int(n) for n in re.findall(r"\| (?:goldfarb-idnani|daqp|qpoases|osqp|proxqp) \| [^|]+ \| [^|]+ \| "
                                         r"[^|]+ \| \d+ / (\d+) \|", text)}
    assert states == {len(bench.sample_states(gait))} == {868}
    assert "solved at 868 states" in text and f"{solves:,}".replace(",", " ") in text  # the prose's figures


def test_the_sweep_sections_run_count_is_the_benchmarks_grid():
    """bench_sweep's section: every block and the prose count the grid the benchmark builds (48 runs of 50 steps)."""
    import re

    grid = _bench("bench_sweep").grid()
    text = "\n".join(_section("bench_sweep.py"))
    counts = {int(n) for n in re.findall(r"(\d+) runs of 50 steps", text)} | {
        int(n) for n in re.findall(r"A fixed (\d+)-run grid", text)}
    assert counts == {len(grid)} and {t.steps for t in grid} == {50}


def test_the_rl_env_sections_impact_counts_are_a_fresh_loops():
    """bench_rl_env's section (pasted outputs): the impacts of its timed loops (400 periods of the zero action at
    scale 1.5 from reset(seed=0), at 10 ms and 2 ms) are what the same loop of the environment counts now."""
    import numpy as np

    from rl.rabbit_env import RabbitIOEnv

    text = _section("bench_rl_env.py")
    for label, period in (("10ms", 0.01), ("2ms", 0.002)):
        shown = {int(ln.split()[-1]) for ln in text if ln.strip().startswith(label + " ")}
        env = RabbitIOEnv(scale=1.5, agent_period=period, episode="walk", max_steps=10_000, init_noise=0.0)
        env.reset(seed=0)
        for _ in range(400):
            env.step(np.zeros(20, np.float32))
        assert shown == {env._stepper.steps}, (label, shown, env._stepper.steps)


def test_every_timing_section_names_its_cpu_and_date():
    """Issue 45, item 3: each section of docs/benchmarks.md names the CPU its tables ran on and their date (in its
    prose, or in a block's machine line, benchmarks/_timing.py's machine_line)."""
    import re

    lines = PAGE.read_text().splitlines()
    heads = [i for i, ln in enumerate(lines) if ln.startswith("## `python benchmarks/")]
    assert len(heads) >= 11
    for k, start in enumerate(heads):
        text = "\n".join(lines[start:heads[k + 1] if k + 1 < len(heads) else len(lines)])
        assert re.search(r"20\d\d-\d\d-\d\d", text), lines[start]
        assert "AMD EPYC" in text or re.search(r"^machine: .+ CPUs; ", text, re.M), lines[start]
