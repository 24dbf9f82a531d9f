"""The OSL agent runs the phase rules of kneetune's simulated controller: sim/fsm.py and
agents/osl/osl_agent/gait_fsm.py (which cannot import kneetune) give the same phase and the
same timeout count on every sample of the same streams (walking gaits of several presets,
standing, partial weight bearing, sitting, a load hovering between the two thresholds)
under the same thresholds, and their defaults are equal but for the two load thresholds,
whose difference sim/fsm.py explains. The agent side runs in its own venv (a subprocess)."""

from __future__ import annotations

import json
import os
import subprocess
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sim.fsm import FSMConfig, PhaseDetector
from sim.params import START_PARAMS
from sim.patients import get_patient
from sim.plant import SimPlant
from tests.agents.test_osl_agent import AGENT_DIR, AGENT_PY

pytestmark = pytest.mark.skipif(
    not AGENT_PY.exists(),
    reason="the OSL agent's own venv agents/osl/.venv is missing: `make osl-venv` creates it",
)

AGENT_SIDE = """
import json, sys
from dataclasses import asdict
from osl_agent.config import FsmConfig
from osl_agent.gait_fsm import GaitFsm, Sample
req = json.load(sys.stdin)
out = {"config": asdict(FsmConfig()), "runs": []}
for run in req["runs"]:
    fsm = GaitFsm(run["bw"], FsmConfig())
    got = [(fsm.update(Sample(*s)), fsm.forced) for s in run["samples"]]
    out["runs"].append(got)
json.dump(out, sys.stdout)
"""


def _agent(runs: list[dict[str, Any]]) -> dict[str, Any]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    r = subprocess.run(
        [str(AGENT_PY), "-c", AGENT_SIDE], cwd=AGENT_DIR, env=env, input=json.dumps({"runs": runs}),
        capture_output=True, text=True, timeout=300, check=True,
    )  # fmt: skip
    out: dict[str, Any] = json.loads(r.stdout)
    return out


DEVICE_LOADS = {"heel_strike_bw": 0.2, "ste_to_swf_bw": 0.1}
"""The agent's load thresholds (hysteresis); the sim's are 0.15 and 0.4 (sim/fsm.py)."""


def _sim(run: dict[str, Any]) -> list[tuple[int, int]]:
    d = PhaseDetector(run["bw"], FSMConfig(**DEVICE_LOADS))
    return [(d.update(*s), d.forced) for s in run["samples"]]


def _walk(preset: str, mode: str) -> dict[str, Any]:
    plant = SimPlant(get_patient(preset), mode=mode, seed=0)
    plant.apply(START_PARAMS)
    cycles = plant.walk(4)
    cols = [np.concatenate([getattr(c, k) for c in cycles]) for k in
            ("t_s", "knee_angle_deg", "knee_velocity_deg_s", "load_n")]  # fmt: skip
    samples = np.column_stack(cols).astype(float).tolist()
    return {"name": f"{preset} {mode}", "bw": cycles[0].body_weight_n, "samples": samples}


def _posture(name: str, bw: float, angle: np.ndarray, load: np.ndarray) -> dict[str, Any]:
    t = np.arange(len(angle)) * 0.005
    vel = np.gradient(angle, t)
    rows = np.column_stack([t, angle, vel, load]).tolist()
    return {"name": name, "bw": bw, "samples": rows}


def test_sim_and_agent_fsm_are_the_same_rules(tmp_path: Path) -> None:
    bw = 735.75
    n = 30 * 200
    rng = np.random.default_rng(0)
    runs = [
        _walk("default", "level"), _walk("fast", "level"), _walk("slow", "ramp_up"),
        _posture("standing", bw, np.full(n, 3.0), np.full(n, bw)),
        _posture("0.3 BW", bw, np.full(n, 3.0), np.full(n, 0.3 * bw)),
        _posture("sitting", bw, np.full(n, 90.0), np.full(n, 20.0)),
        _posture("hovering", bw, 3.0 + rng.normal(0, 1, n), bw * rng.uniform(0.05, 0.35, n)),
    ]  # fmt: skip
    got = _agent(runs)
    assert got["config"] == asdict(FSMConfig(**DEVICE_LOADS))
    sim_defaults = asdict(FSMConfig())
    assert {k: sim_defaults[k] for k in DEVICE_LOADS} == {"heel_strike_bw": 0.15,
                                                          "ste_to_swf_bw": 0.4}  # fmt: skip
    for run, agent in zip(runs, got["runs"], strict=True):
        sim = _sim(run)
        same = [tuple(a) == s for a, s in zip(agent, sim, strict=True)]
        first = same.index(False) if not all(same) else -1
        assert all(same), f"{run['name']}: sample {first}: agent {agent[first]}, sim {sim[first]}"
    # walking: every cycle STF -> STE -> SWF -> SWE, no timeout; standing: stance held
    for run in runs[:3]:
        phases = [p for p, _ in _sim(run)]
        assert max(f for _, f in _sim(run)) == 0, run["name"]
        seq = [p for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]]
        body = seq[seq.index(0) :]
        assert body[: 4 * (len(body) // 4)] == [0, 1, 2, 3] * (len(body) // 4), run["name"]
    for run in runs[3:5]:
        assert {p for p, _ in _sim(run)[20:]} <= {0, 1}, run["name"]
