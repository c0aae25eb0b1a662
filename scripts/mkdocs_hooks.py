"""mkdocs hooks of the documentation site (``make docs``): the README is the site's home page.

The README stays the one source (the repository's front page and the site's); this hook adds it to the site
as ``index.md``, points its links into ``docs/`` at the pages beside it, and writes a link to another file of
the repository (a notebook, a script) as its path.
"""
from __future__ import annotations

import re
from pathlib import Path

from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parents[1]


def on_files(files: Files, config) -> Files:
    """Add the README as the home page (its text is rewritten in :func:`on_page_markdown`)."""
    files.append(File.generated(config, "index.md", abs_src_path=str(ROOT / "README.md")))
    return files


def on_page_markdown(markdown: str, page, config, files) -> str:
    """The README's links: ``docs/X`` is the page beside it; another repository path is written as the path."""
    if page.file.src_uri != "index.md":
        return markdown

    def link(m: re.Match) -> str:
        text, target = m.group(1), m.group(2)
        if re.match(r"^[a-z]+://", target) or target.startswith("#"):
            return m.group(0)
        if target.startswith("docs/"):
            return f"[{text}]({target[len('docs/'):]})"
        return f"{text} (`{target}` in the repository)"

    return re.sub(r"\[([^\]]*)\]\(([^)\s]+)\)", link, markdown)
