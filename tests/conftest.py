"""Suite-wide test settings.

Hypothesis: no per-example deadline (timing is measured by benchmarks, never asserted; a cold
or loaded machine must not fail a property test), and in CI (CI=true) a derandomised search so
that a run is reproducible from the commit alone.
"""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("kneetune", deadline=None, print_blob=True)
settings.register_profile("ci", parent=settings.get_profile("kneetune"), derandomize=True)
settings.load_profile("ci" if os.environ.get("CI") else "kneetune")
