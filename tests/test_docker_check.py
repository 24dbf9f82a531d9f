"""The pure parts of .ci/docker_check.py: reading the host pip's index settings and turning
them into build arguments and read-only mounts for the image build."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load() -> ModuleType:
    spec = importlib.util.spec_from_file_location("docker_check", ROOT / ".ci/docker_check.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


dc = _load()


def test_pip_settings_from_the_environment_win_over_config_files(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Read through this interpreter's real pip, as the check does."""
    conf = tmp_path / "pip.conf"
    conf.write_text(
        "[global]\nfind-links = /file/wheels\nindex-url = https://mirror.invalid/simple\n"
        "constraint = /nowhere/constraints.txt\n"
    )
    monkeypatch.setenv("PIP_CONFIG_FILE", str(conf))
    monkeypatch.setenv("PIP_FIND_LINKS", "/env/wheels")
    config = dc.host_pip_config(sys.executable)
    assert config["find-links"] == "/env/wheels"
    assert config["index-url"] == "https://mirror.invalid/simple"
    assert set(config) <= set(dc.PIP_KEYS)  # no constraint, cert, timeout


def test_local_indexes_are_mounted_and_missing_ones_dropped(tmp_path: Path) -> None:
    index = tmp_path / "pypi" / "simple"
    index.mkdir(parents=True)
    wheels = tmp_path / "wheels"
    wheels.mkdir()
    args, mounts = dc.pip_build_args(
        {
            "index-url": "https://mirror.invalid/simple",
            "extra-index-url": f"file://{index} file://{tmp_path}/gone/simple",
            "find-links": str(wheels),
            "trusted-host": "mirror.invalid",
        }
    )
    pairs = dict(a.split("=", 1) for a in args[1::2])
    assert pairs == {
        "PIP_CERT": dc.CONTAINER_CA_BUNDLE,
        "PIP_INDEX_URL": "https://mirror.invalid/simple",
        "PIP_EXTRA_INDEX_URL": f"file://{index}",
        "PIP_FIND_LINKS": str(wheels),
        "PIP_TRUSTED_HOST": "mirror.invalid",
    }
    assert args[0::2] == ["--build-arg"] * len(pairs)
    # a simple/ index links to ../files: its parent is mounted
    assert mounts == [
        "--volume",
        f"{index.parent}:{index.parent}:ro",
        "--volume",
        f"{wheels}:{wheels}:ro",
    ]
