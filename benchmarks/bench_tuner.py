"""Tuner benchmarks: offline PICE, one online update, feature extraction, LQ accuracy.

Problem: the discounted linear-quadratic system of tests/tuner/lq.py (n = 2, m = 3, the
paper's costs, discount 0.9). Offline: 135 off-policy samples (uniform behaviour policy),
trained to ||r_i - r_(i-1)|| <= 1e-4 with every evaluation certified to a relative natural
residual <= 1e-8 (eval_tol), over H >= blkdiag(Rs, Ra) (the product's floor); timed against
lean_offline, the same iteration in lean numpy, in the same run (ratio_to_lean_median,
goal <= 3), which must give the same H (lean_max_rel_diff_H).
Online: batches of 15 on-policy samples (exploration std 0.3,
process noise std 0.05), timing the observe() call that evaluates and improves.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from scipy.linalg import solve_discrete_are, solve_discrete_lyapunov

import tuner.online as online_mod
from benchmarks.research.curves import reference_phase_labels
from tuner import OnlinePICE, PICEConfig, Transitions, train_lspi, train_offline
from tuner.costs import stage_floor
from tuner.evaluation import Evaluation
from tuner.features import extract_time_features, harmonic_coefficients
from tuner.normative import load_curve
from tuner.pice import evaluate

A = np.array([[0.6, 0.2], [-0.1, 0.7]])
B = np.array([[0.3, -0.2, 0.1], [0.1, 0.25, -0.15]])
RS = np.diag([1.0, 0.5])
RA = 0.01 * np.eye(3)
ALPHA = 0.9


def _cost(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    return np.einsum("bi,ij,bj->b", x, RS, x) + np.einsum("bi,ij,bj->b", u, RA, u)


def _q_of_gain(k: np.ndarray) -> np.ndarray:
    acl = A - B @ k
    p = solve_discrete_lyapunov(np.sqrt(ALPHA) * acl.T, RS + k.T @ RA @ k)
    return np.block(
        [
            [RS + ALPHA * A.T @ p @ A, ALPHA * A.T @ p @ B],
            [ALPHA * B.T @ p @ A, RA + ALPHA * B.T @ p @ B],
        ]
    )


def _optimal() -> tuple[np.ndarray, np.ndarray]:
    p = solve_discrete_are(np.sqrt(ALPHA) * A, np.sqrt(ALPHA) * B, RS, RA)
    k = ALPHA * np.linalg.solve(RA + ALPHA * B.T @ p @ B, B.T @ p @ A)
    return k, _q_of_gain(k)


def _off_policy(n: int, seed: int, noise: float) -> Transitions:
    rng = np.random.default_rng(seed)
    x = rng.uniform(-0.3, 0.3, (n, 2))
    u = rng.uniform(-0.5, 0.5, (n, 3))
    xn = x @ A.T + u @ B.T + noise * rng.normal(size=(n, 2))
    return Transitions(x, u, _cost(x, u), xn)


OFFLINE_CONFIG = PICEConfig(offline_tol=1e-4, eval_tol=1e-8, q_floor=stage_floor())
"""The product's offline settings (app.pretrain: the stage cost's floor) at eval_tol 1e-8."""


def lean_offline(data: Transitions, cfg: PICEConfig) -> tuple[np.ndarray, int]:
    """The same iteration as tuner.pice.policy_iteration (Newton solver, the floor, the
    constant feature, the trust ball, the exact greedy policy), written as lean numpy: one
    LSTD system per evaluation, a semismooth Newton run on the natural map from the previous
    Q (the first from the least-squares solution) with step halving, and the greedy gain
    (tuner.boxqp only for the states whose unconstrained action leaves the box). No solver
    portfolio, no certificate object. Returns (H, evaluations): the reference of the
    "offline vs lean" figures."""
    from tuner.boxqp import BoxQPPolicy

    k, n, nx = cfg.k, cfg.n_state, len(data)
    iu, ju = np.triu_indices(k)
    w = np.where(iu == ju, 1.0, np.sqrt(2.0))
    nb = iu.shape[0]
    use_c = cfg.uses_constant(nx)
    d = nb + int(use_c)
    sm = np.zeros((k * k, nb))  # vec(smat(r)) = sm @ r; svec(X) = sv @ vec(X)
    sm[iu * k + ju, np.arange(nb)] = sm[ju * k + iu, np.arange(nb)] = 1.0 / w
    sv = np.zeros((nb, k * k))
    sv[np.arange(nb), iu * k + ju] = w

    def feats(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        z = np.hstack([x, u])
        phi = z[:, iu] * z[:, ju] * w
        return np.hstack([phi, np.ones((nx, 1))]) if use_c else phi

    def smat(r: np.ndarray) -> np.ndarray:
        return (sm @ r[:nb]).reshape(k, k)

    def proj(y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        lam, q = np.linalg.eigh(smat(y))
        p = np.zeros(d)
        p[:nb] = sv @ ((q * np.maximum(lam, 0.0)) @ q.T).ravel()
        if use_c:
            p[nb] = max(y[nb], 0.0)
        nrm = math.sqrt(p @ p)
        return (p * (cfg.ball_radius / nrm) if nrm > cfg.ball_radius else p), lam, q, nrm

    def jac(y: np.ndarray, p: np.ndarray, lam: np.ndarray, q: np.ndarray, nrm: float) -> np.ndarray:
        lp = np.maximum(lam, 0.0)
        dl = lam[:, None] - lam[None, :]
        same = np.abs(dl) <= 1e-12 * max(1.0, float(np.abs(lam).max()))
        om = np.where(same, (lam[:, None] + lam[None, :] > 0.0) * 1.0,
                      (lp[:, None] - lp[None, :]) / np.where(same, 1.0, dl))  # fmt: skip
        qq = np.kron(q, q)  # vec(Q X Q') = kron(Q, Q) vec(X)
        jm = np.zeros((d, d))
        jm[:nb, :nb] = sv @ qq @ (om.ravel()[:, None] * (qq.T @ sm))
        if use_c:
            jm[nb, nb] = float(y[nb] > 0.0)
        if nrm > cfg.ball_radius:
            ph = p / cfg.ball_radius
            jm = (cfg.ball_radius / nrm) * (jm - np.outer(ph, ph @ jm))
        return jm

    floor = np.zeros(d)
    floor[:nb][iu == ju] = cfg.q_floor or 0.0
    phi = feats(data.x, data.u)
    b0 = phi.T @ data.g / nx
    h = np.zeros((k, k))
    r_prev: np.ndarray | None = None
    eye = np.eye(d)
    for it in range(1, cfg.max_policy_iterations + 1):
        if r_prev is None:
            un = np.zeros((nx, cfg.n_action))
        else:
            un = -np.linalg.solve(h[n:, n:], h[n:, :n] @ data.x_next.T).T
            out = np.abs(un).max(axis=1) > 1.0
            if out.any():
                un[out] = BoxQPPolicy(h, n)(data.x_next[out])
        a = phi.T @ (phi - cfg.discount * feats(data.x_next, un)) / nx
        b = b0 - a @ floor
        r = np.linalg.lstsq(a, b, rcond=None)[0] if r_prev is None else r_prev - floor
        gam = 1.0 / float(np.linalg.norm(a))
        m_gam = eye - gam * a
        scale = cfg.eval_tol * max(float(np.linalg.norm(b)), 1e-300) / max(1.0, 1.0 / gam)
        r = proj(r)[0]
        y = m_gam @ r + gam * b
        p, lam, q, nrm = proj(y)
        f = r - p
        bn = max(math.sqrt(b @ b), 1e-300)
        fn = math.sqrt(f @ f)
        for _ in range(60):
            if fn <= scale * max(1.0, math.sqrt(r @ r) / bn):
                break
            step = np.linalg.solve(eye - jac(y, p, lam, q, nrm) @ m_gam, -f)
            t = 1.0
            for _ in range(20):
                rn = r + t * step
                yn = m_gam @ rn + gam * b
                pn, lamn, qn, nrmn = proj(yn)
                fnew = rn - pn
                fnn = math.sqrt(fnew @ fnew)
                if fnn < fn or t < 1e-5:
                    break
                t *= 0.5
            r, y, p, lam, q, nrm, f, fn = rn, yn, pn, lamn, qn, nrmn, fnew, fnn
        r_full = proj(r)[0] + floor
        h = smat(r_full)
        if r_prev is not None and float(np.linalg.norm(r_full - r_prev)) <= cfg.offline_tol:
            return h, it
        r_prev = r_full
    return h, cfg.max_policy_iterations


def _offline(noise: float, n_sets: int = 20, repeats: int = 5) -> dict[str, object]:
    """Per data set: the best of `repeats` timed runs (filters load spikes of a shared
    machine) of train_offline and of lean_offline, interleaved; the figures are the median
    and p90 over data sets, and the median of the per-set ratios."""
    cfg = OFFLINE_CONFIG
    times, lean_times, iters, certified, worst, converged = [], [], [], 0, 0.0, 0
    total_evals = 0
    diff = 0.0
    for seed in range(n_sets):
        data = _off_policy(135, seed, noise)
        res = train_offline(data, cfg)  # warm-up and checks
        total_evals += len(res.evaluations)
        certified += sum(e.rel_residual <= 1e-8 for e in res.evaluations)
        worst = max(worst, max(e.rel_residual for e in res.evaluations))
        converged += int(res.converged)
        iters.append(res.iterations)
        h_lean, _ = lean_offline(data, cfg)
        diff = max(diff, float(np.abs(h_lean - res.H).max() / np.abs(res.H).max()))
        best, best_lean = np.inf, np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            train_offline(data, cfg)
            t1 = time.perf_counter()
            lean_offline(data, cfg)
            t2 = time.perf_counter()
            best, best_lean = min(best, t1 - t0), min(best_lean, t2 - t1)
        times.append(best)
        lean_times.append(best_lean)
    ms, lean_ms = np.array(times) * 1e3, np.array(lean_times) * 1e3
    return {
        "median_ms": round(float(np.median(ms)), 3),
        "p90_ms": round(float(np.percentile(ms, 90)), 3),
        "lean_median_ms": round(float(np.median(lean_ms)), 3),
        "ratio_to_lean_median": round(float(np.median(ms / lean_ms)), 2),
        "lean_max_rel_diff_H": float(f"{diff:.3g}"),
        "evaluations_certified": f"{certified}/{total_evals}",
        "max_rel_natural_residual": float(f"{worst:.3g}"),
        "converged_sets": f"{converged}/{n_sets}",
        "median_evaluations": float(np.median(iters)),
    }


def _online_run(
    seed: int, updates_each: int, clock: Any = time.perf_counter
) -> tuple[list[float], int]:
    """One deterministic learner run; the time of each batch-completing observe() call
    (clock: time.perf_counter for wall time, time.process_time for this process's CPU time,
    which other processes on a shared machine do not inflate)."""
    # The early-stopping rules are disabled (cost 0, confidence ~1): every 15th call
    # completes a batch and evaluates + improves. The floor is the product's for the time
    # state (tuner.statekind.StateKind.config): H >= blkdiag(Rs, Ra).
    cfg = PICEConfig(early_stop_cost=0.0, early_stop_confidence=1 - 1e-12, q_floor=stage_floor())
    learner = OnlinePICE(cfg, rng=np.random.default_rng(seed))
    rng = np.random.default_rng(1000 + seed)
    x = rng.uniform(-1, 1, 2)
    times: list[float] = []
    skipped = 0
    for step in range(15 * updates_each):
        u = learner.act(x)
        xn = A @ x + B @ u + rng.normal(0, 0.05, 2)
        g = float(_cost(x[None], u[None])[0])
        t0 = clock()
        updated = learner.observe(x, u, g, xn)
        dt = clock() - t0
        if step % cfg.batch_size == cfg.batch_size - 1:
            times.append(dt)
            skipped += int(not updated)
        x = xn if np.linalg.norm(xn) > 0.1 else rng.uniform(-1, 1, 2)
    return times, skipped


def _online(n_learners: int = 12, updates_each: int = 30, repeats: int = 3) -> dict[str, object]:
    """Each (deterministic) learner run is repeated. The tails (p50 .. max) are over every
    timed update of every repeat, as a session would see them; `best_of_N_p99_ms` is the p99
    of the per-update minimum over the repeats (the load-filtered cost of the computation).
    max_cpu_ms: the worst update in CPU time of this process (best of the repeats), the
    figure for the <= 3 ms goal on a host shared with other jobs."""
    all_times: list[float] = []
    best: list[float] = []
    cpu: list[float] = []
    skipped = 0
    for seed in range(n_learners):
        runs = [_online_run(seed, updates_each) for _ in range(repeats)]
        for r in runs:
            all_times += r[0]
        best += np.min([r[0] for r in runs], axis=0).tolist()
        skipped += runs[0][1]
        cruns = [_online_run(seed, updates_each, time.process_time) for _ in range(repeats)]
        cpu += np.min([r[0] for r in cruns], axis=0).tolist()
    ms = np.array(all_times) * 1e3
    return {
        "max_cpu_ms": round(float(np.max(cpu) * 1e3), 3),
        "updates_timed": len(all_times),
        "p50_ms": round(float(np.median(ms)), 3),
        "p90_ms": round(float(np.percentile(ms, 90)), 3),
        "p99_ms": round(float(np.percentile(ms, 99)), 3),
        "max_ms": round(float(ms.max()), 3),
        f"best_of_{repeats}_p99_ms": round(float(np.percentile(np.array(best) * 1e3, 99)), 3),
        "skipped_uncertified": skipped,
    }


def _online_steps(n_learners: int = 12, updates_each: int = 30) -> dict[str, object]:
    """Solver steps per online update (load-independent, unlike the times): the same runs
    with tuner.online's evaluate wrapped to record Evaluation.iterations."""
    steps: list[int] = []
    original = online_mod.evaluate

    def recording(*args: Any, **kwargs: Any) -> Evaluation:
        ev = original(*args, **kwargs)
        steps.append(ev.iterations)
        return ev

    online_mod.evaluate = recording
    try:
        for seed in range(n_learners):
            _online_run(seed, updates_each)
    finally:
        online_mod.evaluate = original
    arr = np.array(steps)
    return {
        "solver_steps_p50": float(np.median(arr)),
        "solver_steps_p90": float(np.percentile(arr, 90)),
        "solver_steps_p99": float(np.percentile(arr, 99)),
        "solver_steps_max": int(arr.max()),
    }


def _features(repeats: int = 400) -> dict[str, object]:
    curve = load_curve()
    labels = reference_phase_labels(curve)
    # One 200 Hz cycle of 1.1 s (221 samples) built from the normative curve.
    z = np.linspace(0, 1, 221)
    y = np.interp(z, curve.pct / 100, curve.mean_deg)
    ph = labels[np.clip(np.round(z * 100).astype(int), 0, 100)]
    t = 10.0 + 1.1 * z
    out: dict[str, object] = {}
    for name, fn in (
        ("time_features_us_per_cycle", lambda: extract_time_features(y, ph, t_s=t)),
        ("harmonics_us_per_cycle", lambda: harmonic_coefficients(y, 6, t_s=t)),
    ):
        fn()
        best = np.inf
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(repeats):
                fn()
            best = min(best, (time.perf_counter() - t0) / repeats)
        out[name] = round(best * 1e6, 1)
    return out


def _accuracy() -> dict[str, object]:
    k_opt, h_opt = _optimal()
    k0 = np.array([[0.5, 0.1], [-0.3, 0.4], [0.2, -0.2]])
    data = _off_policy(135, 0, 0.0)
    cfg = PICEConfig()
    ev = evaluate(data, lambda x: np.clip(-np.atleast_2d(x) @ k0.T, -1, 1), cfg)
    exact = _q_of_gain(k0)
    res = train_offline(data, cfg)
    floored = train_offline(data, PICEConfig(q_floor=stage_floor()))
    k = np.linalg.solve(res.H[2:, 2:], res.H[2:, :2])
    return {
        "lq_eval_rel_err_H_vs_lyapunov": float(
            f"{np.abs(ev.H - exact).max() / np.abs(exact).max():.3g}"
        ),
        "lq_offline_rel_err_H_vs_riccati": float(
            f"{np.abs(res.H - h_opt).max() / np.abs(h_opt).max():.3g}"
        ),
        "lq_offline_gain_err_B(K-K*)": float(f"{np.abs(B @ (k - k_opt)).max():.3g}"),
        "lq_offline_evaluations": res.iterations,
        "lq_offline_floor_rel_err_H_vs_riccati": float(
            f"{np.abs(floored.H - h_opt).max() / np.abs(h_opt).max():.3g}"
        ),
    }


def _closed_loop_ratio(h: np.ndarray) -> float:
    """Cost of the greedy policy of h from unit initial states, relative to the optimum."""
    k_opt, _ = _optimal()

    def cost(k: np.ndarray) -> float:
        ik = np.vstack([np.eye(2), -k])
        return float(np.trace(ik.T @ _q_of_gain(k) @ ik))

    k = np.linalg.solve(h[2:, 2:] + 1e-12 * np.eye(3), h[2:, :2])
    if np.abs(np.linalg.eigvals(A - B @ k)).max() * np.sqrt(ALPHA) >= 1.0:
        return float("inf")
    return cost(k) / cost(k_opt)


def _accuracy_noisy(n_sets: int = 20) -> dict[str, object]:
    """Noisy data: closed-loop cost of PICE vs LSPI policies; PSD-ness at N = 15."""
    cfg = PICEConfig()
    pice, lspi = [], []
    for seed in range(n_sets):
        data = _off_policy(135, seed, 0.02)
        pice.append(_closed_loop_ratio(train_offline(data, cfg).H))
        lspi.append(_closed_loop_ratio(train_lspi(data, cfg).H))
    # an unstable closed loop has ratio inf: counted, not hidden in the median
    unstable = {k: int(np.sum(~np.isfinite(v))) for k, v in (("pice", pice), ("lspi", lspi))}
    k0 = np.array([[0.5, 0.1], [-0.3, 0.4], [0.2, -0.2]])
    pol = lambda x: np.clip(-np.atleast_2d(x) @ k0.T, -1, 1)  # noqa: E731
    indefinite, pice_min_eig = 0, np.inf
    for seed in range(n_sets):
        data = _off_policy(15, 100 + seed, 0.1)
        indefinite += int(np.linalg.eigvalsh(evaluate(data, pol, cfg, solver="lstsq").H).min() < 0)
        pice_min_eig = min(
            pice_min_eig, float(np.linalg.eigvalsh(evaluate(data, pol, cfg).H).min())
        )
    return {
        "lq_noise0.02_N135_pice_cost_ratio_median": round(float(np.median(pice)), 4),
        "lq_noise0.02_N135_lspi_cost_ratio_median": round(float(np.median(lspi)), 4),
        "lq_noise0.02_N135_pice_unstable_policies": f"{unstable['pice']}/{n_sets}",
        "lq_noise0.02_N135_lspi_unstable_policies": f"{unstable['lspi']}/{n_sets}",
        "lq_noise0.1_N15_lstd_indefinite_sets": f"{indefinite}/{n_sets}",
        "lq_noise0.1_N15_pice_min_eigenvalue": float(f"{pice_min_eig:.3g}"),
    }


def run() -> dict[str, object]:
    out: dict[str, object] = {}
    for key, val in _offline(0.0).items():
        out[f"offline135_noisefree_{key}"] = val
    for key, val in _offline(0.02).items():
        out[f"offline135_noise0.02_{key}"] = val
    for key, val in _online().items():
        out[f"online_update15_{key}"] = val
    for key, val in _online_steps().items():
        out[f"online_update15_{key}"] = val
    out.update(_features())
    out.update(_accuracy())
    out.update(_accuracy_noisy())
    return out
