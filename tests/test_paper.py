"""rabbit_lab.paper: the paper's experiments read back the documented tables and the run logs."""
import json
from pathlib import Path

import numpy as np
import pytest

from rabbit_lab import paper
from rl.policy import load_policy

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "rl_results.json"
PAGE = ROOT / "docs" / "rl_results.md"
RUNS = ROOT / "docs" / "rl_runs"


def test_results_tables_are_read_from_the_pages_data():
    res = paper.read_results(RESULTS)
    rows = [r for title, rs in res.items() if title.startswith("2.") for r in rs]
    assert len(rows) == 10
    row = next(r for r in rows if r["controller"] == "RL-enhanced" and r["scale"] == "1.5"
               and r["torque limit [N m]"] == "none")
    assert set(row) >= {"steps / 200", "RMS ||y|| 10 steps", "peak |u| [N m]", "dominant |λ|"}
    assert float(row["dominant |λ|"]) < 1


@pytest.fixture(scope="module")
def documented_runs():
    """Every run of the paper's figures 2-4, 200 steps each, shared by the tests below."""
    policies: dict = {}
    cases = paper.figure2_cases(1.5) + paper.figure2_cases(3.0) + paper.figure3_cases() + paper.figure4_cases()
    return [(case, paper.run_case(case, policies=policies)) for case in cases]


@pytest.mark.slow
def test_the_documented_numbers_are_what_the_library_computes(documented_runs):
    """The one check of docs/rl_results.md against the runs (the notebooks run short walks in the
    suite): figures 2-4 and the eigenvalue table."""
    results = paper.read_results(RESULTS)
    problems = [p for case, rep in documented_runs for p in paper.compare_with_results(case, rep, results)]
    assert problems == [], problems
    rows = paper.eigenvalue_rows()
    problems = [p for r in rows for p in paper.compare_with_results(r.case, None, results, r.dominant,
                                                                    check_dominant=True)]
    assert problems == [], problems


def test_a_run_agrees_with_the_tables_and_a_changed_table_is_caught(tmp_path, documented_runs):
    case, rep = next((c, r) for c, r in documented_runs if c == paper.figure3_cases()[0])
    assert rep.result.fell  # the original controller at 45 N m: falls after 2 steps
    assert paper.compare_with_results(case, rep, paper.read_results(RESULTS)) == []
    page = json.loads(RESULTS.read_text())
    sec = next(s_ for s_ in page["sections"] if s_["title"].startswith("3."))
    table = next(b["table"] for b in sec["blocks"] if "table" in b)
    row = next(r for r in table["rows"] if r["cells"][0] == "original IO")
    row["cells"][table["columns"].index("steps / 200")] = str(rep.steps_completed + 1)
    doc = tmp_path / "rl_results.json"
    doc.write_text(json.dumps(page))
    problems = paper.compare_with_results(case, rep, paper.read_results(doc))
    assert len(problems) == 1 and "steps / 200" in problems[0]
    missing = paper.Case("x", paper.TRAINING_GAIT, 2.0, None, "io", table_label="original IO")
    assert "not in docs/rl_results.md" in paper.compare_with_results(missing, rep, paper.read_results(RESULTS))[0]


def test_shipped_policies_name_their_run_logs():
    for name in ("scale1.5", "scale3", "sat45"):
        log = paper.read_run_log(paper.run_dir_of(load_policy(name), RUNS))
        assert len(log["step"]) >= 1 and np.all(np.diff(log["step"]) > 0)
        assert log["walked"].max() == 200  # the shipped checkpoint walked 200 steps in training


def test_exact_correction_along_the_orbit_has_the_documented_form():
    corr = paper.correction_along_orbit(load_policy("scale1.5"))
    assert corr["scale"] == 1.5 and corr["gain"].shape == corr["gain_exact"].shape
    # alpha* = (s - 1) (LgLf y)^-1: half the inverse decoupling matrix at s = 1.5
    from rabbit_hzd import IOController
    from rabbit_hzd.gait import load_gait
    ctl = IOController(load_gait(paper.TRAINING_GAIT))
    x = load_gait(paper.TRAINING_GAIT).nodes_x[3]
    LgLf = ctl.evaluate(x)["LgLfy"]
    assert np.allclose(corr["gain_exact"][3], 0.5 * np.linalg.inv(LgLf), rtol=1e-8)


def test_case_lists_match_the_paper():
    assert [c.controller for c in paper.figure2_cases(3.0)] == ["io", "rl", "rl", "oracle"]
    assert paper.figure2_cases(1.5)[2].torque_limit == 105.0
    with pytest.raises(ValueError, match="scale"):
        paper.figure2_cases(2.0)
    assert [c.gait for c in paper.figure4_cases()] == list(paper.UNTRAINED_GAITS)


def test_readme_headline_numbers_are_the_documented_ones():
    readme = (ROOT / "README.md").read_text()
    head = readme.split("## Quick start")[0]
    doc = PAGE.read_text()

    def _section_2():
        return next(t for t in paper.read_results(RESULTS) if t.startswith("2."))
    row = next(r for r in paper.read_results(RESULTS)[_section_2()]
               if r["scale"] == "3.0" and r["controller"] == "RL-enhanced" and r["torque limit [N m]"] == "none")
    assert f"|λ| {row['dominant |λ|']}" in head
    assert f"{float(row['peak |u| [N m]']):.0f} N m" in head
    oracle = next(r for r in paper.read_results(RESULTS)[_section_2()]
                  if r["scale"] == "3.0" and r["controller"] == "oracle" and r["torque limit [N m]"] == "none")
    peak = float(oracle["peak |u| [N m]"])  # printed to 0.1 N m in the table, to 1 N m in the README
    assert any(f"{v:.0f} N m for the oracle" in head for v in (np.floor(peak), np.ceil(peak)))
    lim = next(r for r in paper.read_results(RESULTS)[_section_2()]
               if r["scale"] == "3.0" and r["controller"] == "RL-enhanced" and r["torque limit [N m]"] == "155.0")
    if lim["steps / 200"] == "200":
        assert "limited to 155 N m at test time it keeps walking" in head
        assert f"|λ| {lim['dominant |λ|']}" in head
        assert "scale 3, 155 N m at test time: walks 200 steps" in doc  # built from the row
    else:
        nth = {"0": "first", "1": "second", "2": "third"}[lim["steps / 200"]]
        assert f"falls in its {nth} step ({lim['stop']})" in doc  # the sentence is built from the row
        assert f"falls in its {nth} step" in head
