"""rl.family_quality: a policy, its rivals and the references on plants drawn from a family."""
import json
from pathlib import Path

import pytest

from rl.family_quality import FamilyQualityConfig, family_quality, format_family_quality

from .conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]
KEYS = ("walk_rate", "oracle_walk_rate", "io_walk_rate", "clf_qp_walk_rate", "loss_ratio_exact_median",
        "loss_ratio_exact_p90", "peak_torque_ratio_oracle_median", "peak_torque_ratio_oracle_p90",
        "saturated_fraction")


def test_the_family_keys_of_a_policy_and_its_rivals_on_the_same_plants():
    cfg = FamilyQualityConfig(steps=2, perturbed=1, measure_steps=2)
    q = family_quality("scale3", plants=2, plant_seed=3, family="scale=2.5:3.5", against=["scale1.5"], config=cfg)
    for k in KEYS:  # relied on outside the package
        assert k in q, k
    assert set(q["against"]) == {"scale1.5"} and "walk_rate" in q["against"]["scale1.5"]
    assert q["io_walk_rate"] == 0.0 and q["oracle_walk_rate"] == 1.0  # the paper: IO falls at these scales
    assert q["adaptive_io"]["walk_rate"] == 1.0
    assert q["adaptive_io_inertial"]["walk_rate"] == 1.0
    rows = q["rows"]
    assert len(rows) == 2 and all(r["controllers"]["oracle"]["walked"] == [2, 2] for r in rows)
    assert all(r["exact_loss"] is not None for r in rows)  # no lag: the exact correction is defined
    assert 0 < q["loss_ratio_exact_median"] and q["peak_torque_ratio_oracle_median"] > 0
    text = format_family_quality(q)
    assert "adaptive-io" in text and "scale1.5" in text
    # every controller's falls by cause, counted from the rows' stop reasons (the first of each plant not walked)
    assert set(q["fall_causes"]) == set(rows[0]["controllers"])
    for name, causes in q["fall_causes"].items():
        falls = [r["controllers"][name]["stops"][0] for r in rows if not r["controllers"][name]["walks"]]
        assert sum(causes.values()) == len(falls) and all(causes[f] == falls.count(f) for f in falls)
    assert q["fall_causes"]["io"] and q["fall_causes"]["oracle"] == {}  # IO falls at these scales, the oracle not
    assert "falls (the first stop reason" in text
    again = family_quality("scale3", plants=2, plant_seed=3, family="scale=2.5:3.5", against=["scale1.5"],
                           config=cfg, workers=2)
    assert json.dumps(again["rows"]) == json.dumps(rows)  # the same numbers from worker processes


def test_a_lag_shorter_than_the_step_is_walked_at_the_lag():
    from rabbit_hzd.plant import MIN_LAG, parse_plant, parse_plant_family

    assert parse_plant("actuator_lag=0.0004").rk4_step() == 0.0004
    assert parse_plant("actuator_lag=0.005").rk4_step() == 1e-3 == parse_plant("scale=2").rk4_step()
    with pytest.raises(ValueError, match="give 0 for no lag"):
        parse_plant("actuator_lag=1e-9")
    lags = [p.actuator_lag for p in parse_plant_family("actuator_lag=0:0.001").sample(200, 0)]
    assert min(lags) == 0.0 and all(v == 0.0 or v >= MIN_LAG for v in lags)  # drawn below 0.1 ms: none


@pytest.mark.parametrize("kw, match", [(dict(plants=0), "plants"), (dict(plant_seed=-1), "plant_seed"),
                                       (dict(workers=0), "workers"), (dict(against=["scale3"]), "already"),
                                       (dict(against=["sat45"]), "setting"),
                                       (dict(policy="scale3-qp"), "CLF-QP")])
def test_bad_arguments_are_refused(kw, match):
    args = dict(plants=1, plant_seed=0, family="scale=2:3", config=FamilyQualityConfig(steps=1, perturbed=0))
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        family_quality(args.pop("policy", "scale3"), **args)


def test_a_card_without_a_family_needs_one():
    with pytest.raises(ValueError, match="--plant-family"):
        family_quality("scale3", plants=1, plant_seed=0)


def test_cli_family_quality_prints_json_with_the_keys(tmp_path):
    r = run_cli("rl", "quality", "scale3", "--plants", "1", "--plant-seed", "4", "--plant-family", "scale=3",
                "--steps", "1", "--perturbed-starts", "0", "--json", cwd=ROOT)
    assert r.returncode == 0, r.stderr
    q = json.loads(r.stdout)
    assert all(k in q for k in KEYS) and q["plants"] == 1 and "plant 1/1" in r.stderr


def test_a_reference_added_to_a_saved_result_is_the_one_measured_with_it():
    """add_reference walks one more reference on the saved plants and starts: the same rows and keys as a
    measurement with it; a tampered oracle row (another code or plants) is refused, and so is a second add."""
    from rl.family_quality import REFERENCES, add_reference

    fam = "scale=2:3,joint_damping=0:1"
    full = FamilyQualityConfig(steps=2, perturbed=1, measure_steps=2, references=("oracle", "adaptive-io-inertial"))
    part = FamilyQualityConfig(steps=2, perturbed=1, measure_steps=2, references=("oracle",))
    want = family_quality("scale3", plants=1, plant_seed=5, family=fam, config=full)
    saved = family_quality("scale3", plants=1, plant_seed=5, family=fam, config=part)
    got = add_reference(saved, "adaptive-io-inertial")
    assert "adaptive_io_inertial" not in saved  # the saved result is left alone
    assert got["rows"] == want["rows"]  # the same numbers (the controllers in another order)
    assert got["adaptive_io_inertial"] == want["adaptive_io_inertial"]
    assert got["config"]["references"] == ["oracle", "adaptive-io-inertial"]
    with pytest.raises(ValueError, match="measured already"):
        add_reference(got, "adaptive-io-inertial")
    with pytest.raises(ValueError, match="not one of the references"):
        add_reference(saved, "mpc")
    bad = json.loads(json.dumps(saved))
    bad["rows"][0]["controllers"]["oracle"]["walked"] = [1]
    with pytest.raises(ValueError, match="the oracle's walks"):
        add_reference(bad, "adaptive-io-inertial")
    bad = json.loads(json.dumps(saved))
    bad["rows"][0]["exact_loss"] *= 1.01  # the reference the new row's ratio divides by
    with pytest.raises(ValueError, match="held exact correction's loss"):
        add_reference(bad, "adaptive-io-inertial")
    assert "adaptive-io-inertial" in REFERENCES


def test_a_policy_added_to_a_saved_result_is_the_one_measured_against_it():
    """add_against walks one more policy on the saved plants and starts: the same rows and ``against`` keys as
    ``--against`` with it; a second add, a policy of another setting and a tampered oracle row are refused."""
    from rl.family_quality import add_against

    fam = "scale=2:3,joint_damping=0:1"
    cfg = FamilyQualityConfig(steps=2, perturbed=1, measure_steps=2, references=("oracle",))
    want = family_quality("scale3", plants=1, plant_seed=5, family=fam, against=["scale1.5"], config=cfg)
    saved = family_quality("scale3", plants=1, plant_seed=5, family=fam, config=cfg)
    got = add_against(saved, "scale1.5")
    assert saved["against"] == {}  # the saved result is left alone
    assert got["rows"] == want["rows"] and got["against"] == want["against"]
    with pytest.raises(ValueError, match="measured already"):
        add_against(got, "scale1.5")
    with pytest.raises(ValueError, match="setting"):
        add_against(saved, "sat45")  # a 45 N m card against unsaturated walks
    bad = json.loads(json.dumps(saved))
    bad["rows"][0]["controllers"]["oracle"]["walked"] = [1]
    with pytest.raises(ValueError, match="the oracle's walks"):
        add_against(bad, "scale1.5")


def test_stops_added_to_a_result_saved_without_them_are_the_ones_measured_with_it():
    """add_stops walks each controller again from the starts it fell from, on a result saved before rows carried
    stop reasons: the result of a measurement that carried them (every summary's fall causes too); a walk that now
    ends elsewhere is marked and not counted, and other plants, a controller that is none of the result's, a
    policy that does not load and a second call are refused."""
    from rl.family_quality import add_stops

    fam = "scale=2:3,joint_damping=0:1"
    cfg = FamilyQualityConfig(steps=3, perturbed=1, measure_steps=2, references=("oracle", "io", "adaptive-io"))
    want = json.loads(json.dumps(family_quality("scale3", plants=2, plant_seed=5, family=fam, against=["scale1.5"],
                                                config=cfg)))  # as saved
    falls = [(r["index"], n) for r in want["rows"] for n, c in r["controllers"].items() if not c["walks"]]
    assert {"io", "scale1.5"} <= {n for _, n in falls}  # a reference and a policy (loaded by name) walk again
    old = json.loads(json.dumps(want))
    for row in old["rows"]:
        for c in row["controllers"].values():
            del c["stops"]
    for summary in [old, *old["against"].values(), old["adaptive_io"]]:
        del summary["fall_causes"]
    got = add_stops(old, workers=1)
    assert "stops" not in old["rows"][0]["controllers"]["io"]  # the saved result is left alone
    stops_added = got.pop("stops_added")
    assert got == want  # rows, the top level's fall causes and each summary's
    assert stops_added == {"controllers": sorted({n for _, n in falls}), "differ": []}
    with pytest.raises(ValueError, match="carries its stops already"):
        add_stops(dict(got, stops_added=stops_added))
    i, name = next((i, n) for i, n in falls if n == "io")
    bad = json.loads(json.dumps(old))
    bad["rows"][i]["controllers"][name]["walked"][-1] += 1  # saved by other code: it fell a step later
    marked = add_stops(bad)
    entry = marked["rows"][i]["controllers"][name]
    assert marked["stops_added"]["differ"] == [{"plant": i, "controller": name,
                                                "saved": [bad["rows"][i]["controllers"][name]["walked"][-1]],
                                                "now": entry["stops_differ"]["walked"]}]
    assert entry["stops"] == [] and entry["stops_differ"]["stops"]  # kept, not counted
    assert sum(marked["fall_causes"][name].values()) == sum(want["fall_causes"][name].values()) - 1
    for edit, match in ((lambda b: b["rows"][0]["controllers"].update(mpc={"walked": [0], "walks": False}), "mpc"),
                        (lambda b: b["rows"][0].update(plant="scale=2.5"), "drawn now"),
                        (lambda b: b.update(policy="no-such-policy") or b["rows"][0]["controllers"].update(
                            {"no-such-policy": {"walked": [0], "walks": False}}), "no-such-policy")):
        bad = json.loads(json.dumps(old))
        edit(bad)
        with pytest.raises(ValueError, match=match):
            add_stops(bad)


def test_the_gait_oracle_walks_each_plants_own_gait_where_the_oracle_falls_on_the_policys():
    """Issue 42's ceiling: on a plant of issue 27's family where the oracle falls on rl_trajectory1 in its first
    step (friction), the oracle on the plant's own gait (the same request optimized on its model, cached) walks;
    its falls are counted like every controller's."""
    from bezier_gaits.plant_gait import plant_gait, plant_gait_key
    from rabbit_hzd.gait import load_gait

    plant = ("scale=1.02401638122,torso_scale=0.931529530531,femur_scale=0.749512369365,tibia_scale=0.998740951458,"
             "torso_com_shift=-0.00512543665436,payload_mass=3.52714171713,joint_damping=0.595576974401")
    cfg = FamilyQualityConfig(steps=3, perturbed=0, measure_steps=1, references=("oracle",), gait_oracle=True)
    q = family_quality("scale3", plants=1, plant_seed=0, family=plant, config=cfg)
    row = q["rows"][0]["controllers"]
    assert row["oracle"]["walked"] == [0] and row["oracle"]["stops"] == ["friction_cone"]
    assert row["gait-oracle"]["walks"] and q["gait_oracle_walk_rate"] == 1.0 and q["oracle_walk_rate"] == 0.0
    assert q["fall_causes"]["oracle"] == {"friction_cone": 1} and q["fall_causes"]["gait-oracle"] == {}
    from rabbit_hzd.plant import parse_plant

    base, spec = load_gait("rl_trajectory1"), parse_plant(plant)
    from rabbit_hzd.compiled import cache_dir

    cached = cache_dir() / "plant_gaits" / f"rl_trajectory1_{plant_gait_key(base, spec)}.json"
    assert cached.exists()
    own = plant_gait(base, spec)  # from the cache: the same gait, on the plant's model, its request kept
    assert own.params == spec.apply(base.params) and own.spec["speed"] == base.spec["speed"]
    ratio = spec.apply(base.params).total_mass / base.params.total_mass  # a lighter plant: the same bound
    assert ratio < 1 and own.spec["torque_limit"] == base.spec["torque_limit"]
    heavy = parse_plant("scale=2")
    from bezier_gaits.plant_gait import plant_gait_spec

    assert plant_gait_spec(base, heavy).torque_limit == 2 * base.spec["torque_limit"]
    # the gait-oracle added to a saved result (rl.family_quality.add_reference): the rows of the measure with it
    from rl.family_quality import add_reference

    saved = family_quality("scale3", plants=1, plant_seed=0, family=plant,
                           config=FamilyQualityConfig(steps=3, perturbed=0, measure_steps=1, references=("oracle",)))
    got = add_reference(saved, "gait-oracle")
    assert got["rows"][0]["controllers"]["gait-oracle"] == row["gait-oracle"]
    assert got["gait_oracle_walk_rate"] == 1.0 and got["config"]["gait_oracle"] and "gait_oracle_walk_rate" not in saved
    assert got["fall_causes"]["gait-oracle"] == {}
