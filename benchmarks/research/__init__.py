"""The research harness: the PICE paper's protocols and variants, apart from the product.

Run by `kneetune cohort` (server/cmd_cohort.py imports it by name when the command runs)
and by the benchmarks (`make bench`); the product image ships without it. It may import
every product layer; no product layer imports it (tests/test_layers.py).

Modules: cohort (the cohort runner: trials, pool/Ray executor, checkpoints, Table II /
Fig. 4b / Fig. 8 summaries, Markdown, plots, CLI; compare_starts), cohort_labels
(reachability labels in cohort reports), momentum_q (the momentum Q-learning baseline),
whole_cycle (the whole-cycle harmonic state), variants (the named tuning variants:
app.session.variant.TuningVariant presets).
"""
