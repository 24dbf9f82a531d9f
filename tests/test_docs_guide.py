"""The clinician's guide and its screenshots stay in step: every image the guide links exists
in docs/img, and every PNG there is linked (docs/screenshots.py regenerates them)."""

from __future__ import annotations

import re
from pathlib import Path

DOCS = Path(__file__).resolve().parent.parent / "docs"
GUIDE = DOCS / "clinician-guide.md"
IMAGE_LINK = re.compile(r"!\[[^\]]*\]\(([^)\s]+)\)")
SIZE_LIMIT_BYTES = 300 * 1024
"""Screenshots are committed: each stays small enough to keep the repository light."""


def linked_images() -> list[str]:
    return IMAGE_LINK.findall(GUIDE.read_text(encoding="utf-8"))


def test_every_linked_image_exists() -> None:
    links = linked_images()
    assert links, "the guide links no screenshot"
    missing = [link for link in links if not (DOCS / link).is_file()]
    assert not missing, f"linked from {GUIDE.name} but missing: {missing}; run make screenshots"


def test_every_screenshot_is_linked_and_small() -> None:
    pngs = sorted(p.relative_to(DOCS).as_posix() for p in (DOCS / "img").glob("*.png"))
    assert pngs, "docs/img holds no screenshot; run make screenshots"
    unlinked = sorted(set(pngs) - set(linked_images()))
    assert not unlinked, f"docs/img PNGs the guide does not link: {unlinked}"
    big = [p for p in pngs if (DOCS / p).stat().st_size > SIZE_LIMIT_BYTES]
    assert not big, f"screenshots over {SIZE_LIMIT_BYTES} bytes: {big}"


def test_the_guide_is_linked_from_the_documents() -> None:
    root = DOCS.parent
    assert "docs/clinician-guide.md" in (root / "README.md").read_text(encoding="utf-8")
    assert "docs/clinician-guide.md" in (DOCS / "app.md").read_text(encoding="utf-8")
