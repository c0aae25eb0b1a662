"""Bad and edge inputs on the newest surfaces (issue 20): one row each, run in-process.

A row is (id, call, expected exit code, a fragment of the one-line message, files that must be
unchanged afterwards).  ``call(tmp)`` runs a command line (``main(argv)`` of a CLI, so no
interpreter start-up per row) or a library call, inside a scratch directory ``tmp`` prepared by
the row's own ``setup``; a library call "exits" 2 when it raises the documented error type.
Later surfaces add rows here.
"""
from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

from rl.policy import POLICY_DIR, PolicyError, load_policy

ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------ helpers
def _rl(*argv: str) -> int:
    from rl.__main__ import main

    return main(list(argv))


def _sim(*argv: str) -> int:
    from rabbit_lab.cli import main

    try:
        return main(list(argv))
    except SystemExit as exc:  # argparse and the policy loader exit
        return int(exc.code) if isinstance(exc.code, int) else 2


def _train_env(t: Path, env_kwargs: str) -> int:
    """``rl train`` of RabbitIO-v0 with these environment arguments (JSON), 10 steps into ``t/r``."""
    return _rl("train", "--no-recipe", "--env", "RabbitIO-v0", "--env-kwargs", env_kwargs, "--steps", "10",
               "--out", str(t / "r"))


def _poincare(*argv: str) -> int:
    from rabbit_lab.cli import poincare_main as main

    try:
        return main(list(argv))
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else 2


def _ship(*argv: str) -> int:
    import importlib.util

    spec = importlib.util.spec_from_file_location("train_rabbit_policies",
                                                  ROOT / "scripts" / "train_rabbit_policies.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    try:
        return mod.main(list(argv))
    except SystemExit as exc:
        if isinstance(exc.code, str):
            print(exc.code)
            return 2
        return int(exc.code or 0)


def _policy_copy(tmp: Path, name: str = "scale3", card=None, tensors=None) -> Path:
    """A copy of a shipped policy pair in tmp, with its card and weights edited."""
    card0 = json.loads((POLICY_DIR / f"{name}.json").read_text())
    t0 = torch.load(POLICY_DIR / f"{name}.pt", weights_only=True)
    if card:
        card(card0)
    if tensors:
        tensors(t0)
    path = tmp / "p.pt"
    torch.save(t0, path)
    (tmp / "p.json").write_text(json.dumps(card0))
    return path


def _load(path) -> int:
    try:
        load_policy(path)
    except PolicyError as exc:
        print(f"error: {exc}")
        return 2
    return 0


def _set(keys, value):
    def edit(d):
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = value
    return edit


def _pickle_payload(path: Path) -> None:
    import pickle

    class Boom:
        def __reduce__(self):
            return (print, ("PAYLOAD RAN",))

    path.write_bytes(pickle.dumps({"0.weight": Boom()}))


def _spec(**kw) -> int:
    """A Controller (with a HeldCorrection when ``period`` is given) built from bad values of its parts."""
    from rabbit_hzd.controllers import Controller, HeldCorrection, IOLaw, TorqueLimit, parse

    try:
        period = kw.pop("period", None)
        hold = kw.pop("hold", lambda t, x: np.zeros(20))
        corr = None if period is None else HeldCorrection(hold, period, kind=kw.pop("kind", "rl"))
        model = parse(kw.pop("model", "io")).model
        Controller(law=IOLaw(epsilon=kw.pop("epsilon", None)), model=model, correction=corr,
                   limit=TorqueLimit(kw.pop("torque_limit", None)))
    except ValueError as exc:
        print(f"error: {exc}")
        return 2
    return 0


def _baseline(t: Path, *argv: str) -> int:
    from rabbit_lab.experiments.baseline import main

    return main(["--docs", str(t), *argv])


def _rl_results(t: Path, *argv: str) -> int:
    from rabbit_lab.experiments.rl_results import main

    return main(["--docs", str(t), *argv])


def _baseline(t: Path, *argv: str) -> int:
    from rabbit_lab.experiments.baseline import main

    return main(["--docs", str(t), *argv])


def _edited_page(edit) -> dict:
    page = json.loads((ROOT / "docs" / "controllers.json").read_text())
    edit(page)
    return page


def _first_table(page: dict) -> dict:
    return next(b["table"] for s in page["sections"] for b in s["blocks"] if "table" in b)


def _controllers(t: Path, *argv: str) -> int:
    from rabbit_lab.experiments.controllers import main

    return main(["--docs", str(t), *argv])


def _vec(num_envs, **kw) -> int:
    import gymnasium as gym

    import rl  # noqa: F401

    try:
        gym.make_vec("RabbitIO-v0", num_envs=num_envs, **kw)
    except ValueError as exc:
        print(f"error: {exc}")
        return 2
    return 0


def _env(**kw) -> int:
    from rl.rabbit_env import RabbitIOEnv

    try:
        RabbitIOEnv(**kw)
    except ValueError as exc:
        print(f"error: {exc}")
        return 2
    return 0


def _fake_run(tmp: Path, setting_policy: str) -> Path:
    """A run directory whose best.pt/best.json are a copy of a shipped policy."""
    run = tmp / "run"
    run.mkdir()
    shutil.copyfile(POLICY_DIR / f"{setting_policy}.pt", run / "best.pt")
    shutil.copyfile(POLICY_DIR / f"{setting_policy}.json", run / "best.json")
    return run


# ------------------------------------------------------------------ the table
SHIPPED = [POLICY_DIR / f"{n}.{e}" for n in ("scale1.5", "scale3", "sat45") for e in ("pt", "json")]

ROWS: list[tuple[str, Callable[[Path], int], int, str, list]] = [
    # 4. resume into another run's directory
    ("resume-into-other-env", lambda t: (
        _rl("train", "--env", "Pendulum-v1", "--steps", "60", "--learning-starts", "30", "--eval-every", "0",
            "--eval-episodes", "1", "--no-progress", "--out", str(t / "pend")),
        _rl("train", "--env", "MountainCarContinuous-v0", "--steps", "60", "--learning-starts", "30",
            "--eval-every", "0", "--eval-episodes", "1", "--no-progress", "--out", str(t / "car")),
        _rl("train", "--resume", str(t / "pend" / "checkpoint.pt"), "--steps", "90", "--out", str(t / "car"),
            "--force", "--no-progress"))[-1], 2, "would mix", []),
    # 5. ship: another setting's candidate, a pickle payload, a directory without best.json
    ("ship-other-setting", lambda t: _ship("ship", "sat45", str(_fake_run(t, "scale1.5"))), 2,
     "not sat45", SHIPPED),
    ("ship-pickle", lambda t: (_fake_run(t, "sat45"), _pickle_payload(t / "run" / "best.pt"),
                               _ship("ship", "sat45", str(t / "run")))[-1], 2, "not a shippable", SHIPPED),
    ("ship-no-card", lambda t: ((t / "empty").mkdir(), _ship("ship", "sat45", str(t / "empty")))[-1], 2,
     "no best.pt/best.json", SHIPPED),
    # 7. card against weights
    ("card-hidden", lambda t: _load(_policy_copy(t, card=_set(["hidden"], [64, 64]))), 2,
     "hidden", []),
    ("card-negated-scale", lambda t: _load(_policy_copy(t, card=lambda c: c["env_kwargs"].__setitem__(
        "action_scale", [-v for v in c["env_kwargs"]["action_scale"]]))), 2, "action_scale", []),
    ("card-env-id", lambda t: _load(_policy_copy(t, card=_set(["env_id"], "Pendulum-v1"))), 2, "env_id", []),
    ("card-base-observes-more", lambda t: _load(_policy_copy(t, card=_set(["env_kwargs", "base"],
                                                                          "adaptive-inertial-obs"))), 2,
     "observes 18 numbers but the actor takes 14", []),
    # 13. cards and weights that used to end in a traceback
    ("card-scale-abc", lambda t: _load(_policy_copy(t, card=_set(["env_kwargs", "action_scale"], "abc"))), 2,
     "action_scale", []),
    ("card-scale-nan", lambda t: _load(_policy_copy(t, card=_set(["env_kwargs", "action_scale"], [float("nan")] * 20))),
     2, "action_scale", []),
    ("card-epsilon-x", lambda t: _load(_policy_copy(t, card=_set(["env_kwargs", "epsilon"], "x"))), 2,
     "env_kwargs.epsilon", []),
    ("card-epsilon-0", lambda t: _load(_policy_copy(t, card=_set(["env_kwargs", "epsilon"], 0))), 2,
     "p.json", []),
    ("card-period-0", lambda t: _load(_policy_copy(t, card=_set(["env_kwargs", "agent_period"], 0))), 2,
     "env_kwargs.agent_period", []),
    ("card-kwargs-list", lambda t: _load(_policy_copy(t, card=_set(["env_kwargs"], [1, 2]))), 2,
     "env_kwargs must be a JSON object", []),
    ("weights-nan", lambda t: _load(_policy_copy(t, tensors=lambda d: d["0.weight"].fill_(float("nan")))),
     2, "non-finite", []),
    ("weights-missing-bias", lambda t: _load(_policy_copy(t, tensors=lambda d: d.pop("1.bias"))), 2,
     "1.bias", []),
    ("weights-13-inputs", lambda t: _load(_policy_copy(t, tensors=lambda d: d.__setitem__(
        "0.weight", d["0.weight"][:, :13].clone()))), 2, "13 inputs", []),
    ("weights-string", lambda t: _load(_policy_copy(t, tensors=lambda d: d.__setitem__("2.bias", "x"))), 2,
     "2.bias", []),
    ("simulate-policy-empty", lambda t: _sim("simulate", "--controller", "rl", "--policy", "", "--steps", "1"),
     2, "empty name", []),
    ("poincare-policy-empty", lambda t: _poincare("--controller", "rl", "--policy", ""), 2, "empty name", []),
    ("simulate-qp-rl-no-policy", lambda t: _sim("simulate", "--controller", "clf-qp+rl", "--steps", "1"), 2,
     "--controller clf-qp+rl needs --policy", []),
    ("simulate-policy-with-clf-qp", lambda t: _sim("simulate", "--controller", "clf-qp", "--policy", "scale3",
                                                   "--steps", "1"), 2, "--policy is only used with", []),
    ("train-bad-law", lambda t: _train_env(t, '{"law": "mpc"}'), 2, "law", []),
    ("train-qp-law-with-v-noise", lambda t: _train_env(t, '{"law": "clf-qp", "v_noise": 1.0}'), 2, "no v_noise", []),
    ("train-warm-started-recipe-alone", lambda t: _rl("train", "--recipe", "scale3-qp", "--out", str(t / "r")), 2,
     "train_rabbit_policies.py run scale3-qp", []),
    ("train-bad-base", lambda t: _train_env(t, '{"base": "mpc"}'), 2, "base", []),
    ("train-adaptive-base-with-qp", lambda t: _train_env(t, '{"base": "adaptive", "law": "clf-qp"}'), 2, "law 'io'",
     []),
    ("train-scale8-alone", lambda t: _rl("train", "--recipe", "scale8", "--out", str(t / "r")), 2,
     "train_rabbit_policies.py run scale8", []),
    ("simulate-clf-qp-rl-adaptive-policy", lambda t: _sim("simulate", "--controller", "clf-qp+rl", "--policy",
                                                           "family-adaptive-damping", "--steps", "1"), 2,
     "not a model the CLF-QP can read", []),
    ("poincare-rtol-0", lambda t: _poincare("--accuracy", "high", "--rtol", "0"), 2, "--rtol", []),
    ("poincare-rtol-2", lambda t: _poincare("--accuracy", "high", "--rtol", "2"), 2, "--rtol", []),
    # 10 and 12: the environment's time steps
    ("env-dt-above-period", lambda t: _env(dt=1.0), 2, "dt <= agent_period", []),
    ("env-period-tiny", lambda t: _env(agent_period=1e-9), 2, "at least", []),
    ("env-action-map", lambda t: _env(action_map="beta_only"), 2, "action_map", []),
    ("env-loss-metric", lambda t: _env(loss_metric="joint"), 2, "loss_metric", []),
    ("env-loss-transform", lambda t: _env(loss_transform="exp"), 2, "loss_transform", []),
    ("env-v-noise-negative", lambda t: _env(v_noise=-1.0), 2, "v_noise", []),
    ("env-action-penalty-nan", lambda t: _env(action_penalty=float("nan")), 2, "action_penalty", []),
    ("env-box-fraction-above-1", lambda t: _env(box_fraction=2.0), 2, "box_fraction", []),
    # 16 and 17: training and evaluation flags
    ("train-rabbit-no-recipe", lambda t: _rl("train", "--env", "RabbitIO-v0", "--steps", "10",
                                            "--out", str(t / "r")), 2, "--recipe", []),
    ("train-bad-env-kwargs", lambda t: _rl("train", "--no-recipe", "--env", "RabbitIO-v0", "--env-kwargs",
                                          '{"scale": "x"}', "--steps", "10", "--out", str(t / "r")), 2,
     "scale", []),
    ("train-bad-agent-period", lambda t: _rl("train", "--no-recipe", "--env", "RabbitIO-v0", "--env-kwargs",
                                            '{"agent_period": 0}', "--steps", "10", "--out", str(t / "r")), 2,
     "agent_period", []),
    ("train-init-from-pickle", lambda t: (_pickle_payload(t / "evil.pt"),
                                          _rl("train", "--env", "Pendulum-v1", "--init-from", str(t / "evil.pt"),
                                              "--steps", "10", "--out", str(t / "r")))[-1], 2, "--init-from", []),
    ("train-init-actor-from-unknown", lambda t: _rl("train", "--no-recipe", "--env", "RabbitIO-v0",
                                                   "--init-actor-from", "no-such-policy", "--steps", "10", "--out",
                                                   str(t / "r")), 2, "--init-actor-from", []),
    ("train-init-actor-from-other-box", lambda t: _rl("train", "--no-recipe", "--env", "RabbitIO-v0", "--env-kwargs",
                                                     '{"scale": 1.5}', "--init-actor-from", "scale3", "--steps", "10",
                                                     "--out", str(t / "r")), 2, "action box", []),
    ("evaluate-seed-negative", lambda t: (
        _rl("train", "--env", "Pendulum-v1", "--steps", "40", "--learning-starts", "20", "--eval-every", "0",
            "--eval-episodes", "1", "--no-progress", "--out", str(t / "p")),
        _rl("evaluate", str(t / "p" / "checkpoint.pt"), "--seed", "-1"))[-1], 2, "--seed", []),
    ("script-env-bad-json", lambda t: _ship("run", "scale3", "--env", "{bad", "--out", str(t)), 2, "--env", []),
    ("script-ddpg-unknown", lambda t: _ship("run", "scale3", "--ddpg", '{"nosuch": 1}', "--out", str(t)), 2,
     "nosuch", []),
    ("script-steps-0", lambda t: _ship("run", "scale3", "--steps", "0", "--out", str(t)), 2, "--steps", []),
    ("script-env-bad-value", lambda t: _ship("run", "scale3", "--env", '{"loss_transform": "exp"}', "--steps", "10",
                                             "--out", str(t)), 2, "loss_transform", []),
    ("script-env-box-fraction-0", lambda t: _ship("run", "family", "--env", '{"box_fraction": 0}', "--steps", "10",
                                                  "--out", str(t)), 2, "box_fraction", []),
]


def _sweep(t: Path, *argv: str) -> int:
    return _sim("sweep", "--gait", "rl_trajectory1", "--controllers", "io", "--steps", "1", "--quiet",
                *argv)


def _gaits(*argv: str) -> int:
    from bezier_gaits.cli import main

    return main(list(argv))


def _experiment(name: str, *argv: str) -> int:
    import importlib

    try:
        return importlib.import_module(f"rabbit_lab.experiments.{name}").main(list(argv))
    except SystemExit as exc:  # argparse's refusals
        return int(exc.code) if isinstance(exc.code, int) else 2


def _script(name: str, *argv: str) -> int:
    """``python scripts/NAME.py ARGV``'s exit code, in this process."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"_script_{name}", ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    try:
        return module.main(list(argv))
    except SystemExit as exc:  # argparse's refusals
        return int(exc.code) if isinstance(exc.code, int) else 2


def _inconsistent_gait(t: Path) -> Path:
    """The nominal gait with a Bezier coefficient moved by 0.01 rad: it loads, and fails gait_consistency."""
    from rabbit_hzd.gait import load_gait

    d = load_gait("nominal").to_dict()
    d["alpha"][0][0] += 0.01
    return _write(t / "bad_gait.json", json.dumps(d))


def _with_env(env: dict, call: Callable[[], int]) -> int:
    import os

    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        return call()
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _write(path: Path, text: str | bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return path


SWEEP_HEADER = ("gait,controller,scale,torque_limit,epsilon,a,steps,perturb,seed,steps_walked,stop_reason,"
                "fell,rms_tracking_error,max_tracking_error,peak_torque,wall_seconds\n")
SWEEP_ROW = "rl_trajectory1,io,1.0,none,0.1,0.9,1,none,0,1,max_steps,False,0.01,0.02,30.0,0.1\n"

SWEEP_ROWS = [
    # 1. a file that is not a sweep's is refused before it is touched
    ("sweep-foreign-file", lambda t: (_write(t / "u.csv", "name,value\nalpha,1\nbeta,2"),
                                      _sweep(t, "--scales", "1", "-o", str(t / "u.csv")))[-1], 2,
     "not a sweep file's header", ["u.csv"]),
    # 2. another grid's file
    ("sweep-other-grid", lambda t: (_write(t / "g.csv", SWEEP_HEADER + SWEEP_ROW),
                                    _sweep(t, "--scales", "3", "-o", str(t / "g.csv")))[-1], 2,
     "another grid", ["g.csv"]),
    # 8. empty grids
    ("sweep-scales-empty", lambda t: _sweep(t, "--scales", "", "-o", str(t / "e.csv")), 2, "no values", []),
    ("sweep-scales-comma", lambda t: _sweep(t, "--scales", ",", "-o", str(t / "e.csv")), 2, "no values", []),
    ("sweep-controllers-empty", lambda t: _sim("sweep", "--controllers", "", "-o", str(t / "e.csv")), 2,
     "no controller", []),
    ("sweep-epsilons-empty", lambda t: _sweep(t, "--epsilons", "", "-o", str(t / "e.csv")), 2, "no values", []),
    # 12 and 14: unbounded, infinite, duplicated, negative
    ("sweep-grid-huge", lambda t: _sweep(t, "--scales", "1:1e9:1e-9", "-o", str(t / "e.csv")), 2,
     "more than", []),
    ("sweep-scales-inf", lambda t: _sweep(t, "--scales", "1:inf:1", "-o", str(t / "e.csv")), 2, "--scales", []),
    ("sweep-scales-duplicate", lambda t: _sweep(t, "--scales", "1,1", "-o", str(t / "e.csv")), 2, "repeats", []),
    ("sweep-perturb-negative", lambda t: _sweep(t, "--scales", "1", "--perturb", "-1", "-o", str(t / "e.csv")),
     2, "--perturb", []),
    ("sweep-perturb-nan", lambda t: _sweep(t, "--scales", "1", "--perturb", "nan", "-o", str(t / "e.csv")),
     2, "--perturb", []),
    ("sweep-gait-bogus", lambda t: _sim("sweep", "--gait", "bogus", "--scales", "1", "-o", str(t / "e.csv")),
     2, "--gait", []),
    ("sweep-plot-missing-dir", lambda t: _sweep(t, "--scales", "1", "--plot", str(t / "no" / "map.png"),
                                               "-o", str(t / "e.csv")), 2, "--plot", []),
    ("sweep-damaged-middle", lambda t: (_write(t / "d.csv", SWEEP_HEADER + "rl_trajectory1,io,1.0\n" + SWEEP_ROW),
                                        _sweep(t, "--scales", "1", "-o", str(t / "d.csv")))[-1], 2,
     "line 2", ["d.csv"]),
    ("sweep-non-numeric", lambda t: (_write(t / "n.csv", SWEEP_HEADER + SWEEP_ROW.replace(",1,max_steps",
                                                                                          ",x,max_steps")),
                                     _sweep(t, "--scales", "1", "-o", str(t / "n.csv")))[-1], 2,
     "steps_walked", ["n.csv"]),
    ("sweep-binary", lambda t: (_write(t / "b.csv", bytes(range(256))),
                                _sweep(t, "--scales", "1", "-o", str(t / "b.csv")))[-1], 2, "not a text file",
     ["b.csv"]),
]
ROWS += SWEEP_ROWS


def _npz(where: Path, **arrays) -> Path:
    path = where / "run.npz"
    np.savez(path, **arrays)
    return path


def _animate(t: Path, run: Path, *extra: str) -> int:
    return _sim("animate", str(run), "-o", str(t / "a.gif"), *extra)


_T = np.linspace(0, 1, 11)
_X = np.tile(np.r_[0.0, 0.8, 3.3, 3.0, 0.2, 0.2, 0.0, np.zeros(7)], (11, 1))
def _family_page(t: Path, *args: str) -> int:
    """scripts/family_quality_report.py's main on saved results (the shipped page's own data) in ``t``."""
    from rabbit_lab.experiments.family_quality import main

    data = json.loads((ROOT / "docs" / "family_quality.json").read_text())["data"]
    for key in ("lag", "rigid"):
        if not (t / f"{key}.json").exists():
            _write(t / f"{key}.json", json.dumps(data[key]))
    return main(["--docs", str(t / "docs"), *args])


ROBUST_RESULT = "docs/rl_runs/family/family-robust/test100.json"
"""The saved result scripts/family_robust_report.py adds to (relative to a row's directory)."""


def _robust_page(t: Path, *args: str) -> int:
    """scripts/family_robust_report.py's main on a copy of the page's saved results in ``t``."""
    from rabbit_lab.experiments.family_robust import main

    for name in ("test100.json", "rigid100.json"):
        dest = t / "docs" / "rl_runs" / "family" / "family-robust" / name
        if not dest.exists():
            _write(dest, (ROOT / "docs" / "rl_runs" / "family" / "family-robust" / name).read_text())
    return main(["--docs", str(t / "docs"), *args])


def _family_mode(t: Path, *args: str) -> int:
    """scripts/family_quality_report.py's --seed-test / --lag-check on a copy of the shipped page's data in
    ``t/docs``; 99 if the mode wrote its output ``t/out.json`` although it failed."""
    from rabbit_lab.experiments.family_quality import main

    _write(t / "docs" / "family_quality.json", (ROOT / "docs" / "family_quality.json").read_text())
    rc = main(["--docs", str(t / "docs"), *[a.replace("OUT", str(t / "out.json")) for a in args]])
    return 99 if rc and (t / "out.json").exists() else rc


OTHER_ROWS = [
    # --seed-test, --lag-check: an unknown policy, a policy of another setting, no policy (nothing walked or written)
    ("family-page-seed-test-unknown-policy", lambda t: _family_mode(t, "--seed-test", "nosuch.pt", "OUT"), 2,
     "no policy", ["docs/family_quality.json"]),
    ("family-page-seed-test-other-setting", lambda t: _family_mode(t, "--seed-test", "sat45", "OUT"), 2,
     "sat45", ["docs/family_quality.json"]),
    ("family-page-lag-check-no-policy", lambda t: _family_mode(t, "--lag-check", "OUT"), 2,
     "--lag-check takes OUT.json and at least one POLICY", ["docs/family_quality.json"]),
    # --add-reference, --add-against: without saved results, an unknown reference, one measured already
    # (nothing walked)
    ("family-page-add-reference-alone", lambda t: _family_page(t, "--add-reference", "adaptive-io-inertial"), 2,
     "need --from-json or --from-page", []),
    ("family-page-add-against-alone", lambda t: _family_page(t, "--add-against", "scale1.5"), 2,
     "need --from-json or --from-page", []),
    ("family-page-add-stops-alone", lambda t: _family_page(t, "--add-stops"), 2, "need --from-json or --from-page",
     []),
    ("family-page-add-stops-again", lambda t: _family_page(
        t, "--from-json", str(t / "lag.json"), str(t / "rigid.json"), "--add-stops"), 2, "carries its stops already",
     ["lag.json", "rigid.json"]),
    ("family-page-from-page-and-json", lambda t: _family_page(
        t, "--from-page", "--from-json", str(t / "lag.json"), str(t / "rigid.json")), 2, "give one",
     ["lag.json", "rigid.json"]),
    ("family-page-from-page-without-data", lambda t: _family_page(t, "--from-page", "--add-stops"), 2,
     "holds no saved page data", []),
    ("family-page-add-measured-against", lambda t: _family_page(
        t, "--from-json", str(t / "lag.json"), str(t / "rigid.json"), "--add-against", "scale3"), 2,
     "measured already", ["lag.json", "rigid.json"]),
    ("family-page-add-unknown-reference", lambda t: _family_page(
        t, "--from-json", str(t / "lag.json"), str(t / "rigid.json"), "--add-reference", "mpc"), 2,
     "not one of the references", ["lag.json", "rigid.json"]),
    ("family-page-add-measured-reference", lambda t: _family_page(
        t, "--from-json", str(t / "lag.json"), str(t / "rigid.json"), "--add-reference", "adaptive-io-inertial"), 2,
     "measured already", ["lag.json", "rigid.json"]),
    # scripts/family_robust_report.py: --add-reference / --add-against refused before anything is walked or written
    ("robust-page-add-unknown-reference", lambda t: _robust_page(t, "--add-reference", "mpc"), 2,
     "not one of the references", [ROBUST_RESULT]),
    ("robust-page-add-measured-reference", lambda t: _robust_page(t, "--add-reference", "gait-oracle"), 2,
     "measured already", [ROBUST_RESULT]),
    ("robust-page-add-reference-workers-0", lambda t: _robust_page(t, "--add-reference", "clf-qp", "--workers", "0"),
     2, "workers must be an integer from 1 to 64", [ROBUST_RESULT]),
    ("robust-page-add-unknown-policy", lambda t: _robust_page(t, "--add-against", "nosuch.pt"), 2, "no policy",
     [ROBUST_RESULT]),
    ("robust-page-render-without-data", lambda t: __import__("rabbit_lab.experiments.family_robust", fromlist=["main"])
     .main(["--docs", str(t), "--render"]), 2, "cannot read", []),
    # 10 and 11: simulate flags
    ("simulate-seed-negative", lambda t: _sim("simulate", "--perturb", "0.01", "--seed", "-1", "--steps", "1"),
     2, "--seed", []),
    ("simulate-rtol-with-rk4", lambda t: _sim("simulate", "--rtol", "1e-6", "--steps", "1"), 2, "--rtol", []),
    # 10, 12 and 15: animate
    ("animate-time-backwards", lambda t: _animate(t, _npz(t, t=_T[::-1].copy(), x=_X, phase=np.zeros(11))), 2,
     "non-decreasing", []),
    ("animate-speed-tiny", lambda t: _animate(t, _npz(t, t=_T, x=_X, phase=np.zeros(11)), "--speed", "1e-4"), 2,
     "frames", []),
    ("animate-truncated", lambda t: (_npz(t, t=_T, x=_X, phase=np.zeros(11)),
                                     _write(t / "cut.npz", (t / "run.npz").read_bytes()[:300]),
                                     _animate(t, t / "cut.npz"))[-1], 2, "cut.npz", []),
    ("animate-params-not-json", lambda t: _animate(t, _npz(t, t=_T, x=_X, phase=np.zeros(11),
                                                           params=np.array("{not json"))), 2, "params", []),
    ("animate-object-array", lambda t: _animate(t, _npz(t, t=_T, x=_X, phase=np.array([{"a": 1}] * 11, dtype=object))),
     2, "damaged run file", []),
    # issue 21: the controller specification, the quality ladders, the experiments' paths
    ("spec-model-pid", lambda t: _spec(model="pid"), 2, "unknown base 'pid'", []),
    ("spec-limit-negative", lambda t: _spec(torque_limit=-5.0), 2, "TorqueLimit.value", []),
    ("spec-epsilon-0", lambda t: _spec(epsilon=0.0), 2, "IOLaw.epsilon", []),
    ("correction-period-0", lambda t: _spec(period=0.0), 2, "HeldCorrection.period", []),
    ("correction-kind-io", lambda t: _spec(period=0.01, kind="io"), 2, "HeldCorrection.kind", []),
    ("correction-hold-not-callable", lambda t: _spec(period=0.01, hold=3), 2, "HeldCorrection.hold", []),
    ("sweep-controller-rl-empty", lambda t: _sim("sweep", "--controllers", "io,rl:", "--steps", "1", "-o",
                                                 str(t / "s.csv")), 2, "empty name", []),
    ("quality-torque-ladder-text", lambda t: _rl("quality", "sat45", "--torque-ladder", "45,x"), 2,
     "--torque-ladder", []),
    ("quality-scale-ladder-0", lambda t: _rl("quality", "sat45", "--scale-ladder", "0"), 2, "--scale-ladder", []),
    ("quality-untrained-unknown", lambda t: _rl("quality", "sat45", "--untrained", "no_such_gait"), 2,
     "--untrained", []),
    ("baseline-render-without-data", lambda t: _baseline(t, "--render"), 2, "results.json", []),
    ("baseline-render-not-json", lambda t: (_write(t / "results.json", "{not json"), _baseline(t, "--render"))[-1],
     2, "not the JSON", ["results.json"]),
    ("rl-results-render-without-data", lambda t: _rl_results(t, "--render"), 2, "rl_results.json", []),
    ("rl-results-render-wrong-schema", lambda t: (_write(t / "rl_results.json", '{"schema": 0}'),
                                                  _rl_results(t, "--render"))[-1],
     2, "schema", ["rl_results.json"]),
    ("controllers-render-without-data", lambda t: _controllers(t, "--render"), 2, "controllers.json", []),
    ("simulate-plant-unknown-field", lambda t: _sim("simulate", "--plant", "torso=2", "--steps", "1"), 2,
     "unknown PlantSpec field", []),
    ("simulate-plant-scale-twice", lambda t: _sim("simulate", "--plant", "scale=2", "--scale", "3", "--steps", "1"),
     2, "given twice", []),
    ("simulate-plant-lag-below-dt", lambda t: _sim("simulate", "--plant", "actuator_lag=0.0005", "--steps", "1"),
     2, "--plant actuator_lag = 0.0005 s is shorter than the RK4 step --dt", []),
    ("poincare-plant-negative-lag", lambda t: _poincare("--plant", "actuator_lag=-1"), 2, "--plant actuator_lag", []),
    ("sweep-plant-axis-unknown-field", lambda t: _sim("sweep", "--plant-axis", "mass=1,2", "-o", str(t / "p.csv")),
     2, "--plant-axis", []),
    ("env-plant-not-a-number", lambda t: _env(plant="torso_scale=x"), 2, "plant", []),
    ("sweep-plant-axis-twice", lambda t: _sim("sweep", "--plant-axis", "torso_scale=1,2", "--plant-axis",
                                              "femur_scale=1,2", "-o", str(t / "p.csv")), 2, "given 2 times", []),
    ("sweep-plant-axis-and-plant", lambda t: _sim("sweep", "--plant-axis", "torso_scale=1,2", "--plant",
                                                  "torso_scale=3", "-o", str(t / "p.csv")), 2, "give the field once",
     []),
    ("simulate-plant-digit-separator", lambda t: _sim("simulate", "--plant", "torso_scale=1_5", "--steps", "1"), 2,
     "not a number", []),
    ("simulate-plant-json-key-twice", lambda t: (_write(t / "p.json", '{"torso_scale": 2, "torso_scale": 3}'),
                                                 _sim("simulate", "--plant", str(t / "p.json"), "--steps", "1"))[-1],
     2, "torso_scale twice", []),
    ("sweep-plant-family-bad-range", lambda t: _sim("sweep", "--plant-family", "scale=4:1", "-o", str(t / "p.csv")),
     2, "--plant-family", []),
    ("env-plant-family-and-scale", lambda t: _env(plant_family="scale=1:2", scale=2.0), 2, "plant_family", []),
    ("env-plant-seed-without-family", lambda t: _env(plant_seed=3), 2, "plant_seed", []),
    ("env-unknown-argument", lambda t: _env(scal=2.0), 2, "unknown argument", []),
    ("vector-env-no-sub-envs", lambda t: _vec(0), 2, "num_envs", []),
    ("sweep-plants-without-family", lambda t: _sim("sweep", "--plants", "5", "-o", str(t / "p.csv")), 2,
     "--plant-family", []),
    ("sweep-plant-seed-without-family", lambda t: _sim("sweep", "--plant-seed", "5", "-o", str(t / "p.csv")), 2,
     "--plant-family", []),
    ("quality-plant-unknown-field", lambda t: _rl("quality", "sat45", "--quick", "--plant", "torso=2"), 2,
     "--plant", []),
    ("quality-perturbed-starts-huge", lambda t: _rl("quality", "sat45", "--quick", "--perturbed-starts", "1000000000"),
     2, "--perturbed-starts", []),
    # issue 29: paths, plants, gaits and the cache checked before any work
    ("sweep-out-directory", lambda t: ((t / "d.csv").mkdir(), _sweep(t, "--scales", "1", "-o", str(t / "d.csv")))[-1],
     2, "is a directory", []),
    ("sweep-out-proc", lambda t: _sweep(t, "--scales", "1", "-o", "/proc/x.csv"), 2, "cannot write", []),
    ("sweep-plot-txt", lambda t: _sweep(t, "--scales", "1", "--plot", str(t / "p.txt"), "-o", str(t / "e.csv")), 2,
     ".png", []),
    ("sweep-plant-axis-tiny-lag", lambda t: _sweep(t, "--scales", "1", "--plant-axis", "actuator_lag=0,1e-9",
                                                  "-o", str(t / "e.csv")), 2, "give 0 for no lag", []),
    ("sweep-duplicate-row", lambda t: (_write(t / "dup.csv", SWEEP_HEADER + SWEEP_ROW + SWEEP_ROW),
                                       _sweep(t, "--scales", "1", "-o", str(t / "dup.csv")))[-1], 2, "twice",
     ["dup.csv"]),
    ("sweep-parquet-without-rows", lambda t: (_write(t / "x.parquet", b"PAR1 six rows of a sweep PAR1"),
                                              _sweep(t, "--scales", "1", "-o", str(t / "x.parquet")))[-1], 2,
     "rows file", ["x.parquet"]),
    ("simulate-out-directory", lambda t: ((t / "run").mkdir(), _sim("simulate", "--steps", "1", "-o",
                                                                    str(t / "run")))[-1],
     2, ".npz", []),
    ("simulate-out-txt", lambda t: _sim("simulate", "--steps", "1", "-o", str(t / "r.txt")), 2, ".npz", []),
    ("simulate-out-upper-case-npz", lambda t: _sim("simulate", "--steps", "1", "-o", str(t / "r.NPZ")), 2,
     "write the suffix as .npz", []),
    ("simulate-out-proc", lambda t: _sim("simulate", "--steps", "1", "-o", "/proc/r.npz"), 2, "cannot write", []),
    ("simulate-plot-xyz", lambda t: _sim("simulate", "--steps", "1", "--plot", str(t / "r.xyz")), 2, ".png", []),
    ("simulate-scale-huge", lambda t: _sim("simulate", "--steps", "1", "--scale", "1e308"), 2, "beyond 1000", []),
    ("simulate-plant-huge", lambda t: _sim("simulate", "--steps", "1", "--plant", "torso_scale=1e308"), 2,
     "beyond 1000", []),
    ("simulate-gait-device", lambda t: _sim("simulate", "--steps", "1", "--gait", "/dev/zero"), 2,
     "not a regular file", []),
    ("simulate-gait-directory", lambda t: _sim("simulate", "--steps", "1", "--gait", str(t)), 2,
     "not a regular file", []),
    ("simulate-gait-not-json", lambda t: (_write(t / "g.txt", "root:x:0:0"),
                                          _sim("simulate", "--steps", "1", "--gait", str(t / "g.txt")))[-1], 2,
     "invalid JSON", ["g.txt"]),
    # the MuJoCo engine (issue 43): one line, exit 2, no output written
    ("simulate-engine-unknown", lambda t: _sim("simulate", "--engine", "bullet", "--steps", "1"), 2,
     "invalid choice", []),
    ("simulate-contact-without-engine", lambda t: _sim("simulate", "--contact", "mu=1", "--steps", "1", "-o",
                                                       str(t / "r.npz")), 2, "add --engine mujoco", []),
    ("simulate-contact-unknown-key", lambda t: _sim("simulate", "--engine", "mujoco", "--contact", "stiff=3",
                                                    "--steps", "1"), 2, "KEY one of", []),
    ("simulate-contact-zero-time-constant", lambda t: _sim("simulate", "--engine", "mujoco", "--contact",
                                                           "time_constant=0", "--steps", "1", "-o",
                                                           str(t / "r.npz")), 2, "MujocoContact.time_constant", []),
    ("simulate-contact-step-too-long", lambda t: _sim("simulate", "--engine", "mujoco", "--contact",
                                                      "timestep=0.001", "--steps", "1"), 2, "half the contact", []),
    ("simulate-contact-nan-mu", lambda t: _sim("simulate", "--engine", "mujoco", "--contact", "mu=nan",
                                               "--steps", "1"), 2, "MujocoContact.mu", []),
    ("simulate-sensing-delay-text", lambda t: _sim("simulate", "--engine", "mujoco", "--sensing", "delay=x",
                                                   "--steps", "1"), 2, "delay=x: give a number", []),
    ("simulate-sensing-period-not-a-multiple", lambda t: _sim("simulate", "--engine", "mujoco", "--sensing",
                                                              "control_period=0.00033", "--steps", "1", "-o",
                                                              str(t / "r.npz")), 2, "whole multiple", []),
    ("simulate-mujoco-delay-beyond-the-hold", lambda t: _sim("simulate", "--engine", "mujoco", "--sensing", "delay=2",
                                                             "--steps", "1"), 2, "must not exceed touchdown_hold", []),
    ("cache-max-not-a-count", lambda t: _with_env({"RABBIT_HZD_CACHE_MAX": "abc"}, lambda: _sim("simulate", "--steps",
                                                                                             "1")), 2,
     "RABBIT_HZD_CACHE_MAX must be a positive integer", []),
    ("cache-max-zero-rl", lambda t: _with_env({"RABBIT_HZD_CACHE_MAX": "0"},
                                              lambda: _rl("quality", "scale3", "--quick")), 2,
     "RABBIT_HZD_CACHE_MAX must be a positive integer", []),
    ("optimize-scale-nan", lambda t: _gaits("optimize", "--scale", "nan", "-o", str(t / "g.json")), 2,
     "--scale: scale must be a finite positive number", []),
    ("animate-dpi-huge", lambda t: _sim("animate", "x.npz", "--dpi", "100000", "-o", str(t / "a.gif")), 2,
     "--dpi 100000 is more than 600", []),
    ("evaluate-a-billion-episodes", lambda t: _rl("evaluate", str(POLICY_DIR / "scale3.pt"), "--episodes",
                                                  "1000000000"), 2, "give a count from 1 to 100000", []),
    ("sweep-gait-fails-its-checks", lambda t: _sim("sweep", "--gait", str(_inconsistent_gait(t)), "--steps", "1",
                                                   "--workers", "1", "--quiet", "-o", str(t / "s.csv")), 2,
     "fails its consistency checks", []),
    ("demo-out-not-a-png", lambda t: _sim("demo", "--out", str(t / "d.txt")), 2, "use a .png file name", []),
    ("simulate-gait-empty", lambda t: _sim("simulate", "--gait", "", "--steps", "1"), 2, "--gait ''", []),
    ("poincare-gait-empty", lambda t: _poincare("--gait", ""), 2, "--gait ''", []),
    ("cc-not-there", lambda t: _with_env({"CC": "/nonexistent/cc"}, lambda: _sim("simulate", "--steps", "1")), 2,
     "CC=/nonexistent/cc: no such compiler", []),
    ("simulate-epsilon-1e300", lambda t: _sim("simulate", "--epsilon", "1e300", "--steps", "1"), 2,
     "is more than 100 s", []),
    ("sweep-family-lag-floor", lambda t: _sim("sweep", "--plant-family", "actuator_lag=0:0.002", "--plants", "5",
                                              "--plant-seed", "0", "--steps", "1", "-o", str(t / "f.csv")), 2,
     "below 0.0001 s is 0 (no lag)", []),
    ("train-env-kwargs-fail-at-the-first-step", lambda t: _rl("train", "--env", "Pendulum-v1", "--env-kwargs",
                                                               '{"g": "x"}', "--steps", "10", "--out", str(t / "r")), 2,
     "fails at its first step", []),
    ("experiment-baseline-steps-0", lambda t: _experiment("baseline", "--steps", "0", "--docs", str(t)), 2,
     "steps must be a positive integer", []),
    ("experiment-figures-docs-missing", lambda t: _experiment("figures", "--docs", str(t / "nosuch"), "--out",
                                                              str(t / "f")), 2, "No such file or directory", []),
    ("simulate-dt-1e-12", lambda t: _sim("simulate", "--dt", "1e-12", "--steps", "1"), 2, "below 1e-06 s", []),
    ("poincare-dt-1e-9", lambda t: _poincare("--dt", "1e-9"), 2, "below 1e-06 s", []),
    ("train-torch-threads-10000", lambda t: _rl("train", "--env", "Pendulum-v1", "--torch-threads", "10000",
                                                "--steps", "10", "--out", str(t / "r")), 2,
     "torch_threads 10000 is more than", []),
    ("train-actor-hidden-10-8", lambda t: _rl("train", "--env", "Pendulum-v1", "--actor-hidden", "100000000",
                                              "--steps", "10", "--out", str(t / "r")), 2, "at most 16 layers", []),
    ("experiment-figures-out-a-file", lambda t: _experiment("figures", "--out", str(_write(t / "f", "x")), "--only",
                                                            "fig3", "--no-check"), 2, "File exists", ["f"]),
    ("train-learning-rates-1e30", lambda t: _rl("train", "--env", "Pendulum-v1", "--steps", "300", "--learning-starts",
                                                "50", "--batch-size", "16", "--actor-lr", "1e30", "--critic-lr", "1e30",
                                                "--eval-every", "0", "--out", str(t / "r")), 2,
     "training diverged", []),
    ("quality-engine-unknown", lambda t: _rl("quality", "family", "--plants", "2", "--engine", "bullet"), 2,
     "--engine 'bullet'", []),
    ("sim-to-sim-drift-steps-0", lambda t: _experiment("sim_to_sim", "--docs", str(t), "--drift-steps", "0"), 2,
     "--drift-steps must be at least 1", []),
    ("sim-to-sim-add-controllers-already-there",
     lambda t: _experiment("sim_to_sim", "--docs", str(ROOT / "docs"), "--add-controllers", "io"), 2,
     "already there: io", [ROOT / "docs" / "sim_to_sim.json", ROOT / "docs" / "sim_to_sim.md"]),
    ("sim-to-sim-add-controllers-with-render",
     lambda t: _experiment("sim_to_sim", "--docs", str(t), "--add-controllers", "io", "--render"), 2,
     "--add-controllers adds to the saved runs", []),
    ("qp-range-scales-not-numbers", lambda t: _experiment("qp_range", "--docs", str(t), "--scales", "2,x"), 2,
     "--scales and --limits take comma-separated numbers", []),
    ("qp-range-family-plants-negative",
     lambda t: _experiment("qp_range", "--docs", str(t), "--family-plants", "-1"), 2, "--family-plants at least 0",
     []),
    ("qp-range-render-without-its-json", lambda t: _experiment("qp_range", "--docs", str(t / "none"), "--render"),
     2, "--render", []),
    ("sim-to-sim-render-without-a-page", lambda t: _experiment("sim_to_sim", "--docs", str(t / "none"), "--render"),
     2, "--render", []),
    ("benchmark-counts-docs-without-the-page", lambda t: _script("benchmark_counts", "--docs", str(t), "--render"), 2,
     "no benchmarks.md there", []),
    ("benchmark-counts-render-without-its-json",
     lambda t: _script("benchmark_counts", "--docs", str(_write(t / "d" / "benchmarks.md", "x").parent), "--render"),
     2, "run without --render first", []),
    ("benchmark-counts-entry-unknown",
     lambda t: _script("benchmark_counts", "--docs", str(_write(t / "d" / "benchmarks.md", "x").parent), "--entry",
                       "bullet"), 2, "--entry bullet: not a section of the page", []),
    ("benchmark-counts-quick-entry-into-the-repositorys-docs",
     lambda t: _script("benchmark_counts", "--entry", "mujoco", "--quick"), 2, "give --docs a copy for a trial", []),
    ("benchmark-counts-render-with-an-entry",
     lambda t: _script("benchmark_counts", "--docs", str(_write(t / "d" / "benchmarks.md", "x").parent), "--render",
                       "--entry", "mujoco"), 2, "--render runs nothing", []),
    ("mujoco-contact-steps-1", lambda t: _experiment("mujoco_contact", "--docs", str(t), "--steps", "1"), 2,
     "--steps must be at least 2", []),
    ("sweep-engine-unknown", lambda t: _sim("sweep", "--engine", "bullet", "--steps", "1", "-o", str(t / "s.csv")), 2,
     "--engine must be one of rigid, mujoco", []),
    ("gait-plot-xyz", lambda t: _gaits("plot", "nominal", "-o", str(t / "x.xyz")), 2, ".png", []),
    ("cache-parent-is-a-file", lambda t: _with_env({"RABBIT_HZD_CACHE": str(_write(t / "f", "x") / "cache")},
                                                   lambda: _sim("simulate", "--steps", "1")), 2,
     "RABBIT_HZD_CACHE", []),
    ("cache-under-proc", lambda t: _with_env({"RABBIT_HZD_CACHE": "/proc/rabbit-cache"},
                                             lambda: _rl("quality", "scale3", "--quick")), 2, "RABBIT_HZD_CACHE", []),
    # issue 29: a results page's JSON tampered with, rendered
    *[(f"controllers-render-{name}", (lambda edit: lambda t: (_write(t / "controllers.json", json.dumps(
        _edited_page(edit))), _controllers(t, "--render"))[-1])(edit), 2, fragment, ["controllers.json"])
      for name, edit, fragment in (
          ("unknown-block", lambda p: p["sections"][1]["blocks"].append({"figure": "x"}), "blocks"),
          ("text-an-int", lambda p: p["sections"][1]["blocks"].insert(0, {"text": 3}), "text"),
          ("cell-a-dict", lambda p: _first_table(p)["rows"][0].update(cells=[{"a": 1}]), "cells"),
          ("rows-as-lists", lambda p: _first_table(p).update(rows=[["a", "b"]]), "rows[0]"),
          ("title-null", lambda p: p.update(title=None), "title"),
          ("columns-empty", lambda p: _first_table(p).update(columns=[]), "columns"),
          ("too-many-cells", lambda p: _first_table(p)["rows"][0].update(
              cells=["x"] * (len(_first_table(p)["columns"]) + 1)), "cells for"))],
    ("controllers-render-md-a-directory", lambda t: (_write(t / "controllers.json", (ROOT / "docs" / "controllers.json")
                                                           .read_text()), (t / "controllers.md").mkdir(),
                                                    _controllers(t, "--render"))[-1], 2, "cannot write", []),
    ("baseline-render-generic-schema", lambda t: (_write(t / "results.json",
                                                         '{"schema": 1, "title": "x", "sections": []}'),
                                                  _baseline(t, "--render"))[-1], 2, "not the JSON this script writes",
     ["results.json"]),
    # issue 29: a Ray head that does not answer is named at once (Ray itself retries for minutes)
    ("sweep-ray-unreachable", lambda t: _sweep(t, "--scales", "1", "--ray", "127.0.0.1:1", "-o", str(t / "r.csv")),
     2, "cannot reach 127.0.0.1:1", []),
    ("sweep-ray-not-an-address", lambda t: _sweep(t, "--scales", "1", "--ray", "nosuchhost", "-o", str(t / "r.csv")),
     2, "not host:port", []),
    ("train-seeds-ray-unreachable", lambda t: _rl("train", "--recipe", "sat45", "--seeds", "0-1", "--ray",
                                                  "127.0.0.1:1",
                                                  "--out", str(t / "rr")), 2, "cannot reach", []),
    # issue 29: every count has a bound that says why
    ("simulate-steps-huge", lambda t: _sim("simulate", "--steps", "1000000000000"), 2, "14 hours", []),
    ("demo-steps-huge", lambda t: _sim("demo", "--steps", "1000000000000", "--out", str(t / "d.png")), 2,
     "--steps", []),
    ("sweep-steps-huge", lambda t: _sweep(t, "--scales", "1", "--steps", "1000000000000", "-o", str(t / "e.csv")),
     2, "14 hours", []),
    ("sweep-plants-huge", lambda t: _sim("sweep", "--plant-family", "scale=1:2", "--plants", "100000000",
                                         "-o", str(t / "e.csv")), 2, "more than 10000", []),
    ("train-eval-episodes-huge", lambda t: _rl("train", "--no-recipe", "--env", "Pendulum-v1", "--steps", "10",
                                               "--eval-episodes", "1000000000", "--out", str(t / "pe")), 2,
     "eval_episodes", []),
    ("train-recipe-steps-huge", lambda t: _rl("train", "--recipe", "sat45", "--steps", "100000000000000",
                                              "--out", str(t / "big")), 2, "--steps", []),
    ("poincare-adaptive-io", lambda t: _poincare("--controller", "adaptive-io", "--scale", "3"), 2,
     "return map is not", []),
    # issue 29: policies and cards
    ("policy-empty-pt", lambda t: (_write(t / "e.pt", b""), _write(t / "e.json",
                                                                   (POLICY_DIR / "scale3.json").read_text()),
                                   _rl("quality", str(t / "e.pt"), "--quick"))[-1], 2, "empty or truncated", []),
    ("policy-mean-without-std", lambda t: _rl("quality", str(_policy_copy(t, tensors=lambda w: w.pop("obs_std"))),
                                              "--quick"), 2, "no obs_std", []),
    ("policy-card-unknown-env-key", lambda t: _rl("quality", str(_policy_copy(
        t, card=lambda c: c["env_kwargs"].update(bogus_key=1))), "--quick"), 2, "bogus_key", []),
    ("policy-card-unknown-gait", lambda t: _rl("quality", str(_policy_copy(
        t, card=lambda c: c["env_kwargs"].update(gait="nosuchgait"))), "--quick"), 2, "p.json", []),
    # issue 29: run directories are owned
    ("train-recipe-into-seeds-parent", lambda t: (_write(t / "par" / "seeds.json", '{"kind": "recipe-seeds", '
                                                  '"recipe": "sat45"}'),
                                           _rl("train", "--recipe", "sat45", "--seed", "0", "--out",
                                               str(t / "par")))[-1],
     2, "multi-seed", []),
    ("train-recipe-unowned-dir", lambda t: (_write(t / "own" / "notes.txt", "mine"),
                                     _rl("train", "--recipe", "sat45", "--seed", "0", "--out", str(t / "own")))[-1],
     2, "--force", []),
    ("train-seeds-into-single-run", lambda t: (_write(t / "one" / "run.json", '{"kind": "recipe-run", '
                                                      '"recipe": "sat45", "seed": 0}'),
                                        _rl("train", "--recipe", "sat45", "--seeds", "0-1", "--out",
                                            str(t / "one")))[-1],
     2, "single training run", []),
    # issue 27: the family measure of rl quality
    ("quality-plants-zero", lambda t: _rl("quality", "scale3", "--plants", "0"), 2, "--plants", []),
    ("quality-plants-huge", lambda t: _rl("quality", "scale3", "--plants", "100000000"), 2, "--plants", []),
    ("quality-plants-without-family", lambda t: _rl("quality", "scale3", "--plants", "2"), 2, "--plant-family", []),
    ("quality-plant-seed-without-plants", lambda t: _rl("quality", "scale3", "--plant-seed", "3"), 2, "--plants", []),
    ("quality-plants-with-plant", lambda t: _rl("quality", "scale3", "--plants", "2", "--plant", "scale=2"), 2,
     "--plant", []),
    ("quality-plants-bad-family", lambda t: _rl("quality", "scale3", "--plants", "2", "--plant-family", "mass=1:2"), 2,
     "--plant-family", []),
    ("quality-against-unknown", lambda t: _rl("quality", "scale3", "--plants", "2", "--plant-family", "scale=2:3",
                                              "--against", "nosuchpolicy"), 2, "nosuchpolicy", []),
    ("quality-plants-workers-zero", lambda t: _rl("quality", "scale3", "--plants", "2", "--plant-family", "scale=2:3",
                                                  "--workers", "0"), 2, "--workers", []),
    ("train-seeds-huge", lambda t: _rl("train", "--recipe", "sat45", "--seeds", "0-1000000000", "--out", str(t / "r")),
     2, "more than 1000 seeds", []),
    ("train-seed-negative", lambda t: _rl("train", "--recipe", "sat45", "--seed", "-1", "--out", str(t / "neg")),
     2, "--seed", []),
    ("simulate-controller-unknown", lambda t: _sim("simulate", "--controller", "clf-qp-nominal", "--steps", "1"), 2,
     "--controller", []),
    # issue 42: gaits for a plant and a family, the family measure's gait-oracle, the family gait's report
    ("optimize-plant-and-family", lambda t: _gaits("optimize", "--plant", "payload_mass=1", "--plant-family",
                                                   "payload_mass=0:1", "-o", str(t / "g.json")), 2, "give one", []),
    ("optimize-family-flag-without-a-family", lambda t: _gaits("optimize", "--family-rounds", "2",
                                                               "-o", str(t / "g.json")), 2,
     "--family-rounds chooses the plants of a --plant-family", []),
    ("optimize-family-plants-huge", lambda t: _gaits("optimize", "--plant-family", "payload_mass=0:1",
                                                     "--family-plants", "100000", "-o", str(t / "g.json")), 2,
     "--family-plants: must be an integer <= 200", []),
    ("optimize-family-pool-not-physical", lambda t: _gaits("optimize", "--plant-family", "torso_com_shift=-0.245:0",
                                                           "--family-rounds", "1", "-o", str(t / "g.json")), 2,
     "--plant-family: PlantSpec.torso_com_shift", []),
    ("optimize-plant-unknown-field", lambda t: _gaits("optimize", "--plant", "payload=1", "-o", str(t / "g.json")), 2,
     "--plant: unknown PlantSpec field", []),
    ("optimize-held-torque-mu-negative", lambda t: _gaits("optimize", "--held-torque-mu", "-0.3",
                                                          "-o", str(t / "g.json")), 2,
     "GaitSpec.held_torque_mu must be a positive number", []),
    ("optimize-impulse-mu-nan", lambda t: _gaits("optimize", "--impulse-mu", "nan", "-o", str(t / "g.json")), 2,
     "GaitSpec.impulse_mu must be a positive number", []),
    ("quality-gait-oracle-without-plants", lambda t: _rl("quality", "family", "--gait-oracle"), 2,
     "--gait-oracle belongs to the family measure", []),
    ("family-gait-candidates-malformed", lambda t: _experiment("family_gait", "--docs", str(t), "--candidates", "24"),
     2, "is not plants:rounds:held-torque-mu", []),
    ("family-gait-render-without-its-json", lambda t: _experiment("family_gait", "--docs", str(t), "--render"), 2,
     "cannot read", []),
]
ROWS += OTHER_ROWS


def _digest(paths: list[Path]) -> dict:
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() if p.exists() else None for p in paths}


@pytest.mark.parametrize("row", ROWS, ids=[r[0] for r in ROWS])
def test_bad_input(row, tmp_path, capsys):
    name, call, code, fragment, keep = row
    # files relative to tmp_path are snapshot after the row's own setup: take the digest lazily
    shipped = [p for p in keep if isinstance(p, Path)]
    before = _digest(shipped)
    prepared: dict = {}
    real_write = _write

    def recording_write(path, text):  # the content a row prepares is what must survive it
        prepared[str(path)] = hashlib.sha256(text if isinstance(text, bytes) else text.encode()).hexdigest()
        return real_write(path, text)

    globals()["_write"] = recording_write
    try:
        rc = call(tmp_path)
    finally:
        globals()["_write"] = real_write
    out = capsys.readouterr()
    text = out.out + out.err
    assert rc == code, text
    assert fragment in text, text
    assert "Traceback" not in text and "PAYLOAD RAN" not in text
    assert _digest(shipped) == before
    for rel in (p for p in keep if not isinstance(p, Path)):
        path = tmp_path / rel
        assert hashlib.sha256(path.read_bytes()).hexdigest() == prepared[str(path)], f"{rel} was changed"


def test_resume_into_other_run_leaves_its_logs_alone(tmp_path, capsys):
    """Row resume-into-other-env, with the run directory's files checked byte for byte."""
    common = ["--steps", "60", "--learning-starts", "30", "--eval-every", "0", "--eval-episodes", "1",
              "--no-progress"]
    assert _rl("train", "--env", "Pendulum-v1", *common, "--out", str(tmp_path / "pend")) == 0
    assert _rl("train", "--env", "MountainCarContinuous-v0", *common, "--out", str(tmp_path / "car")) == 0
    files = sorted((tmp_path / "car").glob("*.csv")) + [tmp_path / "car" / "summary.json"]
    before = _digest(files)
    rc = _rl("train", "--resume", str(tmp_path / "pend" / "checkpoint.pt"), "--steps", "90",
             "--out", str(tmp_path / "car"), "--force", "--no-progress")
    assert rc == 2 and "would mix" in capsys.readouterr().err
    assert _digest(files) == before


def test_ship_writes_a_valid_candidate_atomically(tmp_path):
    """ship of a right candidate writes the pair (into a scratch policy directory)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("train_rabbit_policies",
                                                  ROOT / "scripts" / "train_rabbit_policies.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    run = _fake_run(tmp_path, "sat45")
    dest = tmp_path / "policies"
    mod.ship("sat45", run, dest=dest)
    assert (dest / "sat45.pt").read_bytes() == (run / "best.pt").read_bytes()
    assert json.loads((dest / "sat45.json").read_text())["name"] == "sat45"
    assert sorted(p.name for p in dest.iterdir()) == ["sat45.json", "sat45.pt"]  # no temporary files
    load_policy(dest / "sat45.pt")


def test_an_interrupted_compiler_interrupts_instead_of_falling_back(monkeypatch, tmp_path):
    """9: SIGINT reached the C compiler (same process group) and the build fell back to the SX
    virtual machine with a warning, so the sweep went on; now the interrupt propagates."""
    import subprocess

    import casadi as ca

    from rabbit_hzd import compiled

    monkeypatch.setenv("RABBIT_HZD_CACHE", str(tmp_path / "cache"))
    x = ca.SX.sym("x")
    f = ca.Function("f_interrupt_test", [x], [x * x])

    def killed(cmd, **kw):
        return subprocess.CompletedProcess(cmd, -2, "", "")

    monkeypatch.setattr(compiled.subprocess, "run", killed)
    with pytest.raises(KeyboardInterrupt):
        compiled.build_or_fallback("interrupt_test", [f], "interrupt-test-key")
    monkeypatch.setattr(compiled.subprocess, "run", lambda cmd, **kw: subprocess.CompletedProcess(cmd, -9, "", ""))
    with pytest.raises(RuntimeError, match="killed by signal 9"):
        compiled.build_or_fallback("interrupt_test", [f], "interrupt-test-key2")


def test_the_cache_touches_only_the_packages_own_libraries(monkeypatch, tmp_path, capsys):
    """44: `cache --clear` and the eviction beyond RABBIT_HZD_CACHE_MAX deleted a user's own *.so files in the
    cache folder; only NAME_<24 hex>.so files with their checksum are the package's."""
    import os
    import time

    from rabbit_hzd import compiled
    from rabbit_lab.cli import main

    d = tmp_path / "mylibs"
    d.mkdir()
    mine = [_write(d / "mine.so", b"user"), _write(d / "libfoo_0123456789abcdef01234567.so", b"no checksum")]
    ours = []
    for k in range(3):
        lib = _write(d / f"rabbit_model_{k:024x}.so", b"lib%d" % k)
        _write(d / (lib.name + ".sha256"), hashlib.sha256(lib.read_bytes()).hexdigest() + "\n")
        os.utime(lib, (time.time() - 3600 * (k + 1),) * 2)  # old: eviction may take them
        ours.append(lib)
    for m in mine:
        os.utime(m, (time.time() - 7200,) * 2)
    monkeypatch.setenv("RABBIT_HZD_CACHE", str(d))
    monkeypatch.setenv("RABBIT_HZD_CACHE_MAX", "1")
    assert compiled.package_libraries(d) == sorted(ours)
    removed = compiled._evict(d, keep=ours[0])
    assert sorted(removed) == sorted(ours[1:]) and all(m.exists() for m in mine) and ours[0].exists()
    assert main(["cache", "--clear"]) == 0
    assert not ours[0].exists() and all(m.exists() for m in mine)
    assert "removed 1 libraries" in capsys.readouterr().out


def test_outputs_are_written_whole_or_not_at_all(tmp_path):
    """44: two `simulate -o same.npz` at once left a torn file; every output is now a temporary file renamed
    over the old one (rabbit_hzd.files): an error while writing leaves the old file and no temporary."""
    from rabbit_hzd.files import atomic_path, write_text

    out = tmp_path / "r.json"
    write_text(out, "old")
    with pytest.raises(RuntimeError):
        with atomic_path(out) as staged:
            staged.write_text("half")
            raise RuntimeError("killed")
    assert out.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]
    assert _sim("simulate", "--steps", "1", "-o", str(tmp_path / "run.npz"), "--plot", str(tmp_path / "run.png")) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json", "run.npz", "run.png"]
    with np.load(tmp_path / "run.npz") as z:
        assert int(z["phase"].max()) >= 0 and z["x"].shape[1] == 14


def test_library_calls_refuse_bad_values_in_one_clear_error():
    """44: silent or traceback library calls: a record period of 0 / -3 / 2.5, a NaN state for a policy's
    correction, analyze_gait(None) and tol=nan, the vector env's step before reset and 10**7 environments, a
    sub-microsecond RK4 step, 10 000 torch threads."""
    import gymnasium as gym
    from gymnasium.error import ResetNeeded

    import rl  # noqa: F401  (registers the environments)
    from poincare import analyze_gait
    from rabbit_hzd import IOController, RabbitModel, Simulator
    from rabbit_hzd.gait import load_gait
    from rabbit_hzd.walking import WalkConfig
    from rl.ddpg_config import DDPGConfig

    g = load_gait("nominal")
    sim = Simulator(RabbitModel(g.params), IOController(g))
    for bad in (0, -3, 2.5):
        with pytest.raises(ValueError, match="record_every must be a whole number >= 1"):
            sim.run(g.x_plus, max_steps=1, record_every=bad)
    with pytest.raises(ValueError, match="non-finite"):
        load_policy("scale3").correction(np.full(14, np.nan))
    with pytest.raises(TypeError, match="gait must be a Gait"):
        analyze_gait(None)
    with pytest.raises(ValueError, match="tol must be a finite number"):
        analyze_gait(g, tol=float("nan"))
    with pytest.raises(ValueError, match="num_envs 10000000 is more than"):
        gym.make_vec("RabbitIO-v0", num_envs=10 ** 7)
    with pytest.raises(ResetNeeded):
        gym.make_vec("RabbitIO-v0", num_envs=2).step(np.zeros((2, 20)))
    with pytest.raises(ValueError, match="below 1e-06 s"):
        WalkConfig(dt=1e-12)
    with pytest.raises(ValueError, match="torch_threads 10000 is more than"):
        DDPGConfig(torch_threads=10_000)


@pytest.mark.parametrize("cli, argv", [("rabbit_lab.cli", ["simulate", "--steps", "1", "--json"]),
                                       ("rl.__main__", ["evaluate", "any.pt", "--json"])])
def test_json_into_a_closed_pipe_ends_quietly(cli, argv, monkeypatch):
    """44: `simulate --json | head -c 10` and `rl quality --json | head` ended in BrokenPipeError."""
    import importlib
    import io
    import os
    import sys

    r, w = os.pipe()
    os.close(r)  # the reader left
    out = io.TextIOWrapper(os.fdopen(w, "wb", buffering=0), write_through=True)
    monkeypatch.setattr(sys, "stdout", out)
    mod = importlib.import_module(cli)
    if argv[0] == "evaluate":  # the command's own work replaced by a long answer (the pipe is rl's main's)
        monkeypatch.setattr(mod, "_evaluate", lambda args: print("x" * 100_000) or 0)
    try:
        assert mod.main(argv) == 0
    finally:
        monkeypatch.undo()
        with contextlib_suppress():
            out.close()


def contextlib_suppress():
    import contextlib

    return contextlib.suppress(OSError, ValueError)


def test_numpy_numbers_are_numbers_and_a_plant_axis_gets_its_own_panels(tmp_path):
    """44: RabbitParams refused numpy float32 / int64; `sweep --plant-axis torso_scale=1,3 --plot` averaged the
    axis into one cell."""
    from rabbit_hzd import RabbitParams
    from rabbit_lab.plots import plot_sweep
    from rabbit_lab.sweep import make_grid, plant_axis, run_sweep

    p = RabbitParams(m_torso=np.float32(12.0), l_femur=np.int64(1)).scaled(np.float64(1.5))
    assert p.m_torso == 18.0 and isinstance(p.l_femur, float)
    rows = run_sweep(make_grid("nominal", ["io"], [1.0], [None], [0.1], steps=1,
                               plants=plant_axis(None, "torso_scale=1,3")), tmp_path / "s.csv", workers=1)
    fig = plot_sweep(rows)
    titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert len(titles) == 2 and any("torso_scale=3" in t for t in titles), titles


def test_a_cache_entry_that_is_a_directory_or_junk_leaves_no_temporary_and_is_named(monkeypatch, tmp_path):
    """44: an entry replaced by a directory ended in a traceback and left a tmp*.so.tmp; a junk library whose
    checksum file matches it ended in CasADi's dlopen traceback."""
    import casadi as ca

    from rabbit_hzd import compiled

    monkeypatch.setenv("RABBIT_HZD_CACHE", str(tmp_path))
    x = ca.SX.sym("x")
    fns = [ca.Function("f_cache_entry_test", [x], [x * x])]
    lib = compiled.compile_library("entry_test", fns, "entry-test")
    lib.unlink()
    lib.mkdir()
    with pytest.warns(RuntimeWarning, match="is a directory, not a library"):
        got, path = compiled.build_or_fallback("entry_test", fns, "entry-test")
    assert path is None and float(got["f_cache_entry_test"](3.0)) == 9.0  # the SX machine, the same function
    assert lib.is_dir() and not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    lib.rmdir()
    lib = compiled.compile_library("entry_test", fns, "entry-test")
    lib.write_bytes(b"not a library")
    compiled._checksum_path(lib).write_text(hashlib.sha256(b"not a library").hexdigest() + "\n")
    with pytest.warns(RuntimeWarning, match="does not load"):
        got, path = compiled.build_or_fallback("entry_test", fns, "entry-test")
    assert path == lib and float(got["f_cache_entry_test"](3.0)) == 9.0 and lib.read_bytes() != b"not a library"


def test_a_failed_or_interrupted_seed_starts_no_further_seed(tmp_path):
    """44: Ctrl-C on `rl train --seeds 0-3 --workers 2` started the next seed and trained it to the end: the
    queued seeds of a pool are cancelled when one fails or the run is interrupted."""
    from concurrent.futures.process import BrokenProcessPool

    from rl.seeds import _run_jobs

    from ._pool_jobs import interrupted_job, marker_job

    with pytest.raises(ValueError, match="job 0 fails"):
        _run_jobs(marker_job, [(str(tmp_path), k) for k in range(7)], workers=2, use_ray=False, ray_address=None)
    ran = sorted(p.name for p in tmp_path.iterdir())
    # the pool had handed at most one job beyond its two workers to its queue (jobs 2 and 3); the rest never ran
    assert not {"job4", "job5", "job6"} & set(ran), ran
    (tmp_path / "int").mkdir()
    with pytest.raises(BrokenProcessPool):  # the interrupted worker ended; the pool stops
        _run_jobs(interrupted_job, [(str(tmp_path / "int"), k) for k in range(7)], workers=2, use_ray=False,
                  ray_address=None)
    ran = sorted(p.name for p in (tmp_path / "int").iterdir())
    assert "job0" not in ran and not {"job4", "job5", "job6"} & set(ran), ran


def test_an_animation_of_a_huge_run_draws_a_bounded_ground_and_the_exit3_hint_names_what_can_help(capsys, tmp_path):
    """44: `animate` of a run scaled x1e6 drew millions of ground ticks (the window follows the hip now: a fixed
    number of ticks); the exit-3 hint suggested a larger --epsilon even at 1e300 (now only what can help)."""
    import matplotlib

    matplotlib.use("Agg")
    from types import SimpleNamespace

    from rabbit_hzd.cli import numerical_exit
    from rabbit_hzd.walking import MIN_DT, WalkConfig, walk
    from rabbit_lab.plots import animate

    rep = walk(load_gait_nominal(), WalkConfig(steps=1))
    run = {"t": rep.result.t, "x": rep.result.x * 1e6, "phase": rep.result.phase}
    anim = animate({"huge": run}, t_max=0.08, fps=25, path=tmp_path / "huge.gif")
    hatch = [a for a in anim.frame_artists if hasattr(a, "get_xdata") and len(a.get_xdata()) > 10]
    assert hatch and all(len(a.get_xdata()) < 200 for a in hatch)  # the ground's ticks: a window's worth
    failed = SimpleNamespace(numerical_failure=True, stop_reason="non_finite_torque", stop_detail="t = 0")
    assert numerical_exit(failed, WalkConfig(dt=MIN_DT, controller="io@epsilon=50")) == 3
    hint = capsys.readouterr().err
    assert "--epsilon" not in hint and "smaller --dt" not in hint and "--method dop853" in hint
    assert numerical_exit(failed, WalkConfig()) == 3 and "a larger --epsilon (now 0.1 s)" in capsys.readouterr().err


def load_gait_nominal():
    from rabbit_hzd.gait import load_gait

    return load_gait("nominal")
