"""The user documents stay true: every image the clinician's guide links exists in
docs/user/img, and every PNG there is linked (docs/user/screenshots.py regenerates them); the
installation guide lists every KNEETUNE_* setting with its real default."""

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


SETTING_ROW = re.compile(r"^\| `(KNEETUNE_\w+)` \| `([^`]+)`", re.M)


def _documented_default(default: object) -> str | float | None:
    """A field's default as the installation guide writes it (None: not a plain value)."""
    if isinstance(default, bool):
        return str(default).lower()
    if isinstance(default, int | float):
        return float(default)
    if isinstance(default, Path) and not default.is_absolute():
        return default.as_posix()
    return default if isinstance(default, str) else None


def test_the_installation_guide_lists_every_setting_with_its_default() -> None:
    from app.settings import Settings
    from server.config import ServerSettings

    fields = {**Settings.model_fields, **ServerSettings.model_fields}
    rows = dict(SETTING_ROW.findall((DOCS / "installation.md").read_text(encoding="utf-8")))
    names = {f"KNEETUNE_{name.upper()}": info.default for name, info in fields.items()}
    assert sorted(set(names) - set(rows)) == [], "settings the installation guide leaves out"
    assert sorted(set(rows) - set(names)) == [], "rows of the guide that name no setting"
    wrong = []
    for name, default in names.items():
        expected = _documented_default(default)
        written: str | float = rows[name]
        if isinstance(expected, float):
            written = float(written)
        if expected is not None and written != expected:
            wrong.append(f"{name}: guide {rows[name]!r}, default {default!r}")
    assert not wrong, f"defaults the installation guide gets wrong: {wrong}"
