"""docs/family_gait: the shipped family gait, its page's figures and counts against the gaits and the sweep
files, and the choice rule against the candidates' rows (issue 42, item 1)."""
import csv
import json
import shlex
from pathlib import Path

import numpy as np
import pytest

from bezier_gaits.check import check_gait
from rabbit_hzd.gait import load_gait
from rabbit_lab.pages import read_page, read_tables, render

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _data():
    return json.loads((DOCS / "family_gait.json").read_text())["data"]


def test_the_shipped_family_gait_is_periodic_on_its_model_and_records_its_family():
    from rl.family_quality import UNCERTAIN_ROBOT

    g = load_gait("family_trajectory1")
    assert check_gait(g).passed
    assert g.command.startswith("python -m bezier_gaits optimize") and "--plant-family" in g.command
    words = shlex.split(g.command)
    fam = g.solver["family"]
    assert words[words.index("--plant-family") + 1] == UNCERTAIN_ROBOT
    design = fam["design"]
    assert design["plants"] == int(words[words.index("--family-plants") + 1])
    assert design["rounds"] == int(words[words.index("--family-rounds") + 1])
    assert fam["seed"] == design["seed"] == int(words[words.index("--family-seed") + 1])
    from rl.selection import VALIDATION_SEED

    # neither the first draw nor the pool is the validation or the test plants
    assert not {design["seed"], design["seed"] + 1} & {VALIDATION_SEED, 2027}
    # the plants: the first draw, then each round's additions; the last pool walk fell on none
    rounds = fam["rounds"]
    assert fam["plants"] == len(g.solver["plants"]) == design["plants"] + sum(len(r["added"]) for r in rounds)
    assert list(fam["plant_specs"][design["plants"]:]) == [p for r in rounds for p in r["added"]]
    assert rounds[-1]["pool_falls"] == 0 and not rounds[-1]["added"]
    for p in g.solver["plants"]:  # every plant's own orbit inside the design's margins
        assert p["stance_friction_ratio"] <= g.spec["mu"] + 1e-8
        assert p["impulse_friction_ratio"] <= g.spec["mu"] + 1e-8
        assert p["held_friction_ratio"] <= g.spec["held_torque_mu"] + 1e-8
        assert p["peak_torque"] <= g.spec["torque_limit"] + 1e-6


def test_the_page_is_its_data_and_its_figures_are_the_gaits():
    from rabbit_lab.experiments.family_gait import BASELINE, GAIT, gait_figures

    assert (DOCS / "family_gait.md").read_text() == render(read_page(DOCS / "family_gait.json"))
    data = _data()
    for name in (BASELINE, GAIT):
        now = gait_figures(load_gait(name))
        for key, value in data["figures"][name].items():
            assert now[key] == pytest.approx(value, rel=1e-9), (name, key)


def _counts(path, gait, seed_plants):
    rows = [r for r in csv.DictReader(open(path)) if r["gait"] == gait and r["plant"] in seed_plants]
    return sum(int(r["steps_walked"]) >= int(r["steps"]) for r in rows), len(rows)


def test_every_walk_count_is_counted_from_the_sweep_files():
    from rabbit_hzd.plant import parse_plant_family
    from rabbit_lab.experiments.family_gait import TEST_SEED, _family
    from rl.selection import VALIDATION_SEED

    data = _data()
    seeds = {"validation": VALIDATION_SEED, "test": TEST_SEED}
    for key, walks in data["walks"].items():
        gait, label = key.split("@")
        for kind in ("lag", "rigid"):
            plants = {p.text(scale=False) for p in
                      parse_plant_family(_family(kind == "lag")).sample(data["plants"], seeds[label])}
            walked, n = _counts(DOCS / "family_gait" / f"oracle_{kind}.csv", gait, plants)
            assert walked == walks[kind]["walked"] and n == walks[kind]["plants"] == data["plants"], (key, kind)


def test_the_shipped_settings_are_the_choice_rule_on_the_validation_rows():
    """The rule of section 3 on its rows picks the shipped settings, and the shipped gait is that candidate's gait
    (the whole command is deterministic)."""
    from rabbit_lab.experiments.family_gait import candidate_name, choose

    choice = _data()["choice"]
    assert choice, "the page holds its candidates"
    pick = choose(choice)
    g = load_gait("family_trajectory1")
    design = g.solver["family"]["design"]
    assert (pick["plants"], pick["rounds"], pick["held_torque_mu"]) == (design["plants"], design["rounds"],
                                                                        g.spec["held_torque_mu"])
    cand = load_gait(str(DOCS / "family_gait" / "candidates" /
                         f"{candidate_name(pick['plants'], pick['rounds'], pick['held_torque_mu'])}.json"))
    np.testing.assert_allclose(cand.alpha, g.alpha, rtol=0, atol=1e-12)
    assert cand.solver["family"]["plant_specs"] == g.solver["family"]["plant_specs"]
    tables = read_tables(DOCS / "family_gait.json")
    assert len(next(v for k, v in tables.items() if k.startswith("3."))) == len(choice)


def test_the_margins_hold_the_oracle_on_more_plants_than_one_models_gait():
    """The headline: on the test plants the oracle walks more of the family on the family gait, with the lag and
    without it (the counts themselves are held to the sweep files above)."""
    w = _data()["walks"]
    for kind in ("lag", "rigid"):
        assert w["family_trajectory1@test"][kind]["walked"] > w["rl_trajectory1@test"][kind]["walked"]


def test_the_generator_writes_its_page_at_a_tiny_size(tmp_path):
    from rabbit_lab.experiments.family_gait import main

    assert main(["--docs", str(tmp_path), "--plants", "1", "--steps", "1", "--workers", "1",
                 "--candidates", "1:0:0.35", "--candidate-nodes", "7"]) == 0
    page = read_page(tmp_path / "family_gait.json")
    assert (tmp_path / "family_gait.md").read_text() == render(page)
    assert len(page["data"]["choice"]) == 1
    assert (tmp_path / "family_gait" / "candidates" / "plants1_rounds0_held0.35_nodes7.json").exists()
    (tmp_path / "family_gait.md").write_text("stale")
    assert main(["--docs", str(tmp_path), "--render"]) == 0
    assert (tmp_path / "family_gait.md").read_text() == render(page)
    assert main(["--docs", str(tmp_path), "--candidates", "24"]) == 2
