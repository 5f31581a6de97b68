"""Plasticity diagnostics of a network, computed inside the jitted update on a batch of its activations.

* :func:`dormant_share` -- ReDo's dormant units (Sokar et al. 2023): unit ``i`` of a layer is dormant when
  ``E|h_i| / mean_k E|h_k| <= tau`` (``tau = 0.025``), the expectation over the batch;
* :func:`saturated_share` -- for tanh-like units (the GRU state): the share of units with ``|h| > 0.99`` on
  average over the batch;
* :func:`srank` -- effective rank (Kumar et al. 2021): the fewest singular values of the feature matrix
  ``[B, F]`` holding ``1 - delta`` of their sum (``delta = 0.01``); meaningful when ``B >= F``;
* :func:`parameter_diagnostics` -- the norm of each parameter group, of its change over an update, and the
  gradient norm;
* :func:`feed_forward_diagnostics`, :func:`critic_dormant` -- the same for the replay baselines' feed-forward
  networks (:func:`replay_columns`).

Every function takes activations ``h [..., F]`` (any leading batch axes, flattened) and optional weights
``w [...]`` of the entries that count (padding and illegal options weigh 0), and returns a scalar, so they
can be vmapped over seeds and scanned over updates.

Example:
    >>> h = jnp.array([[1.0, 0.0, 2.0], [3.0, 0.0, 2.0]])   # unit 1 never fires
    >>> float(dormant_share(h))
    0.3333333432674408
"""
from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import optax

from wta_jax.agents.networks import GROUPS, param_groups

DORMANT_TAU = 0.025
SATURATION = 0.99
SRANK_DELTA = 0.01


def _flat(h: chex.Array, w: chex.Array | None) -> tuple[chex.Array, chex.Array]:
    """``h [..., F] -> [M, F]`` and weights ``[M]`` (ones when none are given)."""
    f = h.shape[-1]
    hw = h.reshape(-1, f)
    ww = jnp.ones(hw.shape[:1], h.dtype) if w is None else jnp.broadcast_to(w, h.shape[:-1]).reshape(-1)
    return hw, ww.astype(h.dtype)


def mean_abs(h: chex.Array, w: chex.Array | None = None) -> chex.Array:
    """``E|h_i|`` per unit, ``[F]``: the weighted mean over every leading axis."""
    hw, ww = _flat(h, w)
    return (jnp.abs(hw) * ww[:, None]).sum(0) / jnp.maximum(ww.sum(), 1e-8)


def dormant_units(h: chex.Array, w: chex.Array | None = None, tau: float = DORMANT_TAU) -> chex.Array:
    """``[F]`` bool: the layer's units whose normalised activity ``E|h_i| / mean_k E|h_k|`` is at most ``tau``
    (a layer that is silent everywhere is all dormant)."""
    a = mean_abs(h, w)
    return a / jnp.maximum(a.mean(), 1e-12) <= tau


def dormant_share(h: chex.Array, w: chex.Array | None = None, tau: float = DORMANT_TAU) -> chex.Array:
    """The share of the layer's units that are dormant (:func:`dormant_units`)."""
    return jnp.mean(dormant_units(h, w, tau))


def saturated_share(h: chex.Array, w: chex.Array | None = None, level: float = SATURATION) -> chex.Array:
    """The share of units whose ``|h|``, averaged over the batch, exceeds ``level`` (tanh-like units)."""
    return jnp.mean(mean_abs(h, w) > level)


def srank(h: chex.Array, w: chex.Array | None = None, delta: float = SRANK_DELTA) -> chex.Array:
    """Effective rank of the features ``[M, F]`` (rows with weight 0 are left out): the smallest ``k`` with
    ``sum_{i<=k} sigma_i >= (1 - delta) sum_i sigma_i``, singular values in decreasing order."""
    hw, ww = _flat(h, w)
    s = jnp.linalg.svd(hw * (ww[:, None] > 0), compute_uv=False)  # decreasing
    total = jnp.maximum(s.sum(), 1e-12)
    return jnp.sum(jnp.cumsum(s) / total < 1.0 - delta) + 1


# The layers of the option encoder and its heads that are diagnosed, as (metrics name, path in the
# ``intermediates`` collection, weights of the entries that count: a function of the observation or None).
def _later_mask(obs):
    return obs.later[..., 0] > 0  # [..., N, K]: a unit still to come that can reach that target


def _target_mask(obs):
    return obs.targets[..., -2] > 0  # [..., K]: real targets


def _option_mask(obs):
    k, l = obs.options.shape[-3], obs.options.shape[-2]
    return obs.action_mask[..., 1:].reshape(obs.action_mask.shape[:-1] + (k, l))


LAYERS = (("unit", ("encoder", "unit_act"), None), ("later", ("encoder", "later_act"), _later_mask),
          ("target", ("encoder", "target_act"), _target_mask), ("summary", ("encoder", "summary_act"), None),
          ("context", ("encoder", "context_act"), None), ("scorer", ("policy", "scorer_act"), _option_mask),
          ("reserve", ("policy", "reserve_scorer", "hidden0_act"), None),
          ("value", ("value", "hidden0_act"), None))
COLUMNS = (tuple(f"dormant_{name}" for name, _, _ in LAYERS)
           + ("saturated_gru", "srank_context", "srank_summary")
           + tuple(f"norm_{g}" for g in GROUPS) + tuple(f"change_{g}" for g in GROUPS) + ("grad_norm",))


def sown(tree, path):
    """The value sown at ``path`` of an ``intermediates`` collection."""
    for p in path:
        tree = tree[p]
    return tree[0]  # sow keeps a tuple of the values sown


def dormant_layers(intermediates: dict, obs, tau: float = DORMANT_TAU) -> dict[str, chex.Array]:
    """Per layer of :data:`LAYERS`, ``[H]`` bool: its dormant units (:func:`dormant_units`) over the batch of
    ``intermediates`` (one forward pass on ``obs``, any batch shape), padding and illegal options left out."""
    return {name: dormant_units(sown(intermediates, path), None if mask is None else mask(obs), tau)
            for name, path, mask in LAYERS}


def layer_diagnostics(intermediates: dict, obs, recurrent: bool) -> dict:
    """Dormant shares of :data:`LAYERS`, the GRU's saturated share (0 for a feed-forward network) and the
    effective ranks of the context (the features the heads read) and the step summary, from the
    ``intermediates`` of one forward pass on ``obs``."""
    out = {f"dormant_{name}": jnp.mean(units) for name, units in dormant_layers(intermediates, obs).items()}
    ctx = sown(intermediates, ("encoder", "context_act"))
    out["saturated_gru"] = saturated_share(ctx) if recurrent else jnp.zeros(())
    out["srank_context"] = srank(ctx).astype(jnp.float32)
    out["srank_summary"] = srank(sown(intermediates, ("encoder", "summary_act"))).astype(jnp.float32)
    return out


def norms(before: dict, after: dict, grad_norm: chex.Array) -> dict:
    """``norm_<name>`` of each named parameter tree after the update, ``change_<name>`` of its change over the
    update, and ``grad_norm`` (``before``, ``after``: ``{name: tree}`` with the same names)."""
    out = {f"norm_{g}": optax.tree.norm(t) for g, t in after.items()}
    out.update({f"change_{g}": optax.tree.norm(jax.tree_util.tree_map(lambda a, b: a - b, after[g], before[g]))
                for g in after})
    out["grad_norm"] = grad_norm
    return out


def parameter_diagnostics(before, after, grad_norm: chex.Array) -> dict:
    """Norms of each parameter group after the update, of its change over the update, and the mean gradient
    norm of its gradient steps (``before``, ``after``: the network's parameters, groups under ``params``)."""
    return norms(param_groups(before), param_groups(after), grad_norm)


# The replay baselines' networks are feed-forward: the encoder's layers and, in the actor of SAC and CrossQ,
# the policy's (Rainbow's Q network has no policy module, the critics neither). Their critics are summarised
# by one share: the mean of the dormant shares of their encoder's layers and context.
ACTOR_LAYERS = tuple(layer for layer in LAYERS if layer[0] != "value")
Q_LAYERS = tuple(layer for layer in LAYERS if layer[1][0] == "encoder")
CRITIC_LAYERS = tuple(layer for layer in Q_LAYERS if layer[0] != "context") + (("context", ("context_act",), None),)


def not_computed(columns: tuple[str, ...]) -> dict[str, chex.Array]:
    """NaN for every column: the diagnostics of an update run with ``diagnostics=False``."""
    return {c: jnp.full((), jnp.nan) for c in columns}


def replay_columns(groups: tuple[str, ...], layers=ACTOR_LAYERS, critic: bool = True) -> tuple[str, ...]:
    """The diagnostics columns of a replay baseline: :func:`feed_forward_diagnostics`' of its acting network's
    ``layers``, ``dormant_critic`` (``critic``), and :func:`norms`' of its parameter ``groups``."""
    return (tuple(f"dormant_{name}" for name, _, _ in layers) + (("dormant_critic",) if critic else ())
            + ("srank_context", "srank_summary") + tuple(f"norm_{g}" for g in groups)
            + tuple(f"change_{g}" for g in groups) + ("grad_norm",))


def feed_forward_diagnostics(intermediates: dict, obs, layers=ACTOR_LAYERS) -> dict:
    """Dormant shares of ``layers`` and the effective ranks of the context and the step summary, from the
    ``intermediates`` of one forward pass of a feed-forward network on ``obs``."""
    out = {f"dormant_{name}": jnp.mean(dormant_units(sown(intermediates, path), None if mask is None else mask(obs)))
           for name, path, mask in layers}
    out["srank_context"] = srank(sown(intermediates, ("encoder", "context_act"))).astype(jnp.float32)
    out["srank_summary"] = srank(sown(intermediates, ("encoder", "summary_act"))).astype(jnp.float32)
    return out


def critic_dormant(intermediates: dict, obs) -> chex.Array:
    """The mean of the dormant shares of a critic's :data:`CRITIC_LAYERS` (:class:`~wta_jax.agents.networks.OptionQ`)
    from the ``intermediates`` of one forward pass on ``obs``."""
    return jnp.mean(jnp.stack([jnp.mean(dormant_units(sown(intermediates, path), None if mask is None else mask(obs)))
                               for _, path, mask in CRITIC_LAYERS]))
