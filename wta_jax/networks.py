"""The actor-critic: option encoder, GRU memory (the paper's EHR), shared option scorer, critic.

One network serves every family: it scores each option (target, path) from that option's features, its
target's group state and the recurrent context, plus one reserve logit, so it does not depend on ``N``, ``K``
or ``L``. Parameters live in three groups, the ones NPE treats separately:

* ``encoder`` -- embeddings of the unit, the targets and the options, the step summary and the GRU (EHR);
* ``policy`` -- the option scorer and the reserve scorer;
* ``value`` -- the critic.

Shapes: one step of a batch ``B`` of environments: ``unit [B, U]``, ``targets [B, K, T]``,
``options [B, K, L, O]``, ``reserve [B, R]``, ``action_mask [B, 1 + K L]``; the carry ``h [B, H]``.

Example:
    >>> net = ActorCritic(hidden=64, recurrent=True)
    >>> h0 = net.initial_carry(batch=8)                          # doctest: +SKIP
    >>> params = net.init(key, h0, obs, resets)                  # doctest: +SKIP
    >>> h1, logits, value = net.apply(params, h0, obs, resets)   # doctest: +SKIP
"""
from __future__ import annotations

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp

from wta_jax.env import Observation

GROUPS = ("encoder", "policy", "value")
NEG_INF = -1e9


class MLP(nn.Module):
    features: tuple[int, ...]
    final_scale: float = 1.0

    @nn.compact
    def __call__(self, x):
        for i, f in enumerate(self.features):
            last = i == len(self.features) - 1
            scale = self.final_scale if last else jnp.sqrt(2.0)
            x = nn.Dense(f, kernel_init=nn.initializers.orthogonal(scale), bias_init=nn.initializers.zeros)(x)
            if not last:
                x = nn.relu(x)
        return x


class Encoder(nn.Module):
    """Embeddings and the EHR memory. Returns the new carry, option and target embeddings, context."""

    hidden: int
    recurrent: bool

    @nn.compact
    def __call__(self, h: chex.Array, obs: Observation, reset: chex.Array):
        H = self.hidden
        unit = nn.relu(MLP((H,), name="unit")(obs.unit))  # [B, H]
        tgt = nn.relu(MLP((H,), name="target")(obs.targets))  # [B, K, H]
        opt = MLP((H,), name="option")(obs.options)  # [B, K, L, H], linear: the scorer adds to it
        opt_act = nn.relu(opt)
        tmask = obs.targets[..., -2:-1]  # [B, K, 1] target mask feature
        tgt_pool = (tgt * tmask).sum(-2) / jnp.maximum(tmask.sum(-2), 1.0)
        omask = obs.action_mask[:, 1:].reshape(opt.shape[:-1])[..., None]
        opt_pool = jnp.where(omask, opt_act, NEG_INF).max(axis=(-3, -2))
        opt_pool = jnp.where(omask.any(axis=(-3, -2)), opt_pool, 0.0)
        x = MLP((H,), name="summary")(jnp.concatenate([unit, tgt_pool, opt_pool, obs.reserve], -1))
        x = nn.relu(x)
        if self.recurrent:
            h = jnp.where(reset[:, None], jnp.zeros_like(h), h)  # EHR state reset at episode start
            h, ctx = nn.GRUCell(H, name="ehr")(h, x)
        else:
            ctx = MLP((H,), name="ehr_free")(x)
            ctx = nn.relu(ctx)
        return h, unit, tgt, opt, ctx


class ActorCritic(nn.Module):
    hidden: int = 64
    recurrent: bool = True

    def initial_carry(self, batch: int) -> chex.Array:
        return jnp.zeros((batch, self.hidden))

    @nn.compact
    def __call__(self, h: chex.Array, obs: Observation, reset: chex.Array):
        """One step: ``(h [B, H], obs, reset [B] bool) -> (h', logits [B, 1 + K L], value [B])``."""
        h, unit, tgt, opt, ctx = Encoder(self.hidden, self.recurrent, name="encoder")(h, obs, reset)
        k, l = opt.shape[-3], opt.shape[-2]
        policy = Policy(self.hidden, name="policy")
        option_logit, reserve_logit = policy(unit, tgt, opt, ctx, obs.reserve)
        logits = jnp.concatenate([reserve_logit[:, None], option_logit.reshape(-1, k * l)], axis=-1)
        logits = jnp.where(obs.action_mask, logits, NEG_INF)
        # The return to go is J_now - J_final: the critic predicts the final cost.
        final_J = MLP((self.hidden, 1), final_scale=1.0, name="value")(jnp.concatenate([ctx, unit], -1))[..., 0]
        return h, logits, obs.J_now - final_J


class Policy(nn.Module):
    """The shared option scorer and the reserve scorer.

    The scorer's hidden layer acts on ``[option embedding, its target, context]``; it is computed as the sum of
    the (linear) option embedding and two dense maps (the same function as one dense map on the
    concatenation), so the target and context parts are computed once per target and once per step instead of
    once per option -- on a CPU the per-option matrix products dominate the cost of an update.
    """

    hidden: int

    @nn.compact
    def __call__(self, unit, tgt, opt, ctx, reserve):
        H = self.hidden
        dense = lambda name, bias=False: nn.Dense(H, use_bias=bias, name=name,  # noqa: E731
                                                  kernel_init=nn.initializers.orthogonal(jnp.sqrt(2.0)))
        x = opt + dense("target_in", True)(tgt)[:, :, None, :] + dense("context_in")(ctx)[:, None, None, :]
        score = nn.Dense(1, kernel_init=nn.initializers.orthogonal(0.01), name="option_out")(nn.relu(x))[..., 0]
        res = MLP((H, 1), final_scale=0.01, name="reserve_scorer")(jnp.concatenate([unit, ctx, reserve], -1))[..., 0]
        return score, res  # [B, K, L], [B]


def param_groups(params) -> dict:
    """The three NPE groups of a parameter tree (``params["params"][group]``)."""
    return {g: params["params"][g] for g in GROUPS}


def count_params(params) -> int:
    return sum(x.size for x in jax.tree_util.tree_leaves(params))
