"""NPE: neuron-specific plasticity enhancement (the paper's Algorithm 2), shrink-and-perturb per group.

After every update, for each parameter group ``g`` (encoder, policy head, value head)::

    theta_g = (1 - beta_g) * theta_g + beta_g * theta_fresh_g

where ``theta_fresh`` is a new draw from the network's own initialisers with a fresh key. ``beta_g = 0`` is the
identity and ``beta_g = 1`` a fresh initialisation of that group. The optimiser state is left as it is.

Example:
    >>> new = npe(params, fresh_init(key), {"encoder": 1e-3, "policy": 1e-3, "value": 1e-3})  # doctest: +SKIP
"""
from __future__ import annotations

from typing import Mapping

import jax


def npe(params, fresh, betas: Mapping[str, float], scale: float | jax.Array = 1.0):
    """Blend each group of ``params`` towards ``fresh`` (same tree structure) by its ``beta`` times ``scale``
    (a traced scale lets one program vmap over NPE strengths; ``scale = 0`` is the identity, exactly)."""
    inner = dict(params["params"])
    for group, beta in betas.items():
        if isinstance(beta, (int, float)) and beta == 0.0:  # a traced beta (wta sweep) always blends
            continue
        b = beta * scale
        inner[group] = jax.tree_util.tree_map(lambda p, f: (1.0 - b) * p + b * f, inner[group],
                                              fresh["params"][group])
    return {**params, "params": inner}
