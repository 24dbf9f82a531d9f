"""Builders for the device-link tests: an emulator over the scripted FakePlant, a proxy."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from app.device.emulator import DeviceEmulator
from app.device.proxy import FaultProxy
from tests.fakes import FakePlant

KEY = "test-pairing-key"
CYCLE_DELAY_S = 0.04
"""Wall time per emulated cycle (a 1.1 s cycle at about 27x real time)."""


@pytest.fixture
def emulator() -> Iterator[DeviceEmulator]:
    emu = DeviceEmulator(FakePlant(seed=1, delay_s=CYCLE_DELAY_S), KEY).start()
    yield emu
    emu.close()


@pytest.fixture
def proxy(emulator: DeviceEmulator) -> Iterator[FaultProxy]:
    px = FaultProxy(emulator.address, seed=7).start()
    yield px
    px.close()
