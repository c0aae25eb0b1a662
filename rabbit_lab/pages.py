"""Results pages as data: sections of prose and tables, saved as JSON and rendered to Markdown.

An experiment builds a :class:`Page` (headings, text lines, tables whose rows hold both the
printed cells and the measured values), saves it with :meth:`Page.to_json`, and the Markdown
page is :func:`render` of that JSON. Nothing parses Markdown back: :func:`read_tables` reads
the tables of a saved page, section heading -> rows (column -> printed cell).

JSON layout (``schema`` 1)::

    {"schema": 1, "title": str, "sections": [
        {"title": str, "blocks": [
            {"text": [str, ...]} |
            {"table": {"columns": [str, ...],
                       "rows": [{"cells": [str, ...], "data": {...}}, ...]}}]}],
     "data": {...}}

``title`` of the first section is ``""`` (the text before the first heading). Column names
and cells are plain text; :func:`render` escapes the ``|`` inside them.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rabbit_hzd.files import write_text

__all__ = ["Page", "Table", "render", "read_page", "read_tables", "rerender", "SCHEMA", "layout_problem"]

SCHEMA = 1
"""Version of the JSON layout written by :meth:`Page.to_json`."""


@dataclass
class Table:
    """One table: column names and rows (printed cells plus the values they print)."""

    columns: list[str]
    """Column headers, plain text."""
    rows: list[dict[str, Any]] = field(default_factory=list)
    """``{"cells": [str, ...], "data": {...}}`` per row."""

    def row(self, cells: list[str], data: dict[str, Any] | None = None) -> None:
        """Append a row: ``cells`` as printed (at most one per column), ``data`` the measured values."""
        cells = [str(c) for c in cells]
        if len(cells) > len(self.columns):
            raise ValueError(f"table row has {len(cells)} cells for {len(self.columns)} columns: {cells}")
        self.rows.append({"cells": cells, "data": _jsonable(data or {})})


class Page:
    """A results page under construction: :meth:`section`, :meth:`text` (or ``+=``), :meth:`table`."""

    def __init__(self, title: str):
        self.title = title
        self.sections: list[dict[str, Any]] = [{"title": "", "blocks": []}]
        self.data: dict[str, Any] = {}

    def section(self, title: str) -> None:
        """Start a section (rendered ``## title``)."""
        self.sections.append({"title": title, "blocks": []})

    def text(self, lines: list[str] | str) -> None:
        """Append lines of Markdown prose (a string is one line)."""
        lines = [lines] if isinstance(lines, str) else list(lines)
        blocks = self.sections[-1]["blocks"]
        if blocks and "text" in blocks[-1]:
            blocks[-1]["text"].extend(lines)
        else:
            blocks.append({"text": lines})

    def __iadd__(self, lines: list[str]) -> Page:
        self.text(lines)
        return self

    def append(self, line: str) -> None:
        """One line of prose (as ``list.append``)."""
        self.text([line])

    def table(self, columns: list[str]) -> Table:
        """Start a table in the current section; fill it with :meth:`Table.row`."""
        t = Table(list(columns))
        self.sections[-1]["blocks"].append({"table": t})
        return t

    def as_dict(self) -> dict[str, Any]:
        """The page as JSON-safe data (the layout of the module docstring)."""
        secs = []
        for s in self.sections:
            blocks = [{"table": {"columns": b["table"].columns, "rows": b["table"].rows}} if "table" in b
                      else {"text": list(b["text"])} for b in s["blocks"]]
            secs.append({"title": s["title"], "blocks": blocks})
        return {"schema": SCHEMA, "title": self.title, "sections": secs, "data": _jsonable(self.data)}

    def to_json(self, path: str | Path) -> None:
        """Write :meth:`as_dict` to ``path``."""
        write_text(path, json.dumps(self.as_dict(), indent=1, ensure_ascii=False) + "\n")

    def finish(self, data_path: str | Path, out: str | Path, wall: float, **data: Any) -> None:
        """Close a generated page: the line ``Generated in N s.``, ``data`` plus the wall time and
        the platform into :attr:`data`, the JSON to ``data_path`` and its Markdown to ``out``."""
        import platform

        self.append(f"Generated in {wall:.0f} s.")
        self.data.update(data, wall_s=wall, python=platform.python_version(), machine=platform.machine())
        self.to_json(data_path)
        write_text(out, render(self.as_dict()))
        print(f"wrote {data_path} and {out}")


def _jsonable(v: Any) -> Any:
    """Plain JSON values: numpy scalars and arrays to Python, tuples to lists, NaN/inf to None."""
    import math

    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if hasattr(v, "tolist"):
        return _jsonable(v.tolist())
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _escape(cell: str) -> str:
    return cell.replace("|", "\\|")


def read_page(path: str | Path) -> dict[str, Any]:
    """A page written by :meth:`Page.to_json`, checked for its layout.

    Raises
    ------
    ValueError
        If the file is not JSON or not a page of schema :data:`SCHEMA` (the message names
        the file and how to regenerate it).
    """
    path = Path(path)
    try:
        page = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not JSON ({e}); regenerate the page with the experiment that writes it") from e
    if not isinstance(page, dict) or page.get("schema") != SCHEMA or not isinstance(page.get("sections"), list):
        raise ValueError(f"{path}: not a results page of schema {SCHEMA} (keys 'schema', 'title', "
                         "'sections'); regenerate it with the experiment that writes it")
    problem = layout_problem(page)
    if problem:
        raise ValueError(f"{path}: {problem}; regenerate the page with the experiment that writes it")
    return page


def layout_problem(page: Any) -> str | None:
    """The first place where ``page`` departs from the layout of the module docstring, or None."""
    def strings(v) -> bool:
        return isinstance(v, list) and all(isinstance(x, str) for x in v)

    if not isinstance(page, dict):
        return f"a page is a JSON object, got {type(page).__name__}"
    if not isinstance(page.get("title"), str) or not page["title"].strip():
        return f"'title' must be a non-empty string, got {page.get('title')!r}"
    if not isinstance(page.get("sections"), list):
        return "'sections' must be a list"
    for i, sec in enumerate(page["sections"]):
        where = f"sections[{i}]"
        if not isinstance(sec, dict) or not isinstance(sec.get("title"), str) or not isinstance(sec.get("blocks"),
                                                                                                list):
            return f"{where} must be an object with a string 'title' and a list 'blocks'"
        for j, block in enumerate(sec["blocks"]):
            w = f"{where}.blocks[{j}]"
            if not isinstance(block, dict) or len(block) != 1 or next(iter(block)) not in ("text", "table"):
                return f"{w} must be {{'text': [...]}} or {{'table': {{...}}}}, got {str(block)[:60]}"
            if "text" in block:
                if not strings(block["text"]):
                    return f"{w}.text must be a list of strings"
                continue
            t = block["table"]
            if not isinstance(t, dict) or not strings(t.get("columns")) or not t["columns"]:
                return f"{w}.table.columns must be a non-empty list of strings"
            if not isinstance(t.get("rows"), list):
                return f"{w}.table.rows must be a list"
            for k, row in enumerate(t["rows"]):
                if not isinstance(row, dict) or not strings(row.get("cells")):
                    return f"{w}.table.rows[{k}] must be an object whose 'cells' are strings"
                if not 1 <= len(row["cells"]) <= len(t["columns"]):
                    return (f"{w}.table.rows[{k}] has {len(row['cells'])} cells for "
                            f"{len(t['columns'])} columns")
                if not isinstance(row.get("data", {}), dict):
                    return f"{w}.table.rows[{k}].data must be an object"
    return None


def render(page: dict[str, Any]) -> str:
    """The Markdown of a page (:meth:`Page.as_dict` or :func:`read_page`)."""
    out = [f"# {page['title']}", ""]
    for s in page["sections"]:
        if s["title"]:
            out.append(f"## {s['title']}")
        for b in s["blocks"]:
            if "text" in b:
                out.extend(b["text"])
                continue
            t = b["table"]
            n = len(t["columns"])
            out.append("| " + " | ".join(_escape(c) for c in t["columns"]) + " |")
            out.append("|" + "---|" * n)
            for r in t["rows"]:
                cells = [_escape(c) for c in r["cells"]]
                line = "| " + " | ".join(cells) + " |"
                out.append(line + "|" * (n - len(cells)))  # a short row: empty trailing cells
    return "\n".join(out) + "\n"


def read_tables(path: str | Path) -> dict[str, list[dict[str, str]]]:
    """The tables of a saved page: section title -> rows (column header -> printed cell).

    The tables of one section are concatenated in order; a short row lacks the trailing keys.
    """
    page = read_page(path)
    out: dict[str, list[dict[str, str]]] = {}
    for s in page["sections"]:
        for b in s["blocks"]:
            if "table" in b:
                t = b["table"]
                out.setdefault(s["title"], []).extend(dict(zip(t["columns"], r["cells"])) for r in t["rows"])
    return out


def rerender(data_path: str | Path, out: str | Path, who: str) -> int:
    """``--render`` of an experiment: write ``out`` (Markdown) from ``data_path`` (its JSON) without
    running anything. Returns the exit status: 0, or 2 with one line naming the file (``who``
    names the command) when the data cannot be read."""
    import sys

    try:
        page = read_page(data_path)
    except (OSError, ValueError) as e:
        print(f"{who} --render: cannot read {data_path}: {e}", file=sys.stderr)
        return 2
    try:
        write_text(out, render(page))
    except OSError as e:
        print(f"{who} --render: cannot write {out}: {e.strerror or e}", file=sys.stderr)
        return 2
    print(f"wrote {out} from {data_path}")
    return 0
