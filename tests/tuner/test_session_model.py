"""The session model (tuner.session_model): its fit, its bounded trust-region step, its resume."""

from __future__ import annotations

import numpy as np

from tuner.session_model import ModelConfig, SessionModel, fit_local, phase_response, trust_step


def _plant(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A coupled linear plant y = A z + b: 8 errors over 12 parameters, every error moved by
    every phase's parameters (dense A), in target (|y| <= 1) near an interior z*."""
    a = rng.normal(0.0, 4.0, (8, 12))
    z_star = rng.uniform(0.3, 0.7, 12)
    return a, -a @ z_star


def _fitted(seed: int) -> tuple[SessionModel, np.ndarray, np.ndarray]:
    """A model with 20 noise-free samples of a coupled plant, and that plant (A, b)."""
    rng = np.random.default_rng(seed)
    a, b = _plant(rng)
    m = SessionModel()
    for _ in range(20):
        z = rng.uniform(0.2, 0.8, 12)
        m.add(z, a @ z + b)
    return m, a, b


def test_fit_recovers_a_linear_map_and_its_value_at_the_latest_set() -> None:
    rng = np.random.default_rng(1)
    a, b = _plant(rng)
    z = rng.uniform(0, 1, (30, 12))
    y = z @ a.T + b
    a0, jac = fit_local(z, y, ridge=1e-9)
    np.testing.assert_allclose(jac, a, atol=1e-6)
    np.testing.assert_allclose(a0, a @ z[-1] + b, atol=1e-6)


def test_trust_step_stays_inside_its_box_and_lowers_the_predicted_cost() -> None:
    rng = np.random.default_rng(2)
    a, b = _plant(rng)
    y0 = a @ np.full(12, 0.5) + b + 5.0
    lo, hi = np.full(12, -0.05), np.full(12, 0.05)
    lo[3] = 0.0  # a parameter on its lower bound may only rise
    d = trust_step(y0, a, lo, hi, np.full(12, 0.5))
    assert np.all(d >= lo) and np.all(d <= hi)
    assert float(np.sum((y0 + a @ d) ** 2)) < float(np.sum(y0**2))


def test_steps_reach_the_target_of_a_coupled_noisy_plant_from_exploration() -> None:
    """Sixteen exploratory updates, then only model steps: every error ends inside the target
    set (|y| <= 1), no parameter leaves [0, 1], and the trust box stays within its limits."""
    rng = np.random.default_rng(3)
    a, b = _plant(rng)
    m = SessionModel(ModelConfig())
    z = np.full(12, 0.5) + rng.uniform(-0.3, 0.3, 12)
    for _ in range(16):
        m.add(z, a @ z + b + rng.normal(0.0, 0.1, 8))
        z = np.clip(z + rng.normal(0.0, 0.03, 12), 0.0, 1.0)
    for _ in range(40):
        y = a @ z + b + rng.normal(0.0, 0.1, 8)
        m.add(z, y)
        step = m.propose(np.zeros(12), np.ones(12))
        if step is None:
            continue
        m.taken(step)
        z = z + step.dz
        assert np.all(z >= 0.0) and np.all(z <= 1.0)
        assert m.cfg.radius_min <= m.trust_radius <= m.cfg.radius_max
    assert np.all(np.abs(a @ z + b) <= 1.0), a @ z + b


def test_no_step_before_enough_samples_and_none_at_the_optimum() -> None:
    m = SessionModel(ModelConfig(min_samples=4))
    rng = np.random.default_rng(4)
    for _ in range(3):
        m.add(rng.uniform(0, 1, 12), np.ones(8))
    assert m.propose(np.zeros(12), np.ones(12)) is None  # 3 < 4 samples
    z = rng.uniform(0, 1, (10, 12))
    m2 = SessionModel(ModelConfig(min_samples=4))
    for row in z:
        m2.add(row, np.zeros(8))  # every error zero: nothing to gain
    assert m2.propose(np.zeros(12), np.ones(12)) is None


def test_state_dict_round_trip_gives_the_same_step() -> None:
    m, a, b = _fitted(5)
    s1 = m.propose(np.zeros(12), np.ones(12))
    assert s1 is not None
    m.taken(s1)
    m2 = SessionModel.from_state_dict(m.state_dict())
    zn = np.asarray(m.z[-1]) + s1.dz
    m.add(zn, a @ zn + b)
    m2.add(zn, a @ zn + b)
    assert m.trust_radius == m2.trust_radius and m.seen == m2.seen == 21
    s_a, s_b = m.propose(np.zeros(12), np.ones(12)), m2.propose(np.zeros(12), np.ones(12))
    assert s_a is not None and s_b is not None
    np.testing.assert_array_equal(s_a.dz, s_b.dz)


def test_parameters_not_free_keep_their_value_exactly() -> None:
    """A phase that is not tuned (its three parameters not free) is never moved by a step,
    not even by rounding, while the others are."""
    m, _, _ = _fitted(6)
    free = np.repeat([True, True, False, True], 3)
    step = m.propose(np.zeros(12), np.ones(12), free=free)
    assert step is not None
    assert np.all(step.dz[6:9] == 0.0) and np.any(step.dz[free] != 0.0)


def test_phase_response_recovers_a_phases_own_action_map() -> None:
    rng = np.random.default_rng(7)
    b = rng.normal(0.0, 1.0, (2, 3))
    x = rng.normal(0.0, 1.0, (200, 2))
    u = rng.uniform(-1.0, 1.0, (200, 3))
    x_next = x + 0.1 + u @ b.T + rng.normal(0.0, 0.01, (200, 2))
    np.testing.assert_allclose(phase_response(x, u, x_next), b, atol=0.01)


def test_a_prior_map_lets_the_model_step_early_and_the_data_overrule_it() -> None:
    """With a prior J the model proposes from prior_min_samples on, a fit pulled toward the
    prior; with many samples of a plant unlike the prior the data win; the prior survives a
    round trip through the state dict."""
    rng = np.random.default_rng(8)
    a, b = _plant(rng)
    cfg = ModelConfig()
    with_prior, without = SessionModel(cfg, prior=a.tolist()), SessionModel(cfg)
    for _ in range(cfg.prior_min_samples):
        z = rng.uniform(0.3, 0.7, 12)
        with_prior.add(z, a @ z + b)
        without.add(z, a @ z + b)
    assert without.propose(np.zeros(12), np.ones(12)) is None  # 6 < 16 samples
    step = with_prior.propose(np.zeros(12), np.ones(12))
    assert step is not None
    z1 = np.asarray(with_prior.z[-1]) + step.dz
    assert float(np.sum((a @ z1 + b) ** 2)) < float(
        np.sum((a @ np.asarray(with_prior.z[-1]) + b) ** 2)
    )
    wrong = SessionModel(cfg, prior=(-a).tolist())  # a prior of the opposite sign
    for _ in range(40):
        z = rng.uniform(0.2, 0.8, 12)
        wrong.add(z, a @ z + b)
    fitted = wrong.fit()
    assert fitted is not None
    assert float(np.linalg.norm(fitted[1] - a)) < 0.1 * float(np.linalg.norm(a))
    again = SessionModel.from_state_dict(with_prior.state_dict())
    assert again.prior == with_prior.prior


def _last_one_out() -> tuple[np.ndarray, np.ndarray]:
    """One error just outside its tolerance (1.2) that a parameter brings in only by moving
    seven in-target errors (0) toward theirs: y = a + J d with J (8, 1)."""
    a = np.r_[1.2, np.zeros(7)]
    jac = np.r_[-1.0, np.ones(7)].reshape(8, 1)
    return a, jac


def test_the_hinge_brings_the_last_error_in_where_the_squared_sum_leaves_it_out() -> None:
    """||y||^2 alone trades the one error a fifth past its tolerance against the seven in
    target and leaves it out (1.2 -> about 1.06); with the hinge the step brings it in and
    keeps the others in."""
    a, jac = _last_one_out()
    lo, hi, prox = np.full(1, -0.5), np.full(1, 0.5), np.full(1, 0.5)
    plain = a + jac @ trust_step(a, jac, lo, hi, prox)
    assert plain[0] > 1.0
    m = SessionModel(edge=[True] * 8)
    d = m.hinged_step(a, jac, lo, hi, prox)
    assert np.all(np.abs(a + jac @ d) <= 1.0), a + jac @ d
    assert lo[0] <= d[0] <= hi[0]
    # without the edge mask on the first error it is left out as before
    m.edge = [False] + [True] * 7
    assert (a + jac @ m.hinged_step(a, jac, lo, hi, prox))[0] > 1.0


def _total(
    d: np.ndarray, m: SessionModel, a: np.ndarray, jac: np.ndarray, prox: np.ndarray
) -> float:
    """The hinged step's objective: the model's cost after d plus the proximal penalty."""
    return m.cost(a + jac @ d) + float(prox @ d**2)


def test_the_hinged_step_is_the_optimum_of_its_convex_objective() -> None:
    """On random coupled problems inside random trust boxes, the active-set rounds reach the
    objective a general bounded minimiser reaches (it is convex: a sum of squares and squared
    hinges of affine maps), within 1e-6, and stay inside the box."""
    from scipy.optimize import minimize

    rng = np.random.default_rng(9)
    for _ in range(20):
        jac = rng.normal(0.0, 4.0, (8, 12))
        a = rng.normal(0.0, 1.5, 8)
        r = rng.uniform(0.02, 0.25)
        lo, hi = np.full(12, -r), np.full(12, r)
        lo[rng.integers(12)] = 0.0  # a parameter on its bound
        prox = np.full(12, 0.5)
        m = SessionModel(edge=list(rng.uniform(size=8) < 0.8))
        d = m.hinged_step(a, jac, lo, hi, prox)
        assert np.all(d >= lo) and np.all(d <= hi)

        box = list(zip(lo, hi, strict=True))
        ref = minimize(_total, np.zeros(12), (m, a, jac, prox), method="L-BFGS-B", bounds=box)
        assert _total(d, m, a, jac, prox) <= float(ref.fun) + 1e-6


def test_cost_hinges_only_on_edge_outputs_beyond_the_inner_edge() -> None:
    cfg = ModelConfig(hinge_edge=0.75, hinge_weight=10.0)
    y = np.array([0.5, 1.25, -1.25, 2.0])
    assert SessionModel(cfg).cost(y) == float(y @ y)  # no edge: ||y||^2
    hinged = SessionModel(cfg, edge=[True, True, True, False]).cost(y)
    assert hinged == float(y @ y) + 10.0 * (0.5**2 + 0.5**2)


def test_a_model_with_an_edge_proposes_and_judges_by_its_hinged_cost() -> None:
    """propose's fitted and predicted errors are rated by cost(); judge rates a step the same
    way; a step is proposed where the plain cost alone promises too little."""
    rng = np.random.default_rng(10)
    jac = np.zeros((8, 12))
    jac[:, 0] = np.r_[-5.0, np.full(7, 5.0)]
    a0 = np.r_[1.2, np.zeros(7)]
    cfg = ModelConfig(min_gain=0.3)
    plain, hinged = SessionModel(cfg), SessionModel(cfg, edge=[True] * 8)
    for i in range(20):
        z = np.full(12, 0.5) if i == 19 else rng.uniform(0.4, 0.6, 12)  # the latest at 0.5
        y = a0 + jac @ (z - 0.5)
        plain.add(z, y)
        hinged.add(z, y)
    step = hinged.propose(np.zeros(12), np.ones(12))
    assert step is not None
    assert np.all(np.abs(step.predicted) <= 1.0)
    judged = hinged.judge(step.dz)
    assert judged is not None
    assert judged == (hinged.cost(step.fitted), hinged.cost(step.predicted))
    # the squared sum alone: the best step gains less than 30 % of ||a||^2, so none
    assert plain.propose(np.zeros(12), np.ones(12)) is None
