"""The state kinds (tuner.statekind): each registered kind keeps its contract, and no
product module outside the registry tells the kinds apart by name."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from tuner.costs import PhaseScaling, stage_floor
from tuner.harmonic import BAND_EDGE_COST, band_cost
from tuner.harmonic_kind import MODEL_CYCLE_SHARE
from tuner.quadratic import n_basis
from tuner.rules import TargetSet
from tuner.state_registry import STATE_KINDS, UnknownStateKindError, state_kind
from tuner.statekind import PhaseReading

ROOT = Path(__file__).resolve().parents[2]
DRAWS = {"peak_box", "band"}
"""What static/js/plots.js knows how to draw for a phase."""


def _reading(n: int, peak: float = 0.0, timing: float = 0.0, cost: float = 0.0) -> PhaseReading:
    return PhaseReading(peak, timing, np.full(n, 0.1), cost)


@pytest.mark.parametrize("name", list(STATE_KINDS))
def test_every_kind_keeps_the_contract(name: str) -> None:
    kind = state_kind(name)
    assert kind.name == name
    n = kind.n_state
    for solver in ("newton", "lstsq"):
        cfg = kind.config(solver)
        assert (cfg.n_state, cfg.n_action, cfg.solver) == (n, 3, solver)
        assert cfg.batch_size >= n_basis(n + 3, False)  # a batch determines a quadratic Q
        assert cfg.q_floor == stage_floor(kind.stage_weights())  # the floored evaluation
    w = kind.stage_weights()
    assert w.rs.shape == (n, n) and w.ra.shape == (3, 3)
    r = _reading(n)
    x = kind.state(r, PhaseScaling())
    assert x.shape == (n,) and x.dtype == np.float64
    assert len(kind.model_errors(r, TargetSet())) == n
    text = kind.model_text(np.zeros(n), np.ones(n), TargetSet())
    assert text and all(isinstance(v, float) for v in text.values())
    d = kind.describe()
    assert json.loads(json.dumps(d)) == d and d["name"] == name
    assert set(d["draws"]) <= DRAWS and d["draws"]
    assert d["in_target_label"] and d["in_target_title"]
    assert kind.plain


def test_an_unknown_kind_names_the_known_ones() -> None:
    with pytest.raises(UnknownStateKindError, match="use one of time, harmonic"):
        state_kind("frequency")


def test_the_time_kind_is_the_paper_state_and_box() -> None:
    t = state_kind("time")
    x = t.state(_reading(4, 1.5, 0.06), PhaseScaling(peak_deg=3.0, duration_frac=0.24))
    assert x.tolist() == [0.5, 0.25]
    assert t.in_target(_reading(4, 1.5, -0.03), TargetSet())  # edges included
    assert not t.in_target(_reading(4, 1.6, 0.0), TargetSet())
    assert t.config().early_stop_cost == 0.043 and t.config().batch_size == 15
    assert t.config(duration_frac=0.113).early_stop_cost != 0.043  # the corner under it
    assert t.model_errors(_reading(4, 3.0, 0.03), TargetSet()) == [2.0, 1.0]


def test_the_harmonic_kind_is_the_window_state_and_band_rule() -> None:
    h = state_kind("harmonic")
    r = PhaseReading(9.0, 0.2, np.array([0.1, -0.2, 0.3, 0.4]), BAND_EDGE_COST)
    assert h.state(r, PhaseScaling()).tolist() == [0.1, -0.2, 0.3, 0.4]
    assert h.in_target(r, TargetSet())  # the band edge counts; the peak error does not
    assert not h.in_target(PhaseReading(0.0, 0.0, r.harmonic_sd, 1.01), TargetSet())
    assert h.config().early_stop_cost == BAND_EDGE_COST and h.config().batch_size == 28
    assert not h.peak_timing and state_kind("time").peak_timing


@pytest.mark.parametrize("name", list(STATE_KINDS))
def test_the_model_outputs_are_the_scaled_state(name: str) -> None:
    """model_errors = model_scale * state: a response stored in state units converts to the
    session model's prior by model_scale (app.session.learners.model_prior)."""
    kind, tol = state_kind(name), TargetSet()
    scaling = PhaseScaling(peak_deg=3.0, duration_frac=0.24)
    r = PhaseReading(2.0, -0.05, np.array([0.3, -0.7, 1.1, 0.4]), 0.8, 0.46)
    x = kind.state(r, scaling)
    y = np.asarray(kind.model_errors(r, tol))
    assert y.shape == (kind.n_state,)
    assert np.allclose(y, kind.model_scale(scaling, tol, 0.46) * x)


def test_the_harmonic_model_cost_mixes_the_band_cost_and_the_window_costs() -> None:
    """Summed over the four windows, ||y||^2 is, over the band edge, MODEL_CYCLE_SHARE of the
    cycle's band cost (the window-length-weighted mean of the windows' costs, the success
    rule's quantity) plus the rest of the plain mean of the windows' own costs."""
    h = state_kind("harmonic")
    rng = np.random.default_rng(0)
    frac = np.array([0.12, 0.47, 0.15, 0.26])
    states = rng.normal(0.0, 1.0, (4, h.n_state))
    costs = np.array([band_cost(s) for s in states])
    cycle = float(frac @ costs)
    ys = [
        h.model_errors(PhaseReading(0.0, 0.0, s, cycle, float(f)), TargetSet())
        for f, s in zip(frac, states, strict=True)
    ]
    total = float(np.sum(np.square(np.concatenate(ys))))
    share = MODEL_CYCLE_SHARE
    assert 0.0 < share < 1.0
    want = (share * cycle + (1.0 - share) * float(np.mean(costs))) / BAND_EDGE_COST
    assert total == pytest.approx(want)
    # a longer window weighs more than a short one with the same state
    short = h.model_errors(PhaseReading(0.0, 0.0, states[0], cycle, 0.1), TargetSet())
    long = h.model_errors(PhaseReading(0.0, 0.0, states[0], cycle, 0.4), TargetSet())
    assert np.sum(np.square(long)) > np.sum(np.square(short)) > 0.0


PRODUCT = ("app", "server", "tuner", "sim", "plant", "static/js")
NAMES = "|".join(STATE_KINDS)
COMPARISON = re.compile(
    rf"""(?:==|!=)=?\s*["'](?:{NAMES})["']"""  # x == "time", x !== "harmonic"
    rf"""|["'](?:{NAMES})["']\s*(?:==|!=)"""  # "time" == x
    rf"""|\bin\s*[(\[{{]\s*["'](?:{NAMES})["']"""  # x in ("time", ...)
    rf"""|\bfeatures\s*(?:==|!=)"""  # features == KIND
)


def test_no_product_module_compares_kind_names() -> None:
    """A kind is asked, not named: a new kind is one module and one registry line
    (tuner/state_registry.py), so no other product source may test for a kind's name."""
    hits = []
    for top in PRODUCT:
        for path in sorted((ROOT / top).rglob("*")):
            if path.suffix not in (".py", ".js") or "vendor" in path.parts:
                continue
            for no, line in enumerate(path.read_text().splitlines(), 1):
                if COMPARISON.search(line):
                    hits.append(f"{path.relative_to(ROOT)}:{no}: {line.strip()}")
    assert hits == [], "ask the state kind (tuner.statekind.StateKind) instead:\n" + "\n".join(hits)


def test_the_guard_sees_a_comparison() -> None:
    """The pattern above catches the forms it is there for (else the guard proves nothing)."""
    for line in (
        'if features == "time":',
        "p.features === 'harmonic' ? a : b",
        'if s.features not in ("time", "harmonic"):',
        'if "harmonic" != opt.features:',
    ):
        assert COMPARISON.search(line), line
    assert not COMPARISON.search('h("time", {}, when(a.ts))')
