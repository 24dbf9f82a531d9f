"""Online on-policy PICE (Li et al. 2022, Algorithm 2) with early stopping.

Samples arrive one impedance update at a time. While learning is active, every batch of
Nb = batch_size samples is first checked against the early-stopping rules (tuner.rules:
the 95 % interval of the cost slope lies below zero - only when no safety reset happened in
the batch - or the mean cost < 0.043); if a rule fires, learning is deactivated and the
current policy is kept. Otherwise the current greedy policy is evaluated on the batch
(evaluating the next pair at u' = pi(x'), see tuner.evaluation), improved, and the batch
discarded. While learning is inactive, actions are greedy (no exploration) and costs are
monitored in windows of Nb: learning is reactivated when a full window satisfies neither
rule (cost no longer provably falling and above the threshold), on a safety reset, or by an
explicit reactivate(reason).

Two guards on what is deployed: an evaluation that is uncertified, or whose
solution lies on the ||r|| = delta ball edge (tuner.pice.on_ball_edge), does not replace the
current Q (the batch is discarded, learning stays active). Before refusing, the evaluation
is solved again with a larger proximal weight (PICEConfig.online.prox_growth, up to
online.prox_retries times): nearer the current Q, strongly monotone, so usually certified
and inside the ball. Each online update runs under the Newton step budget
PICEConfig.online.step_budget (over all its solves), which bounds its worst case.

An early stop can be vetoed: observe(..., in_target=False) says the phase's latest update is
outside the target set; a rule that fires then is ignored for this batch (recorded in
last_decision) and the batch is evaluated and the policy improved. Why: on the sim most
early stops of the failing sessions fired while the phase was out of target, leaving a policy
that pushes the wrong way deployed (docs/research/tuning.md, fix 4).

allow_learning=False gives an offline-only learner: greedy actions, no policy update and no
reactivation ever (PICE Fig. 4b: deploying offline policies alone).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tuner.boxqp import BoxQPPolicy
from tuner.pice import PICEConfig, Transitions, TunerInputError, evaluate, on_ball_edge, r_of
from tuner.rules import early_stop
from tuner.vi import Evaluation

FloatArray = NDArray[np.float64]
Sample = tuple[FloatArray, FloatArray, float, FloatArray]
STATE_VERSION = 1


def _transitions(samples: list[Sample]) -> Transitions:
    return Transitions(
        np.array([s[0] for s in samples]),
        np.array([s[1] for s in samples]),
        np.array([s[2] for s in samples]),
        np.array([s[3] for s in samples]),
    )


class OnlinePICE:
    """One phase's online learner: act, observe, update every batch_size samples.

    Args:
        config: settings (PICEConfig() by default).
        rng: generator for the exploration noise; default np.random.default_rng(0), so a
            run is reproducible bit for bit.
        H: optional initial Q matrix (for example an offline result's H); zero (policy
            u = 0) by default.
        constant: constant term of the initial Q.
        allow_learning: False for an offline-only learner (never updates or reactivates).
    """

    def __init__(
        self,
        config: PICEConfig | None = None,
        rng: np.random.Generator | None = None,
        H: ArrayLike | None = None,
        constant: float = 0.0,
        allow_learning: bool = True,
    ) -> None:
        self.config = config or PICEConfig()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        k = self.config.k
        h = np.zeros((k, k)) if H is None else np.array(H, dtype=np.float64)
        if h.shape != (k, k) or not np.all(np.isfinite(h)) or not np.allclose(h, h.T):
            raise TunerInputError(
                f"OnlinePICE H: need a finite symmetric ({k}, {k}) matrix, got shape {h.shape}"
            )
        self._set_q(h, float(constant))
        self.allow_learning = bool(allow_learning)
        self.learning_active = self.allow_learning
        self.policy_updates = 0
        self.vetoed_stops = 0
        self.refused_updates = 0
        self.refused_uncertified = 0
        self.last_decision: str | None = None
        self._buf: list[Sample] = []  # the current batch (early-stop rules)
        self._buf_reset = False
        self._monitor: list[float] = []

    def _set_q(self, h: FloatArray, constant: float) -> None:
        self.H = 0.5 * (h + h.T)
        self.constant = constant
        self._policy = BoxQPPolicy(self.H, self.config.n_state)

    def _state(self, x: ArrayLike, name: str) -> FloatArray:
        v = np.asarray(x, dtype=np.float64)
        if v.shape != (self.config.n_state,) or not np.all(np.isfinite(v)):
            raise TunerInputError(f"{name} must be finite with shape ({self.config.n_state},)")
        return v

    def greedy(self, x: ArrayLike) -> FloatArray:
        """Greedy action in [-1, 1]^m of the current Q (no exploration)."""
        return self._policy(self._state(x, "x"))

    def act(self, x: ArrayLike) -> FloatArray:
        """Action to apply: greedy, plus clipped Gaussian exploration while learning."""
        u = self.greedy(x)
        std = self.config.exploration_std
        if self.learning_active and std > 0.0:
            u = np.clip(u + self.rng.normal(0.0, std, u.shape[0]), -1.0, 1.0)
        return u

    def observe(
        self,
        x: ArrayLike,
        u: ArrayLike,
        g: float,
        x_next: ArrayLike,
        safety_reset: bool = False,
        in_target: bool | None = None,
    ) -> bool:
        """Record one sample; returns True when a policy update happened at this call.

        safety_reset marks a sample whose update hit the safety bound (parameters reset):
        the slope rule then does not apply to its batch, and inactive learning restarts.
        in_target: whether x_next (the latest update) lies in the target set; False vetoes
        an early stop at the end of this batch (None: no veto, the paper's rules alone).
        """
        xv, xn = self._state(x, "x"), self._state(x_next, "x_next")
        uv = np.asarray(u, dtype=np.float64)
        if uv.shape != (self.config.n_action,) or not np.all(np.isfinite(uv)):
            raise TunerInputError(f"u must be finite with shape ({self.config.n_action},)")
        if not np.isfinite(g):
            raise TunerInputError("g (stage cost) must be finite")
        if not self.allow_learning:
            return False
        if not self.learning_active:
            self._monitor.append(float(g))
            if safety_reset:
                self.reactivate("safety reset while learning was inactive")
            elif len(self._monitor) >= self.config.batch_size:
                es = early_stop(
                    self._monitor, self.config.early_stop_cost, self.config.early_stop_confidence
                )
                self._monitor = []
                if not es.stop:
                    self.reactivate(
                        f"cost no longer decreasing and mean {es.mean_cost:.4g} >= "
                        f"{self.config.early_stop_cost}"
                    )
            return False
        sample = (xv, uv, float(g), xn)
        self._buf.append(sample)
        self._buf_reset = self._buf_reset or safety_reset
        if len(self._buf) < self.config.batch_size:
            return False
        batch = _transitions(self._buf)
        had_reset = self._buf_reset
        self._buf, self._buf_reset = [], False
        es = early_stop(
            batch.g.tolist(),
            self.config.early_stop_cost,
            self.config.early_stop_confidence,
            had_reset=had_reset,
        )
        if es.stop and in_target is False:
            self.vetoed_stops += 1
            self.last_decision = (
                f"early stop ({es.reason}) ignored: the latest update is outside the target set"
            )
        elif es.stop:
            self.learning_active = False
            self._monitor = []
            if es.reason == "slope":
                self.last_decision = (
                    f"deactivated: cost slope 95% interval below zero (upper {es.ci_high:.3g})"
                )
            else:
                self.last_decision = (
                    f"deactivated: mean cost {es.mean_cost:.4g} < {self.config.early_stop_cost}"
                )
            return False
        ev = self._evaluate(batch)
        if not ev.converged:
            self.refused_updates += 1
            self.refused_uncertified += 1
            self.last_decision = (
                f"update skipped: evaluation not certified (relative natural residual "
                f"{ev.rel_residual:.2e} after {ev.iterations} steps)"
            )
            return False
        if on_ball_edge(ev.ball_r, self.config.ball_radius):
            self.refused_updates += 1
            self.last_decision = (
                f"update skipped: evaluation on the ||H|| = {self.config.ball_radius:g} ball "
                "edge (the bound, not the data, decided it)"
            )
            return False
        self._set_q(ev.H, ev.constant)
        self.policy_updates += 1
        return True

    def _evaluate(self, batch: Transitions) -> Evaluation:
        """Online evaluation of the current policy on batch, under the step budget.

        With PICEConfig.online.prox_growth > 1, an evaluation that ends on the ball edge or
        is not certified is solved again with the proximal weight multiplied by the growth
        factor, at most online.prox_retries times: the first solve may take half of the
        step budget, each retry what is left. A larger weight keeps the solution nearer the
        current Q (the inequality becomes strongly monotone, and Newton converges in fewer
        steps): the smallest weight of the sequence whose solution is certified and decided
        by the data, not by the bound, is used.
        """
        cfg = self.config
        r0 = r_of(self.H, self.constant, True)
        solve = cfg.online
        budget, prox = solve.step_budget, solve.prox
        retries = solve.prox_retries if solve.prox_growth > 1.0 and prox > 0 else 0
        first = budget if budget is None or retries == 0 else max(1, budget // 2)
        ev = evaluate(batch, self._policy, cfg, r0=r0, max_steps=first, prox=prox)
        used = ev.iterations
        for _ in range(retries):
            if ev.converged and not on_ball_edge(ev.ball_r, cfg.ball_radius):
                break
            left = None if budget is None else budget - used
            if left is not None and left < 1:
                break
            prox *= solve.prox_growth
            ev = evaluate(batch, self._policy, cfg, r0=r0, max_steps=left, prox=prox)
            used += ev.iterations
        return ev

    def reactivate(self, reason: str) -> None:
        """Turn online learning back on (fresh batch), recording why (never offline-only)."""
        if not self.allow_learning:
            self.last_decision = f"reactivation refused (offline-only policy): {reason}"
            return
        self.learning_active = True
        self._buf, self._buf_reset, self._monitor = [], False, []
        self.last_decision = f"reactivated: {reason}"

    def state_dict(self) -> dict[str, Any]:
        """JSON-safe snapshot (lists, not arrays) for storage and crash resume."""
        return {
            "version": STATE_VERSION,
            "config": self.config.to_dict(),
            "H": self.H.tolist(),
            "constant": self.constant,
            "learning_active": self.learning_active,
            "allow_learning": self.allow_learning,
            "policy_updates": self.policy_updates,
            "vetoed_stops": self.vetoed_stops,
            "refused_updates": self.refused_updates,
            "refused_uncertified": self.refused_uncertified,
            "last_decision": self.last_decision,
            "buffer": [[s[0].tolist(), s[1].tolist(), s[2], s[3].tolist()] for s in self._buf],
            "buffer_had_reset": self._buf_reset,
            "monitor": list(self._monitor),
            "rng": self.rng.bit_generator.state,
        }

    @classmethod
    def from_state_dict(
        cls, d: dict[str, Any], rng: np.random.Generator | None = None
    ) -> OnlinePICE:
        """Rebuild a learner from state_dict(); the stored generator state unless rng given."""
        if d.get("version") != STATE_VERSION:
            raise TunerInputError(
                f"OnlinePICE state version {d.get('version')!r} unsupported; expected "
                f"{STATE_VERSION}"
            )
        if rng is None:
            bitgen = getattr(np.random, str(d["rng"]["bit_generator"]))(0)
            bitgen.state = d["rng"]
            rng = np.random.Generator(bitgen)
        obj = cls(
            PICEConfig.from_dict(d["config"]),
            rng=rng,
            H=d["H"],
            constant=float(d["constant"]),
            allow_learning=bool(d.get("allow_learning", True)),
        )
        obj.learning_active = bool(d["learning_active"])
        obj.policy_updates = int(d["policy_updates"])
        obj.vetoed_stops = int(d.get("vetoed_stops", 0))
        obj.refused_updates = int(d.get("refused_updates", 0))
        obj.refused_uncertified = int(d.get("refused_uncertified", 0))
        obj.last_decision = d["last_decision"]
        obj._buf = [_sample(s) for s in d["buffer"]]
        obj._buf_reset = bool(d["buffer_had_reset"])
        obj._monitor = [float(c) for c in d["monitor"]]
        return obj


def _sample(s: list[Any]) -> Sample:
    x, u, g, xn = s
    return (
        np.array(x, dtype=np.float64),
        np.array(u, dtype=np.float64),
        float(g),
        np.array(xn, dtype=np.float64),
    )
