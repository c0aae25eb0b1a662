"""rabbit_lab.pages: results pages as data, rendered to Markdown; the shipped pages are their data's rendering."""
import json
from pathlib import Path

import numpy as np
import pytest

from rabbit_lab.pages import Page, read_page, read_tables, render

ROOT = Path(__file__).resolve().parents[1]


def _page() -> Page:
    p = Page("A page")
    p += ["intro line", ""]
    p.section("1. First")
    p += ["", "text before the table", ""]
    t = p.table(["name", "RMS ||y||", "peak |u| [N m]"])
    t.row(["io", "1.2e-3", "40.1"], {"rms": np.float64(1.2e-3), "peak": 40.1, "bad": float("nan")})
    t.row(["rl", "(no shipped policy)"])
    p.append("after")
    p.section("Against the paper")
    p += ["", "- a line"]
    return p


def test_render_escapes_bars_and_pads_short_rows():
    md = render(_page().as_dict())
    assert md.splitlines() == [
        "# A page", "", "intro line", "",
        "## 1. First", "", "text before the table", "",
        "| name | RMS \\|\\|y\\|\\| | peak \\|u\\| [N m] |",
        "|---|---|---|",
        "| io | 1.2e-3 | 40.1 |",
        "| rl | (no shipped policy) ||",
        "after",
        "## Against the paper", "", "- a line"]


def test_saved_page_round_trips_and_its_data_is_plain_json(tmp_path):
    page = _page()
    page.data["array"] = np.arange(3)
    page.to_json(tmp_path / "p.json")
    raw = json.loads((tmp_path / "p.json").read_text())
    assert raw["data"] == {"array": [0, 1, 2]}
    row = raw["sections"][1]["blocks"][1]["table"]["rows"][0]
    assert row["data"] == {"rms": 1.2e-3, "peak": 40.1, "bad": None}
    assert render(read_page(tmp_path / "p.json")) == render(page.as_dict())
    tables = read_tables(tmp_path / "p.json")
    assert tables == {"1. First": [{"name": "io", "RMS ||y||": "1.2e-3", "peak |u| [N m]": "40.1"},
                                   {"name": "rl", "RMS ||y||": "(no shipped policy)"}]}


def test_a_row_with_too_many_cells_is_refused():
    t = Page("x").table(["a"])
    with pytest.raises(ValueError, match="2 cells for 1 columns"):
        t.row(["1", "2"])


@pytest.mark.parametrize("text, fragment", [("{nope", "not JSON"), ('{"schema": 1}', "schema 1"),
                                            ("[]", "schema 1")])
def test_a_damaged_page_names_the_file(tmp_path, text, fragment):
    (tmp_path / "p.json").write_text(text)
    with pytest.raises(ValueError, match=fragment) as e:
        read_page(tmp_path / "p.json")
    assert "p.json" in str(e.value)


@pytest.mark.parametrize("name", ["rl_results", "rl_env", "controllers", "plant_families", "family_quality",
                                  "family_gait",
                                  "mujoco_contact", "sim_to_sim", "qp_range"])
def test_the_shipped_pages_are_the_rendering_of_their_data(name):
    assert (ROOT / "docs" / f"{name}.md").read_text() == render(read_page(ROOT / "docs" / f"{name}.json"))


def test_the_controllers_page_is_its_data_and_documents_the_default_rate():
    from rabbit_hzd.clf_qp import ClfQpSettings

    page = read_page(ROOT / "docs" / "controllers.json")
    # the CLF-QP's default rate is the smallest of the sweep at which it walks and tracks
    assert page["data"]["rates_that_track"][0] == ClfQpSettings().rate


def test_the_family_page_rebuilt_from_its_data_is_the_shipped_one():
    """build(..., paper=stored) renders section 4 from the stored results and walks nothing: the shipped page's
    sections are what its own data give (the page's text is a function of its measurements)."""
    from rabbit_lab.experiments import family_quality as fq

    page = read_page(ROOT / "docs" / "family_quality.json")
    d = page["data"]
    rebuilt = fq.build(d["lag"], d["rigid"], ("family_quality/lag.png", "family_quality/rigid.png"),
                       paper=d["paper_tests"])
    shipped = render(page).split("Sections 1 and 2 are")[0]
    assert render(rebuilt.as_dict()).split("Sections 1 and 2 are")[0] == shipped


def test_the_family_pages_falls_by_cause_are_counted_from_its_rows():
    """Every controller's falls on the family page, by the first stop reason of each plant it does not walk,
    counted from the rows' stops (added by --add-stops, each walk again ending where the saved one did); the
    oracle's 24 falls are the friction issue 42 found: 15 stance cones and 9 impulses with the lag, 20 and 4
    without it."""
    import collections

    d = read_page(ROOT / "docs" / "family_quality.json")["data"]
    for key in ("lag", "rigid"):
        q = d[key]
        assert q["stops_added"]["differ"] == []
        for name in q["rows"][0]["controllers"]:
            falls = [r["controllers"][name] for r in q["rows"] if not r["controllers"][name]["walks"]]
            assert all(c["stops"] for c in falls), name  # a fall has its reason
            assert collections.Counter(c["stops"][0] for c in falls) == q["fall_causes"][name], name
    assert d["lag"]["fall_causes"]["oracle"] == {"friction_cone": 15, "inadmissible_impact": 9}
    assert d["rigid"]["fall_causes"]["oracle"] == {"friction_cone": 20, "inadmissible_impact": 4}
    # the gait-oracle (each plant's own gait, added by --add-reference gait-oracle): its rate is its rows', and it is
    # no ceiling: it falls on plants the oracle walks on the policy's gait
    for key in ("lag", "rigid"):
        q = d[key]
        walks = [(r["controllers"]["oracle"]["walks"], r["controllers"]["gait-oracle"]["walks"]) for r in q["rows"]]
        assert q["gait_oracle_walk_rate"] == sum(g for _, g in walks) / len(walks)
        assert any(o and not g for o, g in walks)


def test_the_family_recipe_table_reads_its_runs_and_tolerates_a_partial_measurement(tmp_path):
    """docs/rl_results.md section 11's seeds of recipe ``family``: a seed counts as meeting issue 27's goals only
    with all four family goals and the paper's settings met on the test plants; a seed not measured yet, or
    measured on one family only, is a row with what it has, never an error."""
    import json
    import shutil

    from rabbit_lab.experiments.rl_results import family_recipe_section
    from rabbit_lab.pages import Page

    src = ROOT / "docs" / "rl_runs" / "family" / "family"
    runs = tmp_path / "family"
    for s in ("seed0", "seed1", "seed2"):
        shutil.copytree(src / s, runs / "family" / s, ignore=shutil.ignore_patterns("test.json"))
    good = {"walk_rate_where_oracle_walks": 0.99, "loss_ratio_exact_median": 0.8, "peak_torque_ratio_oracle_p90": 1.1,
            "saturated_fraction": 0.0}
    (runs / "family" / "seed0" / "test.json").write_text(json.dumps({"lag": good, "rigid": good,
                                                                      "paper": {"all_met": True}}))
    (runs / "family" / "seed1" / "test.json").write_text(json.dumps({"lag": good, "paper": None}))
    page = Page("t")
    family_recipe_section(page, runs)
    rows = [r for sec in page.sections for b in sec["blocks"] if "table" in b for r in b["table"].rows
            if "seed" in r["data"]]
    assert [r["data"]["all_met"] for r in rows] == [True, False, False]
    assert page.data["family_recipe"] == {"seeds": 3, "seeds_met": 1}


def test_a_seed_test_of_a_policy_the_family_page_measured_takes_the_pages_rows():
    """``--seed-test`` of a policy on the page (recipe family's seed 0, shipped) walks nothing: its summaries and
    paper's settings are the page's own, so section 11's seed 0 is the page's row."""
    import json

    from rabbit_lab.experiments.family_quality import seed_test

    data = json.loads((ROOT / "docs" / "family_quality.json").read_text())["data"]
    out = seed_test(str(ROOT / "rl" / "policies" / "experiments" / "family.pt"), data)
    assert out["from_page"] == "family" and out["plants"] == 100
    assert out["lag"] == data["lag"]["against"]["family"] and out["rigid"] == data["rigid"]["against"]["family"]
    assert out["paper"] == data["paper_tests"]["rl:family"]


def test_the_qp_range_page_holds_its_goal_as_its_rows_give_it():
    """docs/qp_range.md (issue 42 item 6): every controller walked every setting; a controller meets the goal where
    its RMS is within 1.5 times the reference's at every setting the reference walks, recomputed from the rows;
    the CLF-QP on the estimated mass scale meets it and the RL-enhanced CLF-QP trained at one setting does not."""
    from rabbit_lab.experiments.qp_range import CONTROLLERS, GOAL, REFERENCE

    d = read_page(ROOT / "docs" / "qp_range.json")["data"]
    rows, steps = d["rows"], d["steps"]
    settings = {(r["scale"], r["torque_limit"]) for r in rows}
    assert {r["controller"] for r in rows} == set(CONTROLLERS)
    assert len(rows) == len(CONTROLLERS) * len(settings) == len(CONTROLLERS) * len(d["scales"]) * len(d["limits"])
    ref = {(r["scale"], r["torque_limit"]): r for r in rows if r["controller"] == REFERENCE}
    for name, s in d["summary"].items():
        mine = {(r["scale"], r["torque_limit"]): r for r in rows if r["controller"] == name}
        ok = all(int(mine[k]["steps_walked"]) >= steps
                 and float(mine[k]["rms_tracking_error"]) <= GOAL * float(ref[k]["rms_tracking_error"])
                 for k in settings if int(ref[k]["steps_walked"]) >= steps)
        assert s["goal_met"] == ok, name
    assert d["summary"]["adaptive-clf-qp-contact"]["goal_met"]
    assert not d["summary"]["clf-qp-contact+rl:scale3-qp155cq"]["goal_met"]
    # the family section: each controller's walks and ratios over the plants the reference walks, from its rows
    fam = d["family_rows"]
    assert {r["controller"] for r in fam} == set(CONTROLLERS) and len(fam) == len(CONTROLLERS) * d["family_plants"]
    fref = {r["plant"]: r for r in fam if r["controller"] == REFERENCE}
    walked = [i for i, r in fref.items() if int(r["steps_walked"]) >= steps]
    for name, s in d["family_summary"].items():
        mine = {r["plant"]: r for r in fam if r["controller"] == name}
        ratios = [float(mine[i]["rms_tracking_error"]) / float(fref[i]["rms_tracking_error"]) for i in walked
                  if int(mine[i]["steps_walked"]) >= steps]
        assert (s["walks"], s["of"], s["within_goal"]) == (len(ratios), len(walked), sum(v <= GOAL for v in ratios))
