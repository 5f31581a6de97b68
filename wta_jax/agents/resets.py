"""Interventions on a trained network's parameters for plasticity, applied once (at a task switch, say).

* :func:`shrink_perturb` -- Ash and Adams (2020): ``theta = shrink * theta + perturb * theta_fresh``;
* :func:`redo` -- ReDo (Sokar et al. 2023): the dormant units of each ReLU layer (as
  :func:`wta_jax.agents.diagnostics.dormant_share` counts them) get fresh incoming weights and biases.

NPE (:mod:`wta_jax.agents.npe`), the paper's per-update blend, is the third such piece. ``theta_fresh`` is
always a new draw from the network's own initialisers (``net.init`` with a new key), the same tree.

ReDo here re-draws the incoming weights only: ReDo also zeroes the outgoing weights, to leave the function
unchanged, which in this network means finding each layer's consumers inside concatenations. At a task switch
the function is about to change anyway; the outgoing weights are kept.

Example:
    >>> new = shrink_perturb(params, net.init(key, *inputs))                       # doctest: +SKIP
    >>> new, share = redo(params, fresh, inter["intermediates"], obs)              # doctest: +SKIP
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import traverse_util

from wta_jax.agents.diagnostics import DORMANT_TAU, dormant_layers

# Per diagnosed layer (wta_jax.agents.diagnostics.LAYERS), the modules whose outputs are its units: every
# parameter under them whose last axis is the layer's width is indexed by unit (kernels' columns, biases,
# layer-norm scales). Paths a network does not have (the GRU's ``ehr_free``, layer norms) are skipped; the GRU
# state is not re-drawn.
PRODUCERS = {
    "unit": (("encoder", "unit"), ("encoder", "unit_norm")),
    "later": (("encoder", "later"), ("encoder", "later_norm")),
    "target": (("encoder", "target"), ("encoder", "target_norm")),
    "summary": (("encoder", "summary"), ("encoder", "summary_norm")),
    "context": (("encoder", "ehr_free"), ("encoder", "context_norm")),
    "scorer": (("encoder", "option"), ("policy", "target_in"), ("policy", "context_in"), ("policy", "scorer_norm")),
    "reserve": (("policy", "reserve_scorer", "Dense_0"), ("policy", "reserve_scorer", "LayerNorm_0")),
    "value": (("value", "Dense_0"), ("value", "LayerNorm_0")),
}


def shrink_perturb(params, fresh, shrink: float = 0.4, perturb: float = 0.1):
    """``shrink * params + perturb * fresh``, leaf by leaf (Ash and Adams 2020's 0.4 and 0.1 by default)."""
    return jax.tree_util.tree_map(lambda p, f: shrink * p + perturb * f, params, fresh)


def redo(params, fresh, intermediates: dict, obs, tau: float = DORMANT_TAU, recurrent: bool = True):
    """``(params, share)``: ``params`` with each dormant unit's incoming parameters taken from ``fresh``, and the
    share of the diagnosed units that were re-drawn. ``recurrent``: the network's context is the GRU state,
    which is not re-drawn (its units are not counted)."""
    dormant = dormant_layers(intermediates, obs, tau)
    if recurrent:
        dormant.pop("context")
    flat, new = traverse_util.flatten_dict(params["params"]), traverse_util.flatten_dict(fresh["params"])
    for name, units in dormant.items():
        for prefix in PRODUCERS[name]:
            for key, value in flat.items():
                if key[:len(prefix)] == prefix and value.shape[-1] == units.shape[0]:
                    flat[key] = jnp.where(units, new[key], value)
    count = sum(u.size for u in dormant.values())
    share = sum(u.sum() for u in dormant.values()) / count
    return {**params, "params": traverse_util.unflatten_dict(flat)}, share
