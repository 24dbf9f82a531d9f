"""Offline pre-training from stored samples, the job API, and a session started from it."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from app.errors import InvalidInputError, NotFoundError
from app.pretrain import PretrainJobs, deployable, pretrain, train_phases, train_trimmed
from app.session.learners import config_for
from app.session.specs import PhaseOptions
from plant.types import PHASES
from tests.app.conftest import Harness
from tuner.online import OnlinePICE
from tuner.pice import Transitions, train_offline
from tuner.state_registry import state_kind


def test_pretrain_then_start_from_it(harness: Callable[..., Harness]) -> None:
    h = harness()
    first_run = h.run(max_updates=40, seed=1)
    pid = pretrain(h.store, {"patient_ids": [h.patient["id"]], "mode": "level"})
    pol = h.store.get_policy(pid)
    stored, refused = set(pol["data"]["phases"]), set(pol["data"]["refused"])
    assert pol["kind"] == "offline" and stored | refused == {"STF", "STE", "SWF", "SWE"}
    assert stored and not stored & refused
    for why in pol["data"]["refused"].values():  # never deployed: ball edge or uncertified
        assert "ball edge" in why or "uncertified" in why
    for entry in pol["data"]["phases"].values():
        assert entry["n_samples"] == first_run["update_index"] - 1  # every transition
        assert np.linalg.eigvalsh(np.array(entry["H"])).min() >= -1e-9  # PSD
        assert np.linalg.norm(np.array(entry["H"])) < 100.0 * (1 - 1e-6)
    for p in refused:  # a session cannot start from a refused phase
        with pytest.raises(InvalidInputError):
            h.run(phases={p: {"initial_policy": "pretrained", "policy_id": pid}})
    phases = {p: {"initial_policy": "pretrained", "policy_id": pid} for p in sorted(stored)[:2]}
    s2 = h.run(max_updates=3, phases=phases, seed=7)
    zero = h.run(max_updates=3, seed=7)  # the same session from the zero policy
    for run in (s2, zero):  # 3 updates cannot succeed (8 in target of the last 10 needed)
        assert (run["state"], run["reason"]) == ("failed", "max updates reached")
    # the pre-trained H is the session's: in its learners and in what they did
    snap = h.store.get_session(s2["id"], with_engine=True)["engine"]["phases"]
    first = h.store.list_updates(s2["id"])[0]["phases"]
    first_zero = h.store.list_updates(zero["id"])[0]["phases"]
    for i, name in enumerate(PHASES):
        if name in phases:
            entry = pol["data"]["phases"][name]
            assert np.allclose(snap[name]["learner"]["H"], entry["H"])
            # the first action is the pre-trained policy's, exploration noise included
            learner = OnlinePICE(
                config_for(PhaseOptions()),
                rng=np.random.default_rng([7, i]),
                H=entry["H"],
                constant=entry.get("constant", 0.0),
            )
            assert np.allclose(first[name]["u"], learner.act(first[name]["x"]))
            assert not np.allclose(first[name]["u"], first_zero[name]["u"])
            # a pre-trained Q is not replaced by a retried, strongly anchored evaluation
            assert snap[name]["learner"]["config"]["online"]["prox_growth"] == 1.0
        else:  # the other phases start from zero, exactly as in the zero session
            assert not np.any(snap[name]["learner"]["H"])
            assert first[name]["u"] == first_zero[name]["u"]
            assert snap[name]["learner"]["config"]["online"]["prox_growth"] == 10.0


def test_pretrain_bad_selection(harness: Callable[..., Harness]) -> None:
    h = harness()
    with pytest.raises(InvalidInputError) as e:
        pretrain(h.store, {"patient_ids": [h.patient["id"]]})
    assert "too few samples" in str(e.value)
    with pytest.raises(InvalidInputError):
        pretrain(h.store, {"phases": ["KNEE"]})
    with pytest.raises(InvalidInputError):
        pretrain(h.store, {"bogus": 1})
    with pytest.raises(NotFoundError):
        h.run(phases={"STF": {"initial_policy": "pretrained", "policy_id": "missing"}})


def test_pretrain_job(harness: Callable[..., Harness]) -> None:
    h = harness()
    h.run(max_updates=20)
    jobs = PretrainJobs(h.store)
    job = jobs.wait(jobs.submit({"mode": "level", "algorithm": "lspi"}, "clin"), 60)
    assert job["state"] == "done", job
    assert h.store.get_policy(job["result"]["policy_id"])["data"]["algorithm"] == "lspi"


def test_pretrain_harmonic_features(harness: Callable[..., Harness]) -> None:
    h = harness()
    # the phase policies' own samples (no session-model steps, whose larger moves of all
    # phases change what a 29-sample pool can determine)
    h.run(max_updates=30, phases={"STF": {"features": "harmonic"}}, session_model_every=0)
    # 29 fake-plant samples cannot determine the 37 harmonic unknowns: PICE's answer lies on
    # the ball edge and is refused; the LSPI baseline is stored as trained.
    with pytest.raises(InvalidInputError, match="not deployable"):
        pretrain(h.store, {"phases": ["STF", "STE"], "features": "harmonic"})
    pid = pretrain(h.store, {"phases": ["STF", "STE"], "features": "harmonic", "algorithm": "lspi"})
    phases = h.store.get_policy(pid)["data"]["phases"]
    assert set(phases) == {"STF"}  # STE was tuned on time features
    assert np.array(phases["STF"]["H"]).shape == (7, 7)  # 4 harmonic numbers + 3 actions
    with pytest.raises(InvalidInputError):  # a harmonic policy cannot start a time phase
        h.run(phases={"STF": {"initial_policy": "pretrained", "policy_id": pid}})
    s = h.run(
        max_updates=3,
        phases={"STF": {"features": "harmonic", "initial_policy": "pretrained", "policy_id": pid}},
    )
    assert s["update_index"] == 3
    # the session model takes the harmonic phase's response as its prior, on STF's own
    # 4 x 3 block of the 10 x 12 map (4 harmonic rows, 2 per time phase; the scale:
    # tests/app/session/test_harmonic_prior.py)
    prior = np.array(h.store.get_session(s["id"], with_engine=True)["engine"]["model"]["prior"])
    assert prior.shape == (10, 12) and np.any(prior[:4, :3] != 0.0)
    rest = np.ones(prior.shape, dtype=bool)
    rest[:4, :3] = False
    assert np.all(prior[rest] == 0.0)


def test_far_out_samples_are_trimmed_until_the_result_is_deployable() -> None:
    """A clean buffer trains as it is; 4 % of transitions whose next state is 15x the state
    make the quadratic fit unbounded (on the ball edge), and without the 5 % most far-out
    samples the result is deployable again (app.pretrain.train_trimmed)."""
    rng = np.random.default_rng(0)
    n = 1000
    x, u = rng.normal(0.0, 1.0, (n, 2)), rng.uniform(-1.0, 1.0, (n, 3))
    b = np.array([[0.3, 0.1, 0.0], [0.0, 0.2, 0.1]])
    xn = 0.8 * x + u @ b.T + rng.normal(0.0, 0.05, (n, 2))
    g = 0.5 * (x**2).sum(axis=1) + 0.01 * (u**2).sum(axis=1)
    cfg = state_kind("time").config()
    clean = Transitions(x, u, g, xn)
    result, frac, why = train_trimmed(clean, cfg, 15)
    assert (frac, why) == (0.0, None) and deployable(result, cfg.ball_radius) is None
    far = np.arange(n) % 25 == 0  # 4 %
    xn_far = np.where(far[:, None], 15.0 * x, xn)
    poisoned = Transitions(x, u, g, xn_far)
    assert "ball edge" in str(deployable(train_offline(poisoned, cfg), cfg.ball_radius))
    result, frac, why = train_trimmed(poisoned, cfg, 15)
    assert why is None and deployable(result, cfg.ball_radius) is None
    assert frac == pytest.approx(0.05, abs=0.002)
    phases, refused = train_phases({"SWE": poisoned})
    assert refused == {} and phases["SWE"]["trimmed_frac"] == pytest.approx(0.05, abs=0.002)
    # too few samples to trim: refused, with the reason of the untrimmed result
    small = Transitions(x[:20], u[:20], g[:20], np.where(far[:20, None], 15.0 * x[:20], xn[:20]))
    _, frac, why = train_trimmed(small, cfg, 19)
    assert frac == 0.0 and (why is None or "ball edge" in why or "uncertified" in why)


def test_a_pretrained_phase_gives_the_session_model_its_response_as_prior(
    harness: Callable[..., Harness],
) -> None:
    """The stored policy carries each phase's mean response to its own action; a session
    started from it gives that response to the session model as its prior on the phase's
    own block (every other entry 0), so the model proposes before the 16 samples it needs
    alone, and its steps say so (some in place of the pre-trained policy's step, which it
    predicted worse); with session_model_prior false it has no prior."""
    h = harness()
    h.run(max_updates=40, seed=1)
    pid = pretrain(h.store, {"patient_ids": [h.patient["id"]], "mode": "level"})
    pol = h.store.get_policy(pid)["data"]["phases"]
    name = sorted(pol)[0]
    i = PHASES.index(name)
    phases = {name: {"initial_policy": "pretrained", "policy_id": pid}}
    s = h.run(max_updates=14, phases=phases, seed=3)
    model = h.store.get_session(s["id"], with_engine=True)["engine"]["model"]
    prior = np.array(model["prior"])
    assert prior.shape == (8, 12)
    block = prior[2 * i : 2 * i + 2, 3 * i : 3 * i + 3]
    resp = np.array(pol[name]["response"])
    assert resp.shape == (2, 3) and np.any(resp != 0.0)
    assert np.array_equal(np.sign(block), np.sign(resp))  # positive unit factors
    rest = np.ones(prior.shape, dtype=bool)
    rest[2 * i : 2 * i + 2, 3 * i : 3 * i + 3] = False
    assert np.all(prior[rest] == 0.0)
    by_model = [
        u for u in h.store.list_updates(s["id"]) if u["phases"][name]["proposer"] == "session_model"
    ]
    assert by_model and all(u["phases"][name]["model"]["prior"] for u in by_model)
    # some replaced the pre-trained policy's step, which the model predicted worse (gate)
    gated = [u["phases"][name]["model"] for u in by_model]
    gated = [m for m in gated if m.get("policy_predicted_cost") is not None]
    assert gated and all(m["policy_predicted_cost"] > m["fitted_cost"] for m in gated)
    again = h.run(max_updates=14, phases=phases, seed=3)  # deterministic given the seed
    assert [u["phases"] for u in h.store.list_updates(again["id"])] == [
        u["phases"] for u in h.store.list_updates(s["id"])
    ]
    off = h.run(max_updates=14, phases=phases, seed=3, session_model_prior=False)
    assert h.store.get_session(off["id"], with_engine=True)["engine"]["model"]["prior"] is None
    assert all(
        u["phases"][name]["proposer"] != "session_model" for u in h.store.list_updates(off["id"])
    )
