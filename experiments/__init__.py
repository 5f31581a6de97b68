"""The experiments of wta-jax: the paper's tables and figures (:mod:`experiments.paper`), the project's own
studies (:mod:`experiments.studies`) and what they share (:mod:`experiments.common`).

Run one with ``python -m experiments NAME [ARGS]`` from the repository root (``python -m experiments`` lists
the names); results go to ``experiments/results/``.
"""
