"""Write docs/bad_inputs.md: the table of bad inputs and faults the package answers in one line (issue 44).

Run:  python scripts/bad_inputs_table.py [--check]

The rows are those of ``tests/test_bad_inputs.py`` (``ROWS``), each run by the test suite: its name, the exit
code the command gives, and a fragment of the one line it prints. ``--check`` exits 1 when the page is not
the rendering of the current rows (the suite runs it).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "bad_inputs.md"


def render() -> str:
    sys.path.insert(0, str(ROOT))
    import inspect

    from tests import test_bad_inputs, test_ddpg
    from tests.test_bad_inputs import ROWS

    lines = ["# Bad inputs and faults", "",
             "Every row is a bad input, a fault or an edge case, run by the test suite (`tests/test_bad_inputs.py`): "
             "the command or library call gives this exit code (2: a bad argument, named in one line; a library "
             "call \"exits\" 2 when it raises the documented error) and prints a line containing the fragment, never a "
             "traceback, and the files named in the test are unchanged. Written by "
             "`python scripts/bad_inputs_table.py` from the tests' rows.", "",
             f"{len(ROWS)} rows.", "", "| row | exit | the message says |", "|---|---|---|"]
    for name, _call, code, fragment, _files in ROWS:
        frag = fragment.replace("|", "\\|").replace("\n", " ")
        lines.append(f"| `{name}` | {code} | {frag or '—'} |")
    others = [(n, f) for n, f in vars(test_bad_inputs).items()
              if n.startswith("test_") and n != "test_bad_input" and inspect.isfunction(f) and f.__doc__]
    others += [(f"test_ddpg.{n}", f) for n, f in vars(test_ddpg).items()  # training's own (issue 44's rows)
               if n.startswith("test_") and inspect.isfunction(f) and (f.__doc__ or "").startswith("44:")]
    lines += ["", "## Faults tested on their own", "",
              "Cases a row cannot hold (several steps, concurrency, a library call's state), each a test of the same "
              "file (or of tests/test_ddpg.py, named so):", ""]
    for n, f in others:
        doc = " ".join(inspect.getdoc(f).split("\n\n")[0].split())
        lines.append(f"- `{n}`: {doc}")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 when docs/bad_inputs.md is not current")
    args = ap.parse_args(argv)
    text = render()
    if args.check:
        if not PAGE.exists() or PAGE.read_text() != text:
            print(f"{PAGE} is not the rendering of tests/test_bad_inputs.py's rows: run "
                  "python scripts/bad_inputs_table.py", file=sys.stderr)
            return 1
        print(f"{PAGE} is current ({text.count(chr(10))} lines)")
        return 0
    from rabbit_hzd.files import write_text

    write_text(PAGE, text)
    print(f"wrote {PAGE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
