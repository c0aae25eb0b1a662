"""Without a C compiler the package falls back to CasADi's SX virtual machine, with a warning."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from rabbit_hzd import JointPD, simulate

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = r"""
import json, warnings
import numpy as np
from rabbit_hzd import RabbitModel, JointPD, simulate
from rabbit_hzd.states import standing_state
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    m = RabbitModel()
    x0 = standing_state(m)
    D = m.D(x0[:7])
    res = simulate(m, JointPD(x0[2:6], kp=300.0, kd=30.0), x0, max_steps=1, dt=4e-3)
    # a held input sampled from Python (the RL path) on the SX fallback
    ref = x0[2:6]
    held = simulate(m, lambda t, x: 300 * (ref - x[2:6]) - 30 * x[9:13], x0, max_steps=1,
                    control_period=8e-3, dt=4e-3)
print(json.dumps({"library": str(m.library), "D": D.tolist(), "t_impact": res.impact_times.tolist(),
                  "t_impact_held": held.impact_times.tolist(), "x_plus_held": held.post_impact_states.tolist(),
                  "compiled": res.stats["compiled"],
                  "warnings": [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]}))
"""


def test_sx_fallback_without_compiler(model, tmp_path):
    env = dict(os.environ, RABBIT_HZD_COMPILE="0", RABBIT_HZD_CACHE=str(tmp_path))
    r = subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["library"] == "None" and out["compiled"] is False
    assert out["warnings"] and all("\n" not in w for w in out["warnings"])
    assert any("virtual machine" in w for w in out["warnings"])
    assert not list(tmp_path.glob("*.so"))
    # same numbers as the compiled path
    from rabbit_hzd.states import standing_state
    x0 = standing_state(model)
    assert np.allclose(out["D"], model.D(x0[:7]), atol=1e-12)
    ref = simulate(model, JointPD(x0[2:6], kp=300.0, kd=30.0), x0, max_steps=1, dt=4e-3)
    assert abs(out["t_impact"][0] - ref.impact_times[0]) < 1e-10
    q = x0[2:6]
    held = simulate(model, lambda t, x: 300 * (q - x[2:6]) - 30 * x[9:13], x0, max_steps=1,
                    control_period=8e-3, dt=4e-3)
    assert len(out["t_impact_held"]) == 1
    assert abs(out["t_impact_held"][0] - held.impact_times[0]) < 1e-10
    assert np.allclose(out["x_plus_held"], held.post_impact_states, atol=1e-9)


def test_processes_that_need_one_library_at_once_build_it_once(tmp_path, monkeypatch):
    """compile_library holds a lock per library: a second builder waits, then loads the first's."""
    import threading
    import time

    import casadi as ca

    from rabbit_hzd import compiled

    monkeypatch.setenv("RABBIT_HZD_CACHE", str(tmp_path))
    x = ca.SX.sym("x")
    f = ca.Function("lock_probe", [x], [2 * x])
    builds = []
    real = compiled._build

    def slow_build(*args):
        builds.append(threading.get_ident())
        time.sleep(0.3)  # long enough for the other thread to arrive while this one builds
        real(*args)

    monkeypatch.setattr(compiled, "_build", slow_build)
    out = []
    threads = [threading.Thread(target=lambda: out.append(compiled.compile_library("lockprobe", [f], "k")))
               for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(builds) == 1 and len(out) == 2 and out[0] == out[1] and out[0].exists()
    assert not list(tmp_path.glob("*.lock"))


CLF_SCRIPT = r"""
import json, warnings
from rabbit_hzd.gait import load_gait
from rabbit_hzd.controllers import named_controller
from rabbit_hzd.walking import WalkConfig, build_closed_loop
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    loop = build_closed_loop(load_gait("rl_trajectory1"), WalkConfig(controller=named_controller("clf-qp"), steps=1))
    res = loop.run()
print(json.dumps({"law": type(loop.simulator.law).__name__, "t_impact": res.impact_times.tolist(),
                  "qp": res.stats["qp"], "warnings": [str(w.message) for w in caught
                                                      if issubclass(w.category, RuntimeWarning)]}))
"""


def test_the_clf_qp_without_a_compiler_is_sampled_from_python_and_says_so(tmp_path):
    """No compiler: the compiled solver cannot run, so the QP is sampled from Python with daqp, with a warning,
    and walks as the compiled loop does (unbounded, both solvers exact to far below the trajectory's scale)."""
    env = dict(os.environ, RABBIT_HZD_COMPILE="0", RABBIT_HZD_CACHE=str(tmp_path))
    r = subprocess.run([sys.executable, "-c", CLF_SCRIPT], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["law"] == "HeldTorque" and out["qp"]["solver"] == "daqp" and out["qp"]["failed"] == 0
    assert any("goldfarb-idnani" in w and "C compiler" in w for w in out["warnings"])
    from rabbit_hzd.controllers import named_controller
    from rabbit_hzd.gait import load_gait
    from rabbit_hzd.walking import WalkConfig, build_closed_loop

    ref = build_closed_loop(load_gait("rl_trajectory1"), WalkConfig(controller=named_controller("clf-qp"),
                                                                    steps=1)).run()
    assert ref.stats["qp"]["solver"] == "goldfarb-idnani" and ref.stats["qp"]["solves"] == out["qp"]["solves"]
    assert abs(out["t_impact"][0] - ref.impact_times[0]) < 1e-8
