"""The Harmonic RL experiment (Cetindag et al. 2024, Table II) on our sim, and PICE on it.

Data (section IV-B/C, Table I): Ns = 8000 offline SWE samples on the default patient. Every
sample walks one gait cycle; between cycles the SWE set point theta_e and damping C take a
uniform random step u in [-1, 1]^2 (1 deg and 0.002 Nm s/deg per unit; reflected at the
declared bounds, so u is the change really applied), every other parameter at the start
set. Measurement noise: zero-mean Gaussian, sigma = 0.01 rad (0.57 deg) added to every knee
angle sample. Generating the set walks Ns + 1 cycles (about 45 s on one core; the figure
`dataset_wall_s` measures it), deterministic given DATA_SEED, so it is regenerated rather
than cached.

States of each cycle, the same cycles for both:
- time: the paper's eq. 6, the four extrema [dP_i / 8 deg, dD_i / 0.24] (PICE scaling),
  cost g = sum dP^2 + 0.5 dD^2 (Rs of Li et al. 2022) + 0.01 |u|^2;
- harmonic: the whole-cycle state with N = 6 (research.whole_cycle.cycle_state: z-scores against
  the normative mean / SD), cost g = 1/2 |s|^2 + 0.01 |u|^2 (eq. 9).

Learners on each, from the paper's "naive" initial weights (Q = the stage cost's quadratic,
greedy action u = 0 everywhere): momentum Q-learning (eq. 16; eta 0.7, mu 0.9, gamma 0.7,
batch 100, one pass over the data = 80 steps) and offline PICE (Algorithm 1, same gamma, from
the policy u = 0) on all 8000 samples. The figure of merit is the paper's: the mean Bellman
error on the whole data set, BE = mean (Q(s,u) - g - gamma min_u+ Q(s+, u+))^2, its
improvement 100 (BE_0 - BE_final) / BE_0, and the iterations until BE stays within 1 % of
BE_0 of its final value. The step is eta_i = 0.7 / i (eq. 15: "proportional to 1/i") on
features normalised by the largest eigenvalue of their second moment (feature_scale, 11 for
the harmonic state, 2 for the time state): as printed (a constant 0.7 on raw features) both
states diverge on this data; the other readings are reported as variants. Plot:
benchmarks/results/harmonic_be.png (BE / BE_0 per iteration).

Also: harmonic vs time-domain online sessions on the default patient and the presets
(success, updates, and the normative-band RMS z-score of the final knee profile).
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.research.momentum_q import MomentumQConfig, momentum_q_step
from tuner.boxqp import BoxQPPolicy
from tuner.pice import PICEConfig, Transitions, evaluate, r_of
from tuner.quadratic import n_basis, quad_features, split_r, svec

RESULTS = Path(__file__).parent / "results"
N_SAMPLES = 8000
NOISE_RAD = 0.01
DATA_SEED = 11
ACTION_UNIT = (1.0, 0.002)  # SWE dtheta_e (deg), dC (Nm s/deg) per unit action
R_U = 0.01
CONVERGED_FRAC = 0.01
MAIN = "eta_0.7_over_i_normalised"
"""The reported schedule: eta_i = 0.7 / i (eq. 15's 1/i, Table I's 0.7) on features
normalised by feature_scale (the same eta then means the same for both states), mu 0.9."""


def _dataset(n: int = N_SAMPLES, seed: int = DATA_SEED) -> dict[str, Any]:
    """Walk n + 1 cycles with the SWE random walk; states, actions and costs of both kinds."""
    from benchmarks.research.whole_cycle import cycle_state
    from sim.params import DEFAULT_BOUNDS, START_PARAMS
    from sim.plant import SimPlant
    from tuner.features import extract_time_features
    from tuner.normative import load_curve, target_time_features

    curve = load_curve("adult_natural")
    target = target_time_features(curve)
    rng = np.random.default_rng(seed)
    plant = SimPlant("default", seed=seed)
    lo, hi = (np.asarray(a)[3, 1:] for a in DEFAULT_BOUNDS.arrays())
    unit = np.asarray(ACTION_UNIT)
    params = START_PARAMS.to_array()
    xs_t: list[np.ndarray] = []
    xs_h: list[np.ndarray] = []
    us: list[np.ndarray] = []
    t0 = time.perf_counter()
    walked = 0
    while len(xs_t) < n + 1:
        plant.apply(type(START_PARAMS).from_array(params))
        c = plant.walk(1)[0]
        walked += 1
        step = rng.uniform(-1.0, 1.0, 2)
        if not c.ok:
            continue
        y = c.knee_angle_deg + np.rad2deg(rng.normal(0.0, NOISE_RAD, c.n_samples))
        f = extract_time_features(y, c.phase, c.t_s, c.duration_s)
        dp, dd = f.errors(target)
        xs_t.append(np.ravel(np.column_stack([dp / 8.0, dd / 0.24])))
        xs_h.append(cycle_state(y, curve, c.t_s, c.duration_s))
        new = params[3, 1:] + step * unit
        new = np.where(new > hi, 2 * hi - new, new)
        new = np.where(new < lo, 2 * lo - new, new)
        us.append((new - params[3, 1:]) / unit)
        params[3, 1:] = new
    wall = time.perf_counter() - t0
    u = np.array(us[:n])
    out: dict[str, Any] = {"u": u, "dataset_wall_s": wall, "cycles_walked": walked}
    for name, xs in (("time", np.array(xs_t)), ("harmonic", np.array(xs_h))):
        x, xn = xs[:n], xs[1 : n + 1]
        if name == "time":
            w = np.tile([1.0, 0.5], 4)
            g = (x**2) @ w + R_U * (u**2).sum(axis=1)
        else:
            g = 0.5 * (x**2).sum(axis=1) + R_U * (u**2).sum(axis=1)
        out[name] = Transitions(x, u, g, xn)
    return out


def bellman_error(data: Transitions, r: np.ndarray, gamma: float, constant: bool) -> float:
    """Mean over the data of (Q(s,u) - g - gamma min_u+ Q(s+, u+))^2 (the paper's BE)."""
    n, m = data.x.shape[1], data.u.shape[1]
    h, _ = split_r(r, n + m, constant)
    u_next = BoxQPPolicy(h, n)(data.x_next)
    phi = quad_features(np.concatenate([data.x, data.u], axis=1), constant)
    phi_n = quad_features(np.concatenate([data.x_next, u_next], axis=1), constant)
    d = phi @ r - data.g - gamma * (phi_n @ r)
    return float(np.mean(d**2))


def _converged_at(be: list[float]) -> int:
    """First iteration after which BE stays within CONVERGED_FRAC * BE_0 of its final value."""
    tol = CONVERGED_FRAC * be[0]
    i = len(be) - 1
    while i > 0 and abs(be[i - 1] - be[-1]) <= tol:
        i -= 1
    return i


def feature_scale(data: Transitions) -> float:
    """Largest eigenvalue of the mean outer product of the quadratic features over the data
    (the curvature of the batch-mean squared Bellman error in r, up to the discount)."""
    phi = quad_features(np.concatenate([data.x, data.u], axis=1))
    return float(np.linalg.eigvalsh(phi.T @ phi / len(data))[-1])


def naive_r(data: Transitions, state: str) -> np.ndarray:
    """The paper's initial weights, the "naive" controller of no adjustment: Q = the stage
    cost's quadratic (blockdiag(Rs, Ru)), whose greedy action is u = 0 for every state."""
    n, m = data.x.shape[1], data.u.shape[1]
    rs = np.tile([1.0, 0.5], n // 2) if state == "time" else np.full(n, 0.5)
    return svec(np.diag(np.concatenate([rs, np.full(m, R_U)])))


def momentum_q(
    data: Transitions,
    cfg: MomentumQConfig,
    r0: np.ndarray,
    step: Callable[[int], float],
) -> list[float]:
    """BE on the whole set after each momentum step (eq. 16) of size step(i), i = 0, 1, ...
    (index 0 of the result: BE at r0)."""
    r, r_prev = r0.copy(), r0.copy()
    be = [bellman_error(data, r, cfg.gamma, cfg.constant_feature)]
    n = len(data)
    for i in range(cfg.iterations):
        idx = (np.arange(cfg.batch_size) + i * cfg.batch_size) % n
        batch = Transitions(data.x[idx], data.u[idx], data.g[idx], data.x_next[idx])
        r_new, _ = momentum_q_step(r, r_prev, batch, replace(cfg, eta=step(i)))
        r_prev, r = r, r_new
        err = bellman_error(data, r, cfg.gamma, cfg.constant_feature)
        be.append(err if np.isfinite(err) else float("inf"))
    return be


def pice_offline(data: Transitions, gamma: float, r0: np.ndarray) -> tuple[list[float], bool]:
    """BE after each offline PICE policy evaluation from the policy u = 0 (index 0: BE at
    r0, the naive Q), and whether every evaluation was certified."""
    n, m = data.x.shape[1], data.u.shape[1]
    cfg = PICEConfig(n_state=n, n_action=m, discount=gamma, max_policy_iterations=30)
    use_c = cfg.uses_constant(len(data))
    be = [bellman_error(data, r0, gamma, False)]
    pol = BoxQPPolicy(np.zeros((n + m, n + m)), n)
    r_prev = None
    certified = True
    for _ in range(cfg.max_policy_iterations):
        ev = evaluate(data, pol, cfg, r0=r_prev)
        certified = certified and ev.converged
        r = r_of(ev.H, ev.constant, use_c)
        be.append(bellman_error(data, r, gamma, use_c))
        pol = BoxQPPolicy(ev.H, n)
        if r_prev is not None and np.linalg.norm(r - r_prev) <= cfg.offline_tol:
            break
        r_prev = r
    return be, certified


def summary(be: list[float]) -> dict[str, Any]:
    """The paper's Table II figures of one BE curve, and its best point."""
    ok = bool(np.isfinite(be[-1]))
    return {
        "improvement_pct": round(100 * (be[0] - be[-1]) / be[0], 2) if ok else None,
        "iterations_to_converge": _converged_at(be) if ok else None,
        "iterations_run": len(be) - 1,
        "be_initial": float(f"{be[0]:.4g}"),
        "be_final": float(f"{be[-1]:.4g}") if ok else None,
        "best_improvement_pct": round(100 * (be[0] - min(be)) / be[0], 2),
    }


def schedules(lam: float) -> dict[str, tuple[Callable[[int], float], float]]:
    """Step-size readings of eta = 0.7 (Table I) with "eta^(i) proportional to 1/i" (eq. 15):
    name -> (step(i), momentum). MAIN is the reported one."""
    return {
        MAIN: (lambda i: 0.7 / (i + 1) / lam, 0.9),
        "eta_0.7_const_raw": (lambda i: 0.7, 0.9),
        "eta_0.7_over_i_raw": (lambda i: 0.7 / (i + 1), 0.9),
        "eta_0.7_const_normalised_mu0": (lambda i: 0.7 / lam, 0.0),
        "eta_0.07_const_normalised": (lambda i: 0.07 / lam, 0.9),
    }


def _plot(curves: dict[str, list[float]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, algo in zip(axes, ("momentum_q", "pice"), strict=True):
        for state, color in (("harmonic", "tab:blue"), ("time", "tab:red")):
            be = np.asarray(curves[f"{algo}_{state}"])
            ax.plot(be / be[0], color=color, marker="." if algo == "pice" else None,
                    label=f"{state} state")  # fmt: skip
        ax.set_xlabel("iteration" if algo == "momentum_q" else "policy evaluation")
        ax.set_ylabel("normalised mean Bellman error BE / BE_0")
        ax.set_title(
            "momentum Q-learning (eq. 16), eta 0.7 / i normalised, mu 0.9"
            if algo == "momentum_q"
            else "offline PICE (Algorithm 1)"
        )
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(f"SWE, default patient, Ns = {N_SAMPLES}, sigma = {NOISE_RAD} rad")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def be_experiment(n: int = N_SAMPLES) -> dict[str, Any]:
    """Table II on our sim: BE improvement and iterations, momentum Q-learning and PICE."""
    data = _dataset(n)
    out: dict[str, Any] = {
        "ns": n,
        "dataset_wall_s": round(data["dataset_wall_s"], 1),
        "dataset_cycles_per_s": round(data["cycles_walked"] / data["dataset_wall_s"], 1),
        "paper": {"harmonic": [15.70, 40], "time": [6.16, 30]},
        "main_schedule": MAIN,
    }
    curves: dict[str, list[float]] = {}
    for state in ("harmonic", "time"):
        d: Transitions = data[state]
        cfg = MomentumQConfig(n_state=d.x.shape[1], n_action=2, iterations=n // 100)
        lam = feature_scale(d)
        r0 = naive_r(d, state)
        out[f"{state}_state"] = {
            "dim": int(d.x.shape[1]),
            "unknowns": n_basis(d.x.shape[1] + 2),
            "feature_scale": float(f"{lam:.4g}"),
        }
        for name, (step, mu) in schedules(lam).items():
            t0 = time.perf_counter()
            be = momentum_q(d, replace(cfg, mu=mu), r0, step)
            res = summary(be) | {"wall_s": round(time.perf_counter() - t0, 2)}
            if name == MAIN:
                out[f"momentum_q_{state}"] = res
                curves[f"momentum_q_{state}"] = be
            else:
                out.setdefault("momentum_q_variants", {})[f"{name}_{state}"] = res
        t0 = time.perf_counter()
        pbe, cert = pice_offline(d, cfg.gamma, r0)
        out[f"pice_{state}"] = summary(pbe) | {
            "certified": cert,
            "wall_s": round(time.perf_counter() - t0, 2),
        }
        curves[f"pice_{state}"] = pbe
    RESULTS.mkdir(exist_ok=True)
    _plot(curves, RESULTS / "harmonic_be.png")
    out["plot"] = "benchmarks/results/harmonic_be.png"
    return out


def run() -> dict[str, Any]:
    out = be_experiment()
    with tempfile.TemporaryDirectory() as tmp:
        from benchmarks.harmonic_sessions import compare, compare_pretrained

        out["sessions"] = compare(Path(tmp))
        out["pretrained"] = compare_pretrained(Path(tmp))
    return out
