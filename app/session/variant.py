"""The tuning variant: how the tuner runs inside a session, beyond what a clinician chooses.

A session spec (app.session.specs) holds what a clinician or a deployment chooses. The
variant holds what an experiment varies: the action scaling, the peak-time normalisation,
the safety reset, the state's timing scale, the evaluation algorithm and which phases start
from a random Q. The product runs ``PRODUCT``; the research harness passes named presets
(benchmarks/research/variants.py) to SessionManager.create, never through the HTTP API.
docs/research/tuning.md says why each product value was kept.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Literal

from app.errors import InvalidInputError
from plant.types import PHASES

PAPER_DURATION_SCALE_FRAC = 0.24
"""Timing error (fraction of the cycle) that maps to a normalised state of 1 (the paper's)."""


@dataclass(frozen=True)
class TuningVariant:
    """One tuning variant (frozen; a preset is named, not assembled from flags).

    Attributes:
        name: the preset's name (recorded with the session's engine snapshot).
        action_scaling: "range": K and C steps widened to 1/30 of the plant's range
            (tuner.costs.range_scaling); "paper": the paper's fixed steps.
        safety_reset: "phase": a peak beyond the safety bound resets that phase's
            parameters (all phases if it violates again right after its reset); "all":
            every phase.
        duration_scale_frac: timing error (fraction of the cycle) that maps to a normalised
            state of 1; the early-stop cost of the time state follows the target-set corner.
        timing: "stance_swing": peak times normalised to the reference stance/swing split
            (app.session.observe); "cycle": plain fractions of the cycle, as in the paper.
        algorithm: "pice" (the product's) or "lspi" (unconstrained LSTD-Q, a baseline).
        random_policy: phases whose initial Q is random (app.session.learners.random_h) in
            place of the spec's zero initial policy.
        generated_patients: a sim plant may name a generated cohort patient
            gen<seed>_<index> (sim.population); the HTTP API never may.
    """

    name: str = "product"
    action_scaling: Literal["range", "paper"] = "range"
    safety_reset: Literal["phase", "all"] = "phase"
    duration_scale_frac: float = PAPER_DURATION_SCALE_FRAC
    timing: Literal["stance_swing", "cycle"] = "stance_swing"
    algorithm: Literal["pice", "lspi"] = "pice"
    random_policy: tuple[str, ...] = ()
    generated_patients: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "random_policy", tuple(self.random_policy))
        checks = [
            ("action_scaling", self.action_scaling in ("range", "paper"), "range or paper"),
            ("safety_reset", self.safety_reset in ("phase", "all"), "phase or all"),
            ("duration_scale_frac", 0.0 < self.duration_scale_frac <= 1.0, "a value in (0, 1]"),
            ("timing", self.timing in ("stance_swing", "cycle"), "stance_swing or cycle"),
            ("algorithm", self.algorithm in ("pice", "lspi"), "pice or lspi"),
            ("random_policy", set(self.random_policy) <= set(PHASES), ", ".join(PHASES)),
        ]
        for name, ok, fix in checks:
            if not ok:
                raise InvalidInputError(
                    f"tuning variant {self.name!r}: {name}={getattr(self, name)!r}",
                    field=name,
                    fix=f"use {fix}",
                )

    def to_json(self) -> dict[str, Any]:
        """JSON-safe dict (stored with the engine snapshot, read back by from_json)."""
        d = asdict(self)
        d["random_policy"] = list(self.random_policy)
        return d

    @classmethod
    def from_json(cls, data: dict[str, Any] | None) -> TuningVariant:
        """The variant of a stored snapshot; PRODUCT for one stored without."""
        return PRODUCT if data is None else cls(**data)


PRODUCT = TuningVariant()
"""What every clinical session runs."""
