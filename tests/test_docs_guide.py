"""The clinician's guide and its screenshots stay in step: every image the guide links exists
in docs/user/img, and every PNG there is linked (docs/user/screenshots.py regenerates them)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs" / "user"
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
    assert pngs, "docs/user/img holds no screenshot; run make screenshots"
    unlinked = sorted(set(pngs) - set(linked_images()))
    assert not unlinked, f"docs/user/img PNGs the guide does not link: {unlinked}"
    big = [p for p in pngs if (DOCS / p).stat().st_size > SIZE_LIMIT_BYTES]
    assert not big, f"screenshots over {SIZE_LIMIT_BYTES} bytes: {big}"


def test_the_guide_is_linked_from_the_documents() -> None:
    assert "docs/user/clinician-guide.md" in (ROOT / "README.md").read_text(encoding="utf-8")
    assert "user/clinician-guide.md" in (ROOT / "docs" / "README.md").read_text(encoding="utf-8")
    app_doc = ROOT / "docs" / "dev" / "app.md"
    assert "docs/user/clinician-guide.md" in app_doc.read_text(encoding="utf-8")
