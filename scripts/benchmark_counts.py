"""Run the benchmarks of docs/benchmarks.md, store their outputs and counts, and put the outputs on the page.

Run:  python scripts/benchmark_counts.py [--docs DIR] [--quick] [--render] [--entry NAME ...]

Every block and table of ``DIR/benchmarks.md`` that a benchmark printed is data in ``DIR/benchmark_counts.json``:

- without ``--entry``: runs ``benchmarks/bench_simulator.py --counts`` and ``benchmarks/bench_walking.py --counts``
  in this process, as ``python FILE`` would (about 4 minutes on an idle machine), stores per benchmark the
  command, the CPU, the date, the counting figures and the printed output, and replaces the code blocks of the
  page's first two sections by the stored outputs;
- ``--entry NAME`` (one of :data:`SECTIONS`, repeatable): runs that section's heading command and stores its
  output as the section's newest run (``sections.NAME.runs``), shown on the page as a new block after the
  section's stored ones, and the section's run summary (dates and the ranges of its ratios over every stored
  run) rendered again;
- ``--quick``: the benchmarks' smoke sizes, for a trial (the numbers meaningless);
- ``--render``: only the page from the JSON (nothing run).

A section's runs are what its command printed: the runs of this script, and the outputs pasted onto the page
before it existed (``source`` says which); ``quoted`` holds the last lines the prose quotes from runs whose
whole output was not kept. ``tests/test_benchmark_counts.py`` holds every block, table and quoted last line of the
page to the JSON, the summaries to their runs, and regenerates the counts. The prose around the blocks is
hand-written: re-read it against a new run.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import re
import runpy
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = {"simulator": "bench_simulator.py", "walking": "bench_walking.py"}

SECTIONS: dict[str, tuple[str, list[str], list[str], tuple[str, ...]]] = {
    "plants": ("bench_plants.py", ["--baseline-tree", "/tmp/before"], ["--plants", "2", "--repeats", "1"],
               ("new_plant_ms", "ratio")),
    "gait_optimizer": ("bench_gait_optimizer.py", [], ["--repeat", "1", "--processes", "1", "--nodes", "9",
                                                       "--family-plants", "1", "--family-rounds", "0"],
                       ("solve_seconds", "family_command_seconds")),
    "family_measure": ("bench_family_measure.py", ["--plants", "40", "--workers", "2", "--baseline-tree",
                                                   "/tmp/before", "--baseline-plants", "8"],
                       ["--plants", "1", "--workers", "1", "--repeat", "1", "--steps", "1", "--in-process"],
                       ("ratio",)),
    "ddpg": ("bench_ddpg.py", [], ["--threads", "1", "--repeats", "1", "--updates", "2", "--batches", "8",
                                   "--no-sb3"], ("update_ms_b64", "act_us")),
    "rl_env": ("bench_rl_env.py", [], ["--repeats", "1", "--periods", "4", "--train-steps", "20", "--batch-size",
                                       "8", "--num-envs", "2"], ("env_step_us", "bare_step_us")),
    "sweep": ("bench_sweep.py", ["--repeats", "3"], ["--repeats", "1", "--no-ray", "--steps", "1"],
              ("scaling", "ray_overhead_fraction")),
    "rl_learners": ("bench_rl_learners.py", ["--setting", "scale3", "--seeds", "0", "1", "2", "--steps", "30000",
                                             "--workers", "2"],
                    ["--setting", "scale3", "--seeds", "0", "--steps", "20", "--eval-every", "20", "--algos", "DDPG",
                     "--workers", "1"], ("ratio",)),
    "clf_qp": ("bench_clf_qp.py", [], ["--repeat", "1", "--steps", "1", "--states", "4"], ("ratio", "qp_share")),
    "mujoco": ("bench_mujoco.py", ["--repeat", "5"], ["--steps", "2", "--python-steps", "1", "--repeat", "1"],
               ("mujoco_ratio", "mujoco_python_ratio")),
}
"""Section entry -> (script, its heading's arguments, its smoke arguments for ``--quick``, the keys of its last line
whose ranges the section's summary gives)."""

LEARNERS_JSON = "bench_rl_learners/scale3.json"
"""The results ``bench_rl_learners.py``'s heading command writes (its table is rendered from them)."""


def section_header(entry: str) -> str:
    """The page's section heading of a benchmark entry."""
    if entry in BENCHMARKS:
        return f"## `python benchmarks/{BENCHMARKS[entry]}`"
    script, args, _, _ = SECTIONS[entry]
    return f"## `{' '.join(['python', 'benchmarks/' + script, *args])}`"


def section_span(page: str, entry: str) -> tuple[int, int]:
    """Start and end offsets of ``entry``'s section of ``page`` (its heading to the next ``## ``)."""
    start = page.index(section_header(entry) + "\n")
    nxt = page.find("\n## ", start + 1)
    return start, len(page) if nxt < 0 else nxt + 1


def code_block(page: str, entry: str) -> tuple[int, int]:
    """Start and end offsets of the first code block's body in ``entry``'s section of ``page``."""
    i = page.index(section_header(entry))
    start = page.index("```\n", i) + 4
    return start, page.index("```\n", start)


def last_line_values(line: str) -> dict[str, float | str]:
    """The ``key=value`` pairs of a benchmark's last line (numbers as floats)."""
    out: dict[str, float | str] = {}
    for token in line.split():
        key, _, value = token.partition("=")
        try:
            out[key] = float(value)
        except ValueError:
            out[key] = value
    return out


def is_last_line(text: str) -> bool:
    """Whether ``text`` (whitespace-separated) is all ``key=value`` pairs, as a benchmark's last line is."""
    tokens = text.split()
    return bool(tokens) and all(re.fullmatch(r"[a-z][a-z0-9_.\-]*=[^\s=]+", t) for t in tokens)


def run_last_lines(run: dict) -> list[str]:
    """The ``key=value`` lines of a stored run's output."""
    return [ln.strip() for ln in run["output"].splitlines() if is_last_line(ln)]


def shown(run: dict) -> str:
    """The text of a stored run as the page shows it: a fenced block of its output, or its markdown table(s)."""
    return f"```\n{run['output']}```\n" if run["shown"] == "block" else run["output"]


def learners_table(rows: list[dict]) -> str:
    """``bench_rl_learners.py``'s results as the page's markdown table."""
    def fmt(v, f="{:.2f}"):
        return "—" if v is None else f.format(v)

    def sig(v):  # two decimals below 10, one below 100, none above
        return "—" if v is None else f"{v:.{2 if v < 10 else 1 if v < 100 else 0}f}"

    lines = ["| learner | seed | walker at [steps] | [min] | env steps/s | loss / exact | at bounds | peak / oracle "
             "| du error | goals |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        f, fin = r["first_walker"], r["final"]
        goals = "yes" if fin["core_goals_met"] and r["final_walk20"] >= 20 else "no"
        lines.append(f"| {r['learner']} | {r['seed']} | {fmt(f and f['step'], '{:d}')} | "
                     f"{fmt(f and f['wall_s'] / 60, '{:.1f}')} | {r['env_steps_per_s']:.0f} | "
                     f"{sig(fin['loss_ratio_exact'])} | {fmt(fin['saturated_fraction'])} | "
                     f"{sig(fin['peak_torque_ratio_oracle'])} | {fmt(fin['added_torque_rel_error'])} | {goals} |")
    return "\n".join(lines) + "\n"


def _fmt_range(values: list[float]) -> str:
    lo, hi = min(values), max(values)
    return f"{lo:g}" if lo == hi else f"{lo:g}-{hi:g}"


def summary(entry: str, data: dict) -> str:
    """The section's run summary: its stored runs' dates and the ranges of its ratios over every stored run."""
    keys = SECTIONS[entry][3]
    dated = [(r["date"], last_line_values(ln)) for r in data["runs"] for ln in run_last_lines(r)]
    own = [q for q in data.get("quoted", []) if "command" not in q]  # not the lines of other benchmarks it quotes
    dated += [(q["date"], last_line_values(q["line"])) for q in own]
    dates = sorted({r["date"] for r in data["runs"]} | {q["date"] for q in own})
    if not dates:
        return (f"<!-- runs:{entry} -->\n*Stored runs*: none yet (`python scripts/benchmark_counts.py --entry {entry}` "
                "adds one).\n<!-- /runs -->\n")
    parts = []
    for key in keys:
        vals = [v[key] for _, v in dated if isinstance(v.get(key), float)]
        if vals:
            parts.append(f"`{key}` {_fmt_range(vals)} ({len(vals)} run{'s' if len(vals) > 1 else ''})")
    n = len(data["runs"]) + sum(1 for q in own if "of_run" not in q)  # a quote of a stored run is that run
    return (f"<!-- runs:{entry} -->\n*Stored runs* (`docs/benchmark_counts.json`, `sections.{entry}`; "
            f"`python scripts/benchmark_counts.py --entry {entry}` adds one): {n}, "
            f"{dates[0] if len(dates) == 1 else dates[0] + ' to ' + dates[-1]}; over them "
            + ", ".join(parts) + ".\n<!-- /runs -->\n")


def render(page: str, stored: dict) -> str:
    """``page`` with each counted entry's code block replaced by its stored output, every section's run summary
    rendered from its runs, and the learners' table from their results (``stored['learners']``, when given)."""
    for entry in BENCHMARKS:
        start, end = code_block(page, entry)
        page = page[:start] + stored[entry]["output"] + page[end:]
    for entry, data in stored.get("sections", {}).items():
        start, end = section_span(page, entry)
        body = page[start:end]
        text = summary(entry, data)
        body = re.sub(rf"<!-- runs:{entry} -->\n.*?<!-- /runs -->\n", lambda _, t=text: t, body, flags=re.S)
        page = page[:start] + body + page[end:]
    if stored.get("learners") is not None:
        start, end = section_span(page, "rl_learners")
        body = page[start:end]
        i = body.index("| learner | seed |")
        j = body.index("\n\n", i) + 1
        page = page[:start] + body[:i] + learners_table(stored["learners"]) + body[j:] + page[end:]
    return page


def machine_of(output: str) -> tuple[str, str]:
    """(CPU, date) from a benchmark's first line (``benchmarks/_timing.py``'s ``machine: CPU, N CPUs; DATE ...``)."""
    m = re.match(r"machine: (.+?), \d+ CPUs; (\d{4}-\d\d-\d\d) ", output)
    if m is None:
        raise SystemExit("error: the benchmark's output does not start with its machine line")
    return m.group(1), m.group(2)


def add_run(page: str, stored: dict, entry: str, output: str, source: str) -> str:
    """Store ``output`` as ``entry``'s newest run and show it on the page before the section's run summary."""
    cpu, date = machine_of(output)
    run = {"date": date, "cpu": cpu, "source": source, "shown": "block", "output": output}
    stored.setdefault("sections", {}).setdefault(entry, {"runs": [], "quoted": []})["runs"].append(run)
    start, end = section_span(page, entry)
    body = page[start:end]
    i = body.index(f"<!-- runs:{entry} -->")
    body = body[:i] + f"Run of {date} on {cpu}, stored by `{source}`:\n\n" + shown(run) + "\n" + body[i:]
    return page[:start] + body + page[end:]


QPOASES_BANNER = re.compile(r"\nqpOASES -- An Implementation of the Online Active Set Strategy\.\n.*?"
                            r"See the GNU Lesser General Public License for more details\.\n\n", re.S)
"""The license banner qpOASES prints at each solver's construction (dropped from a stored output)."""


def without_banners(output: str) -> str:
    """A benchmark's output without qpOASES's license banners (printed by the library, not the benchmark)."""
    return QPOASES_BANNER.sub("", output)


def run_benchmark(script: str, args: list[str]) -> str:
    """``python benchmarks/SCRIPT ARGS`` in this process (``runpy``, its own ``sys.argv``): what it printed, without
    qpOASES's license banners (:func:`without_banners`)."""
    path = ROOT / "benchmarks" / script
    out, old = io.StringIO(), sys.argv
    sys.argv = [str(path), *args]
    try:
        with contextlib.redirect_stdout(out):
            runpy.run_path(str(path), run_name="__main__")
    except SystemExit as exc:
        if exc.code not in (0, None):
            raise SystemExit(f"error: {script} failed (exit {exc.code})") from None
    finally:
        sys.argv = old
    return without_banners(out.getvalue())


def _learners(docs: Path) -> list[dict] | None:
    path = docs / LEARNERS_JSON
    return json.loads(path.read_text()) if path.exists() else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--docs", default=str(ROOT / "docs"), help="the results directory (default ./docs)")
    ap.add_argument("--quick", action="store_true", help="the benchmarks' smoke sizes (a trial)")
    ap.add_argument("--render", action="store_true", help="only put the stored outputs on the page")
    ap.add_argument("--entry", action="append", default=[], metavar="NAME",
                    help=f"run this section's heading command and store it as its newest run: {', '.join(SECTIONS)}")
    args = ap.parse_args(argv)
    docs = Path(args.docs)
    page_path, json_path = docs / "benchmarks.md", docs / "benchmark_counts.json"
    if not page_path.exists():
        print(f"error: --docs {docs}: no benchmarks.md there (give the results directory)", file=sys.stderr)
        return 2
    bad = [e for e in args.entry if e not in SECTIONS]
    if bad:
        print(f"error: --entry {bad[0]}: not a section of the page; one of {', '.join(SECTIONS)}", file=sys.stderr)
        return 2
    if args.entry and args.quick and docs.resolve() == (ROOT / "docs").resolve():
        print("error: --entry with --quick would store a smoke-size run in the repository's own docs/; give --docs "
              "a copy for a trial", file=sys.stderr)
        return 2
    if args.render and args.entry:
        print("error: --render runs nothing; give it without --entry", file=sys.stderr)
        return 2
    from rabbit_hzd.files import write_text

    page = page_path.read_text()
    if args.render or args.entry:
        if not json_path.exists():
            flag = "--render" if args.render else "--entry"
            print(f"error: {flag}: no {json_path} (run without {flag} first)", file=sys.stderr)
            return 2
        stored = json.loads(json_path.read_text())
    else:
        old = json.loads(json_path.read_text()) if json_path.exists() else {}
        stored = {"schema": 2, "about": "The benchmark outputs of docs/benchmarks.md: per counted benchmark "
                  "(simulator, walking) its counting figures (f evals, periods, return-map evaluations: deterministic) "
                  "and printed output; per other section (sections.NAME) the runs its heading command printed and the "
                  "last lines its prose quotes. Written by `python scripts/benchmark_counts.py`; held and regenerated "
                  "by tests/test_benchmark_counts.py.", "sections": old.get("sections", {})}
        for entry, script in BENCHMARKS.items():
            with tempfile.TemporaryDirectory() as tmp:
                counts = Path(tmp) / "counts.json"
                print(f"running benchmarks/{script}" + (" --quick" if args.quick else ""), flush=True)
                output = run_benchmark(script, ["--counts", str(counts), *(["--quick"] if args.quick else [])])
                data = json.loads(counts.read_text())
            data["command"] = f"python benchmarks/{script}" + (" --quick" if args.quick else "")
            data["output"] = output
            stored[entry] = data
            print(output.strip().splitlines()[-1], flush=True)  # the benchmark's last line
    for entry in args.entry:
        script, heading_args, quick_args, _ = SECTIONS[entry]
        run_args = list(quick_args if args.quick else heading_args)
        with tempfile.TemporaryDirectory() as tmp:
            if entry == "rl_learners":  # its resumable results in a fresh directory, the table's JSON to docs
                run_args += ["--out", str(Path(tmp) / "learners")]
            print(f"running benchmarks/{script} {' '.join(run_args)}", flush=True)
            output = run_benchmark(script, run_args)
            if entry == "rl_learners" and not args.quick:
                write_text(docs / LEARNERS_JSON, (Path(tmp) / "learners" / "scale3.json").read_text())
        source = f"python scripts/benchmark_counts.py --entry {entry}" + (" --quick" if args.quick else "")
        page = add_run(page, stored, entry, output, source)
        print(output.strip().splitlines()[-1], flush=True)
    if not args.render:
        write_text(json_path, json.dumps(stored, indent=1) + "\n")
    write_text(page_path, render(page, {**stored, "learners": _learners(docs)}))
    print(f"wrote {json_path} and the blocks of {page_path}" if not args.render else f"wrote the blocks of {page_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
