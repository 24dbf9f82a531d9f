"""Every document a reader is sent to exists: each relative link of the repository's Markdown
resolves to a file, and each `docs/...` path named in Markdown, code, tests or build files is
a file or folder of the repository (docs/README.md is the index of docs/).

Only documentation paths are checked here; imports and module paths are held by the layer test
(tests/test_layers.py) and by the tests that import them.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TEXT_SUFFIXES = {".md", ".py", ".js", ".html", ".css", ".toml", ".yml", ".yaml", ".txt", ".cfg"}
TEXT_NAMES = {"Makefile", "Dockerfile"}
SKIPPED_DIRS = {".git", ".venv", "node_modules", "__pycache__", "test-artifacts", "vendor"}
"""Not the project's own text: tools, caches, build output and vendored third-party code."""
FENCE = re.compile(r"^```.*?^```", re.S | re.M)
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
DOCS_PATH = re.compile(r"(?<![\w./-])docs/(?:[\w./-]|\*(?!\*))*[\w*]")
"""A path under docs/, a glob star allowed (`docs/user/img/*.png`), Markdown bold (`**`) not."""
EXTERNAL = ("http://", "https://", "mailto:", "#")


def _text_files() -> Iterator[Path]:
    for folder, dirs, files in os.walk(ROOT):
        dirs[:] = [d for d in dirs if d not in SKIPPED_DIRS and (d == ".ci" or d[0] != ".")]
        for name in files:
            path = Path(folder, name)
            if path.suffix in TEXT_SUFFIXES or name in TEXT_NAMES:
                yield path


def _where(path: Path, text: str, index: int) -> str:
    return f"{path.relative_to(ROOT)}:{text.count(chr(10), 0, index) + 1}"


def _moved(named: str) -> str:
    """Where a document of that name is now, for the failure message ("" when none is)."""
    now = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").rglob(Path(named).name))
    return f" (now {', '.join(now)}?)" if now and "*" not in named else ""


def test_every_relative_markdown_link_resolves() -> None:
    broken = []
    checked = 0
    for path in _text_files():
        if path.suffix != ".md":
            continue
        text = FENCE.sub(lambda m: "\n" * m.group(0).count("\n"), path.read_text(encoding="utf-8"))
        for match in LINK.finditer(text):
            target = match.group(1)
            if target.startswith(EXTERNAL):
                continue
            checked += 1
            if not (path.parent / target.split("#", 1)[0]).exists():
                broken.append(f"{_where(path, text, match.start())}: {target}")
    assert checked, "no relative Markdown link found: the scan itself is broken"
    assert not broken, f"relative links to files that do not exist: {broken}"


def test_every_docs_path_named_in_the_repository_exists() -> None:
    missing = []
    checked = 0
    for path in _text_files():
        text = path.read_text(encoding="utf-8", errors="replace")
        for match in DOCS_PATH.finditer(text):
            named = match.group(0)
            checked += 1
            exists = any(ROOT.glob(named)) if "*" in named else (ROOT / named).exists()
            if not exists:
                missing.append(f"{_where(path, text, match.start())}: {named}{_moved(named)}")
    assert checked, "no docs/ path found: the scan itself is broken"
    assert not missing, f"docs paths that name nothing in the repository: {missing}"


def test_the_index_names_every_document() -> None:
    index = (ROOT / "docs" / "README.md").read_text(encoding="utf-8")
    documents = sorted(
        p.relative_to(ROOT / "docs").as_posix()
        for p in (ROOT / "docs").rglob("*.md")
        if p.name != "README.md" or p.parent != ROOT / "docs"
    )
    unnamed = [d for d in documents if f"({d})" not in index]
    assert not unnamed, f"documents docs/README.md does not link: {unnamed}"
