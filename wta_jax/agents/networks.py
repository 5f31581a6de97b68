"""The actor-critic: option encoder, GRU memory (the paper's EHR), shared option scorer, critic.

One network serves every family: it scores each option (target, path) from that option's features, its
target's group state and the recurrent context, plus one reserve logit, so it does not depend on ``N``, ``K``
or ``L``. Parameters live in three groups, the ones NPE treats separately:

* ``encoder`` -- embeddings of the unit, the units still to come (pooled per target), the targets and the
  options, the step summary and the GRU (EHR);
* ``policy`` -- the option scorer and the reserve scorer;
* ``value`` -- the critic.

Shapes: one step of a batch ``B`` of environments: ``unit [B, U]``, ``targets [B, K, T]``,
``options [B, K, L, O]``, ``later [B, N, K, F]``, ``reserve [B, R]``, ``action_mask [B, 1 + K L]``; the carry ``h [B, H]``.

Example:
    >>> net = ActorCritic(hidden=64, recurrent=True)
    >>> h0 = net.initial_carry(batch=8)                          # doctest: +SKIP
    >>> params = net.init(key, h0, obs, resets)                  # doctest: +SKIP
    >>> h1, logits, value = net.apply(params, h0, obs, resets)   # doctest: +SKIP
"""
from __future__ import annotations

from typing import NamedTuple

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp

from wta_jax.env import Observation
from wta_jax.agents.init import orthogonal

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
            x = nn.Dense(f, kernel_init=orthogonal(scale), bias_init=nn.initializers.zeros)(x)
            if not last:
                x = nn.relu(x)
        return x


class Embedding(NamedTuple):
    """What the network computes from one observation before the memory: ``[..., H]`` embeddings of the unit,
    the targets ``[..., K, H]``, the options ``[..., K, L, H]`` (linear) and the step summary ``x [..., H]``."""

    unit: chex.Array
    targets: chex.Array
    options: chex.Array
    x: chex.Array


class Encoder(nn.Module):
    """Embeddings (:meth:`embed`, any leading batch shape) and the EHR memory (:meth:`memory`, one step)."""

    hidden: int
    recurrent: bool

    def setup(self):
        H = self.hidden
        self.unit = MLP((H,))
        self.later = MLP((H,))
        self.target = MLP((H,))
        self.option = MLP((H,))
        self.summary = MLP((H,))
        if self.recurrent:
            self.ehr = nn.GRUCell(H, recurrent_kernel_init=orthogonal())
        else:
            self.ehr_free = MLP((H,))

    def embed(self, obs: Observation) -> Embedding:
        unit = nn.relu(self.unit(obs.unit))  # [..., H]
        # The units still to come, a set per target: masked mean and max over units of a shared embedding.
        lat = nn.relu(self.later(obs.later))  # [..., N, K, H]
        lmask = obs.later[..., :1] > 0  # [..., N, K, 1]
        lat = jnp.where(lmask, lat, 0.0)
        lat_mean = lat.sum(-3) / jnp.maximum(lmask.sum(-3), 1)
        lat_max = lat.max(-3)  # embeddings are >= 0: 0 stands for "none"
        tgt = nn.relu(self.target(jnp.concatenate([obs.targets, lat_mean, lat_max], -1)))  # [..., K, H]
        opt = self.option(obs.options)  # [..., K, L, H], linear: the scorer adds to it
        tmask = obs.targets[..., -2:-1]  # [..., K, 1] target mask feature
        tgt_pool = (tgt * tmask).sum(-2) / jnp.maximum(tmask.sum(-2), 1.0)
        omask = obs.action_mask[..., 1:].reshape(opt.shape[:-1])[..., None]
        opt_pool = jnp.where(omask, nn.relu(opt), NEG_INF).max(axis=(-3, -2))
        opt_pool = jnp.where(omask.any(axis=(-3, -2)), opt_pool, 0.0)
        x = nn.relu(self.summary(jnp.concatenate([unit, tgt_pool, opt_pool, obs.reserve], -1)))
        return Embedding(unit=unit, targets=tgt, options=opt, x=x)

    def memory(self, h: chex.Array, x: chex.Array, reset: chex.Array) -> tuple[chex.Array, chex.Array]:
        """One step of the EHR: ``(h [B, H], x [B, H], reset [B]) -> (h', context [B, H])``."""
        if not self.recurrent:
            return h, nn.relu(self.ehr_free(x))
        h = jnp.where(reset[..., None], jnp.zeros_like(h), h)  # EHR state reset at episode start
        return self.ehr(h, x)


class ActorCritic(nn.Module):
    """Encoder, policy head and critic. :meth:`__call__` is one step; a sequence is :meth:`embed` over all its
    steps at once, :meth:`memory` scanned over time, then :meth:`head` over all steps at once (the loss does
    this: only the GRU is sequential)."""

    hidden: int = 64
    recurrent: bool = True

    def setup(self):
        self.encoder = Encoder(self.hidden, self.recurrent)
        self.policy = Policy(self.hidden)
        self.value = MLP((self.hidden, 1), final_scale=1.0)

    def initial_carry(self, batch: int) -> chex.Array:
        return jnp.zeros((batch, self.hidden))

    def __call__(self, h: chex.Array, obs: Observation, reset: chex.Array):
        """One step: ``(h [B, H], obs, reset [B] bool) -> (h', logits [B, 1 + K L], value [B])``."""
        emb = self.embed(obs)
        h, ctx = self.memory(h, emb.x, reset)
        logits, value = self.head(emb, ctx, obs)
        return h, logits, value

    def embed(self, obs: Observation) -> Embedding:
        return self.encoder.embed(obs)

    def memory(self, h, x, reset):
        return self.encoder.memory(h, x, reset)

    def head(self, emb: Embedding, ctx: chex.Array, obs: Observation) -> tuple[chex.Array, chex.Array]:
        """``(embedding, context [..., H], obs) -> (logits [..., 1 + K L], value [...])``, masked logits."""
        k, l = emb.options.shape[-3], emb.options.shape[-2]
        option_logit, reserve_logit = self.policy(emb.unit, emb.targets, emb.options, ctx, obs.reserve)
        logits = jnp.concatenate([reserve_logit[..., None],
                                  option_logit.reshape(option_logit.shape[:-2] + (k * l,))], axis=-1)
        logits = jnp.where(obs.action_mask, logits, NEG_INF)
        # The return to go is J_now - J_final: the critic predicts the final cost.
        final_J = self.value(jnp.concatenate([ctx, emb.unit], -1))[..., 0]
        return logits, obs.J_now - final_J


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
                                                  kernel_init=orthogonal(jnp.sqrt(2.0)))
        x = opt + dense("target_in", True)(tgt)[..., None, :] + dense("context_in")(ctx)[..., None, None, :]
        score = nn.Dense(1, kernel_init=orthogonal(0.01), name="option_out")(nn.relu(x))[..., 0]
        res = MLP((H, 1), final_scale=0.01, name="reserve_scorer")(jnp.concatenate([unit, ctx, reserve], -1))[..., 0]
        return score, res  # [..., K, L], [...]


def param_groups(params) -> dict:
    """The three NPE groups of a parameter tree (``params["params"][group]``)."""
    return {g: params["params"][g] for g in GROUPS}


def count_params(params) -> int:
    return sum(x.size for x in jax.tree_util.tree_leaves(params))
