"""The Dockerfile cannot be built here (no engine); check what can drift statically."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_dockerfile_copies_existing_paths_and_runs_known_modules() -> None:
    text = (ROOT / "Dockerfile").read_text()
    assert text.splitlines()[-1].startswith("CMD ")
    for line in text.splitlines():
        m = re.match(r"COPY\s+(.+)\s+\S+$", line)
        if m:
            for src in m.group(1).split():
                assert (ROOT / src).exists(), f"Dockerfile copies missing {src}"
    for module in re.findall(r'"-m",\s*"([a-z_.]+)"', text) + re.findall(r"-m ([a-z_.]+)", text):
        assert (ROOT / module.replace(".", "/")).exists() or (
            ROOT / f"{module.replace('.', '/')}.py"
        ).exists(), module
    ignored = (ROOT / ".dockerignore").read_text().split()
    assert ".venv" in ignored and ".git" in ignored
