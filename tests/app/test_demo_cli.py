"""`python -m app demo` through the command registry: prints the summary, writes the files."""

from __future__ import annotations

from pathlib import Path

import pytest

from server.cli import main


def test_demo_command_writes_db_export_and_recording(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["demo", "--quiet", "--data-dir", str(tmp_path), "--max-updates", "3"])
    out = capsys.readouterr().out
    assert code == 1  # 3 updates cannot reach 8 of 10
    assert "after 3 impedance updates" in out
    for phase in ("STF", "STE", "SWF", "SWE"):
        assert f"  {phase}: " in out and "policy updates" in out
    assert (tmp_path / "kneetune.db").exists()
    assert len(list((tmp_path / "exports").glob("*.json"))) == 1
    assert len(list((tmp_path / "exports").glob("*.zip"))) == 1
    assert len(list((tmp_path / "exports").glob("*.rrd"))) == 1
    assert str((tmp_path / "kneetune.db").resolve()) in out


def test_a_random_demo_start_is_a_tuning_variant_not_a_spec_field() -> None:
    """--initial-policy random starts every phase from a random Q through the variant; the
    spec keeps the product's zero start (the API refuses a random one)."""
    import argparse

    from app.demo import demo_spec, demo_variant
    from app.session.specs import parse_spec
    from app.session.variant import PRODUCT
    from plant.types import PHASES

    args = argparse.Namespace(initial_policy="random", policy_id=None, patient="default",
                              mode="level", seed=0)  # fmt: skip
    assert demo_variant(args).random_policy == PHASES
    spec = parse_spec(demo_spec("p", args, 5))
    assert {spec.phase(p).initial_policy for p in PHASES} == {"zero"}
    assert demo_variant(argparse.Namespace(initial_policy="zero")) == PRODUCT
