"""The research harness: what the cohort runner and the benchmarks vary, outside the product.

variants: the named tuning variants (app.session.variant.TuningVariant presets).
"""
