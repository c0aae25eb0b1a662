"""The command lines whose output other scripts rely on: keys, arrays and exit codes.

The commands run in this process (:func:`tests.conftest.run_cli`: the same ``main(argv)`` the
console scripts call); :func:`test_console_scripts_start` runs each entry point once as a
subprocess.
"""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from .conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]


def _run(*args):
    return run_cli(*args, cwd=ROOT)


@pytest.mark.parametrize("argv", [
    ["rabbit_hzd", "simulate", "--steps", "1", "--json"],
    ["poincare", "--help"],
    ["bezier_gaits", "--help"],
    ["rl", "--help"],
])
def test_console_scripts_start(argv):
    """Each ``python -m`` entry point (the console scripts' targets) starts in a fresh interpreter."""
    r = subprocess.run([sys.executable, "-m", *argv], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    if "--json" in argv:
        assert json.loads(r.stdout)["steps_completed"] == 1
    else:
        assert "usage:" in r.stdout


def test_simulate_json_npz_and_plot(tmp_path):
    npz, png = tmp_path / "run.npz", tmp_path / "run.png"
    r = _run("rabbit_hzd", "simulate", "--gait", "nominal", "--scale", "1.5", "--steps", "3",
             "--torque-limit", "105", "--json", "-o", str(npz), "--plot", str(png))
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    for key in ("steps_completed", "stop_reason", "max_tracking_error", "peak_torque"):
        assert key in d
    assert d["steps_completed"] == 3 and d["stop_reason"] == "max_steps"
    assert 0.05 < d["max_tracking_error"] < 0.5 and 0 < d["peak_torque"] <= 105.0
    with np.load(npz) as f:
        t, x, u, imp = f["t"], f["x"], f["u"], f["impact_times"]
    assert x.shape == (len(t), 14) and u.shape == (len(t), 4) and len(imp) == 3
    assert np.all(np.diff(t) >= 0) and np.abs(u).max() <= 105.0 + 1e-9
    # x as the plant moved: the hip advances by about one step length per step
    assert x[-1, 0] - x[0, 0] > 2.5 * 0.3
    assert png.stat().st_size > 10000


def test_simulate_text_output_and_bad_arguments():
    r = _run("rabbit_hzd", "simulate", "--steps", "2")
    assert r.returncode == 0 and "steps walked: 2 of 2" in r.stdout and "peak torque" in r.stdout
    r = _run("rabbit_hzd", "simulate", "--epsilon", "-1")
    assert r.returncode == 2 and "epsilon must be positive" in r.stderr
    r = _run("rabbit_hzd", "simulate", "--gait", "no_such_gait")
    assert r.returncode != 0 and "no_such_gait" in (r.stderr + r.stdout)


def test_demo_runs(tmp_path):
    out = tmp_path / "demo.png"
    r = _run("rabbit_hzd", "demo", "--steps", "3", "--out", str(out))
    assert r.returncode == 0, r.stderr
    # the headline comes first: at scale 3 the original falls, RL-enhanced and the oracle walk
    rl_part = r.stdout.split("gait 'nominal'")[0].splitlines()
    head = [ln for ln in rl_part if ln.startswith("mass/inertia x 3.0")]
    assert [ln.split()[3] for ln in head] == ["io", "rl:scale3", "clf-qp", "oracle"], head
    assert int(head[0].split()[-5]) < 3 and head[1].split()[-5] == head[3].split()[-5] == "3"
    # the CLF-QP on the nominal model is in the comparison at every setting (scale 3: it falls too)
    qp = [ln for ln in rl_part if " clf-qp " in ln]
    assert len(qp) == 3 and int(qp[0].split()[-5]) < 3, qp
    # each shipped policy walks (3 steps here) where the original controller falls
    for name in ("rl:scale1.5", "rl:scale3", "rl:sat45"):
        line = next(ln for ln in rl_part if name in ln)
        assert line.split()[-5] == "3" and "max_steps" in line, line
    originals = [ln for ln in rl_part if " io " in ln]
    assert len(originals) == 3 and all(int(ln.split()[-5]) < 3 for ln in originals), originals
    assert "oracle" in r.stdout.split("gait 'nominal'")[1]
    for name in ("demo.png", "demo_rl.png", "demo_nominal.png", "demo_stick.png", "demo_scale3.gif",
                 "demo_summary.md"):
        assert (tmp_path / name).exists(), name
    summary = (tmp_path / "demo_summary.md").read_text()
    assert "| mass/inertia x 3.0 | rl:scale3 | 3 | max_steps |" in summary
    from PIL import Image
    with Image.open(tmp_path / "demo_scale3.gif") as im:
        assert im.n_frames > 10


def test_animate_cli_from_simulate_runs(tmp_path):
    a, b = tmp_path / "rl.npz", tmp_path / "io.npz"
    r = _run("rabbit_hzd", "simulate", "--gait", "rl_trajectory1", "--scale", "3", "--controller", "rl",
             "--policy", "scale3", "--steps", "2", "-o", str(a))
    assert r.returncode == 0, r.stderr
    r = _run("rabbit_hzd", "simulate", "--gait", "rl_trajectory1", "--scale", "3", "--steps", "2",
             "-o", str(b))
    assert r.returncode == 0, r.stderr
    with np.load(b) as f:
        assert bool(f["fell"]) and str(f["stop_reason"]) != "max_steps"
    gif = tmp_path / "walk.gif"
    r = _run("rabbit_hzd", "animate", str(a), str(b), "-o", str(gif), "--fps", "10", "--t-max", "0.5",
             "--labels", "RL,original")
    assert r.returncode == 0, r.stderr
    assert "6 frames at 10 fps" in r.stdout and gif.exists()
    r = _run("rabbit_hzd", "animate", str(a), "-o", str(tmp_path / "w.gif"), "--labels", "a,b")
    assert r.returncode == 2 and "--labels" in r.stderr
    r = _run("rabbit_hzd", "animate", str(tmp_path / "missing.npz"), "-o", str(tmp_path / "w.gif"))
    assert r.returncode == 2 and "missing.npz" in r.stderr and "Traceback" not in r.stderr
    np.savez(tmp_path / "bad.npz", t=np.zeros(3))
    r = _run("rabbit_hzd", "animate", str(tmp_path / "bad.npz"), "-o", str(tmp_path / "w.gif"))
    assert r.returncode == 2 and "no x, phase" in r.stderr
    r = _run("rabbit_hzd", "animate", str(a), "-o", str(tmp_path / "w.png"))
    assert r.returncode == 2 and ".gif or .mp4" in r.stderr
    r = _run("rabbit_hzd", "animate", str(a), "--fps", "0")
    assert r.returncode == 2 and "--fps" in r.stderr
    import shutil
    if shutil.which("ffmpeg") is None:
        r = _run("rabbit_hzd", "animate", str(a), "--mp4", "-o", str(tmp_path / "w.mp4"))
        assert r.returncode == 2 and "ffmpeg" in r.stderr


def test_simulate_output_paths_and_poincare_without_orbit(tmp_path):
    import json

    run = lambda *a: run_cli(*a, cwd=tmp_path)
    p = run("rabbit_hzd", "simulate", "--steps", "1", "-o", str(tmp_path / "nodir" / "run.npz"))
    assert p.returncode == 2 and "does not exist" in p.stderr and "Traceback" not in p.stderr
    p = run("rabbit_hzd", "simulate", "--steps", "1", "-o", "run_noext")
    assert p.returncode == 0 and "saved run_noext.npz" in p.stdout and (tmp_path / "run_noext.npz").exists()
    p = run("poincare", "--scale", "3", "--json")  # the original controller falls at scale 3
    assert p.returncode == 1
    out = json.loads(p.stdout)
    assert out["stable"] is False and "fell" in out["reason"]


def _shifted_gait(tmp_path):
    from rabbit_hzd.gait import Gait, load_gait

    d = load_gait("nominal").to_dict()
    alpha = np.array(d["alpha"])
    alpha[0, 0] += 0.3  # the first Bezier coefficient of q1 no longer matches x+
    d["alpha"] = alpha.tolist()
    return Gait.from_dict(d).save(tmp_path / "shifted.json")


def test_inconsistent_gaits_are_refused_unless_asked(tmp_path):
    from rabbit_hzd.gait import load_gait
    from rabbit_hzd.walking import GaitInconsistentError, WalkConfig, gait_consistency, walk

    path = _shifted_gait(tmp_path)
    r = _run("rabbit_hzd", "simulate", "--gait", str(path), "--steps", "2")
    assert r.returncode == 2 and "virtual constraints at x+" in r.stderr and "--no-check" in r.stderr
    r = _run("rabbit_hzd", "simulate", "--gait", str(path), "--steps", "2", "--no-check", "--json")
    assert r.returncode == 0 and json.loads(r.stdout)["max_tracking_error"] > 0.29
    assert gait_consistency(load_gait("nominal")) == []
    with pytest.raises(GaitInconsistentError, match="virtual constraints at x\\+"):
        walk(load_gait(path), WalkConfig(steps=1))
    assert walk(load_gait(path), WalkConfig(steps=1), check=False).steps_completed == 1
    # the full check marks the failing line, not only the verdict
    r = _run("bezier_gaits", "check", str(path))
    lines = r.stdout.splitlines()
    assert r.returncode != 0
    assert any(ln.startswith("virtual constraints") and ln.endswith("FAIL") for ln in lines)
    assert any(ln.startswith("periodicity") and ln.endswith("ok") for ln in lines)
    assert "FAIL (" in lines[-1] and "virtual_constraints" in lines[-1]


def test_check_output_into_a_closed_pipe_is_quiet():
    p = subprocess.Popen([sys.executable, "-m", "bezier_gaits", "check", "nominal"], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    p.stdout.close()  # the reader is gone before the report is written, like `| head -0`
    err = p.stderr.read()
    p.wait(timeout=300)
    assert "BrokenPipeError" not in err and "Traceback" not in err


def test_poincare_refuses_an_inconsistent_gait(tmp_path):
    r = _run("poincare", "--gait", str(_shifted_gait(tmp_path)))
    assert r.returncode == 2 and "consistency" in r.stderr and "--no-check" in r.stderr


def test_animate_cli_refuses_bad_values(tmp_path):
    a = tmp_path / "rl.npz"
    r = _run("rabbit_hzd", "simulate", "--steps", "1", "-o", str(a))
    assert r.returncode == 0, r.stderr
    np.save(tmp_path / "arr.npy", np.zeros(3))
    with np.load(a) as f:
        d = {k: f[k] for k in f.files}
    d["phase"] = d["phase"][:-1]
    np.savez(tmp_path / "short.npz", **d)
    for args, msg in (([str(tmp_path / "arr.npy")], "single array"), ([str(a), "--dpi", "0"], "--dpi"),
                      ([str(tmp_path / "short.npz")], "do not agree"), ([str(a), "--t-max", "-1"], "--t-max"),
                      ([str(a), "--speed", "0"], "--speed")):
        r = _run("rabbit_hzd", "animate", *args, "-o", str(tmp_path / "w.gif"))
        assert r.returncode == 2 and msg in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)


def _wait_until_walking(pid: int, timeout: float = 30.0) -> None:
    """Until the process ``pid`` has mapped a library of the compile cache (its imports done, its walk
    starting; Linux's /proc), then 0.2 s more; without /proc, 4 s."""
    import time

    from rabbit_hzd.compiled import cache_dir

    maps = Path(f"/proc/{pid}/maps")
    if not maps.exists():
        time.sleep(4.0)
        return
    cache, end = str(cache_dir().resolve()), time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            if cache in maps.read_text():
                break
        except OSError:  # the process ended
            return
        time.sleep(0.05)
    time.sleep(0.2)


def test_ctrl_c_ends_a_command_in_one_line_not_a_traceback():
    import signal
    import subprocess
    import sys

    # a shell's background job (e.g. `make test &`) inherits SIGINT ignored, and Python then installs no handler:
    # the child gets the terminal's default disposition, as a command typed at a prompt has
    p = subprocess.Popen([sys.executable, "-m", "rabbit_hzd", "simulate", "--steps", "100000", "--no-check"],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        _wait_until_walking(p.pid)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
    finally:
        p.kill()  # never leave a 100 000-step walk running
    assert p.returncode == 130 and "interrupted" in err and "Traceback" not in err, err
