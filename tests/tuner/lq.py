"""Shared builder: a discounted linear-quadratic system with exact Q-functions from scipy.

x' = A x + B u (+ noise), g = x'Rs x + u'Ra u, discount alpha. For u = -K x the exact Q is
z'H z with H = [[Rs + a A'PA, a A'PB], [a B'PA, Ra + a B'PB]], P from the discrete
Lyapunov equation P = Rs + K'Ra K + a (A - BK)' P (A - BK); the optimum from the
discounted Riccati equation (scipy.linalg.solve_discrete_are on sqrt(a) A, sqrt(a) B).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_discrete_are, solve_discrete_lyapunov

from tuner.pice import Transitions

FloatArray = NDArray[np.float64]


def _a() -> FloatArray:
    return np.array([[0.6, 0.2], [-0.1, 0.7]])


def _b() -> FloatArray:
    return np.array([[0.3, -0.2, 0.1], [0.1, 0.25, -0.15]])


@dataclass
class LQ:
    """The test system (defaults: n = 2, m = 3, the paper's costs, discount 0.9)."""

    a: FloatArray = field(default_factory=_a)
    b: FloatArray = field(default_factory=_b)
    rs: FloatArray = field(default_factory=lambda: np.diag([1.0, 0.5]))
    ra: FloatArray = field(default_factory=lambda: 0.01 * np.eye(3))
    alpha: float = 0.9

    @property
    def n(self) -> int:
        return self.a.shape[0]

    @property
    def m(self) -> int:
        return self.b.shape[1]

    def q_of_gain(self, k: FloatArray) -> FloatArray:
        """Exact H of the linear policy u = -K x (discrete Lyapunov equation)."""
        acl = self.a - self.b @ k
        p = solve_discrete_lyapunov(np.sqrt(self.alpha) * acl.T, self.rs + k.T @ self.ra @ k)
        al, a, b = self.alpha, self.a, self.b
        return np.block(
            [
                [self.rs + al * a.T @ p @ a, al * a.T @ p @ b],
                [al * b.T @ p @ a, self.ra + al * b.T @ p @ b],
            ]
        )

    def optimal(self) -> tuple[FloatArray, FloatArray]:
        """(K*, H*) from the discounted Riccati equation."""
        p = solve_discrete_are(
            np.sqrt(self.alpha) * self.a, np.sqrt(self.alpha) * self.b, self.rs, self.ra
        )
        k = self.alpha * np.linalg.solve(
            self.ra + self.alpha * self.b.T @ p @ self.b, self.b.T @ p @ self.a
        )
        return k, self.q_of_gain(k)

    def cost(self, x: FloatArray, u: FloatArray) -> FloatArray:
        return np.einsum("bi,ij,bj->b", x, self.rs, x) + np.einsum("bi,ij,bj->b", u, self.ra, u)

    def off_policy(
        self,
        n_samples: int,
        rng: np.random.Generator,
        x_range: float = 0.3,
        u_range: float = 0.5,
        noise: float = 0.0,
    ) -> Transitions:
        """Samples from a uniformly random behaviour policy (off-policy data)."""
        x = rng.uniform(-x_range, x_range, (n_samples, self.n))
        u = rng.uniform(-u_range, u_range, (n_samples, self.m))
        xn = x @ self.a.T + u @ self.b.T + rng.normal(0.0, noise, (n_samples, self.n)) * (noise > 0)
        return Transitions(x, u, self.cost(x, u), xn)

    def on_policy(
        self,
        k: FloatArray,
        n_samples: int,
        rng: np.random.Generator,
        explore: float = 0.3,
        noise: float = 0.0,
        x0_range: float = 0.5,
    ) -> Transitions:
        """One trajectory under u = clip(-K x + exploration) (restarted when x gets tiny)."""
        xs, us, xns = [], [], []
        x = rng.uniform(-x0_range, x0_range, self.n)
        for _ in range(n_samples):
            u = np.clip(-k @ x + rng.normal(0.0, explore, self.m), -1.0, 1.0)
            xn = self.a @ x + self.b @ u + (rng.normal(0.0, noise, self.n) if noise > 0 else 0.0)
            xs.append(x)
            us.append(u)
            xns.append(xn)
            x = xn if np.linalg.norm(xn) > 0.05 else rng.uniform(-x0_range, x0_range, self.n)
        x_arr, u_arr = np.array(xs), np.array(us)
        return Transitions(x_arr, u_arr, self.cost(x_arr, u_arr), np.array(xns))

    def closed_loop_cost(self, k: FloatArray) -> float:
        """Mean over unit initial states of the discounted cost x0' P x0 of u = -K x."""
        h = self.q_of_gain(k)
        n = self.n
        ik = np.vstack([np.eye(n), -k])
        return float(np.trace(ik.T @ h @ ik)) / n


def gain_of(h: FloatArray, n: int) -> FloatArray:
    """K with u = -K x the unconstrained minimiser of a Q matrix (Huu invertible)."""
    return np.linalg.solve(h[n:, n:], h[n:, :n])
