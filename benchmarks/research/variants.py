"""Named tuning variants of the research harness (as dm_control names `balance` and
`balance_sparse` instead of flags).

Each preset is an app.session.variant.TuningVariant that the cohort runner
(`kneetune cohort --variant NAME`) and the benchmarks hand to SessionManager.create; the
HTTP API never takes one. Every preset may walk generated cohort patients gen<seed>_<index>.
docs/research/tuning.md reports what each measured and why the product keeps "product".
"""

from __future__ import annotations

from dataclasses import replace

from app.session.variant import PRODUCT, TuningVariant
from plant.types import PHASES

_BASE = replace(PRODUCT, generated_patients=True)

VARIANTS: dict[str, TuningVariant] = {
    v.name: v
    for v in (
        _BASE,
        # the paper's fixed action steps (dK 0.05 Nm/deg, dtheta_e 0.5 deg, dC 0.0005 Nm s/deg)
        replace(_BASE, name="paper_scaling", action_scaling="paper"),
        # peak times as plain fractions of the whole cycle, as in the paper
        replace(_BASE, name="whole_cycle", timing="cycle"),
        # the paper's PICE as published: both of the above
        replace(_BASE, name="paper", action_scaling="paper", timing="cycle"),
        # a safety violation resets every phase, not only the violating one
        replace(_BASE, name="reset_all", safety_reset="all"),
        # a 3 % timing error costs as much as a 1.5 deg peak error (0.113 of the cycle = 1)
        replace(_BASE, name="timing_weighted", duration_scale_frac=0.113),
        # unconstrained LSTD-Q evaluations: the LSPI baseline
        replace(_BASE, name="lspi", algorithm="lspi"),
        # every phase starts from a random Q (app.session.learners.random_h)
        replace(_BASE, name="random_policy", random_policy=PHASES),
    )
}
"""The presets by name; "product" is what clinical sessions run."""
