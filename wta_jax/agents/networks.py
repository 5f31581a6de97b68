"""The networks: option encoder, GRU memory (the paper's EHR), shared option scorer, GSPPO's actor-critic, and
the feed-forward actor and option critic the soft actor-critics share (with batch renormalisation for CrossQ).

One network serves every family: it scores each option (target, path) from that option's features, its
target's group state and the recurrent context, plus one reserve logit, so it does not depend on ``N``, ``K``
or ``L``. Parameters live in three groups, the ones NPE treats separately:

* ``encoder`` -- embeddings of the unit, the units still to come (pooled per target), the targets and the
  options, the step summary and the GRU (EHR);
* ``policy`` -- the option scorer and the reserve scorer;
* ``value`` -- the critic.

Shapes: one step of a batch ``B`` of environments: ``unit [B, U]``, ``targets [B, K, T]``,
``options [B, K, L, O]``, ``later [B, N, K, F]``, ``reserve [B, R]``, ``action_mask [B, 1 + K L]``; the carry
``h [B, H]``.

Example:
    >>> net = ActorCritic(hidden=64, recurrent=True)
    >>> h0 = net.initial_carry(batch=8)                          # doctest: +SKIP
    >>> params = net.init(key, h0, obs, resets)                  # doctest: +SKIP
    >>> h1, logits, value = net.apply(params, h0, obs, resets)   # doctest: +SKIP
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp

from wta_jax.env import Observation
from wta_jax.agents.init import orthogonal

GROUPS = ("encoder", "policy", "value")
NEG_INF = -1e9


@functools.partial(jax.custom_vjp, nondiff_argnums=(2,))
def masked_max(x: chex.Array, mask: chex.Array, axes: tuple[int, ...]) -> chex.Array:
    """``x``'s maximum over ``axes`` among the entries where ``mask`` (broadcast against ``x``), ``-inf`` where
    none is. Its gradient is JAX's own (shared equally among tied entries), computed in one pass over ``x``
    instead of JAX's several: on a CPU the pooling over options is bound by memory traffic. (A custom VJP:
    reverse mode only; ``jax.jvp`` through the network is not supported.)"""
    return jnp.where(mask, x, -jnp.inf).max(axis=axes)


def _masked_max_fwd(x, mask, axes):
    top = masked_max(x, mask, axes)
    return top, (x, mask, top)


def _masked_max_bwd(axes, res, g):
    x, mask, top = res
    hit = mask & (x == jnp.expand_dims(top, axes))
    share = g / jnp.maximum(hit.sum(axis=axes), 1)
    return jnp.where(hit, jnp.expand_dims(share, axes), 0.0), None


masked_max.defvjp(_masked_max_fwd, _masked_max_bwd)


class Dense(nn.Dense):
    """``flax.linen.Dense`` applied to its input flattened to rows ``[R, F]`` (``R`` the product of the leading
    axes), the output reshaped back: the same numbers. On a CPU the kernel's gradient of a product over several
    leading axes (``[B, K, L, F]``: a contraction over three axes) runs several times slower than over one.
    Named ``Dense`` so that its parameters keep flax's names (``Dense_0``, ...)."""

    @nn.compact
    def __call__(self, x):
        lead = x.shape[:-1]
        y = super().__call__(x.reshape((-1, x.shape[-1])))
        return y.reshape(lead + y.shape[-1:])


class MLP(nn.Module):
    """Dense layers, ReLU between them (after a layer normalisation where ``layer_norm``), the last linear."""

    features: tuple[int, ...]
    final_scale: float = 1.0
    layer_norm: bool = False

    @nn.compact
    def __call__(self, x):
        for i, f in enumerate(self.features):
            last = i == len(self.features) - 1
            scale = self.final_scale if last else jnp.sqrt(2.0)
            x = Dense(f, kernel_init=orthogonal(scale), bias_init=nn.initializers.zeros)(x)
            if not last:
                x = nn.relu(nn.LayerNorm(name=f"LayerNorm_{i}")(x) if self.layer_norm else x)
                self.sow("intermediates", f"hidden{i}_act", x)  # plasticity diagnostics (a no-op unless collected)
        return x


class Embedding(NamedTuple):
    """What the network computes from one observation before the memory: ``[..., H]`` embeddings of the unit,
    the targets ``[..., K, H]``, the options ``[..., K, L, H]`` (linear) and the step summary ``x [..., H]``."""

    unit: chex.Array
    targets: chex.Array
    options: chex.Array
    x: chex.Array


class Encoder(nn.Module):
    """Embeddings (:meth:`embed`, any leading batch shape) and the EHR memory (:meth:`memory`, one step).
    ``layer_norm``: a layer normalisation before each ReLU (not inside the GRU)."""

    hidden: int
    recurrent: bool
    layer_norm: bool = False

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
        if self.layer_norm:
            self.unit_norm, self.later_norm, self.target_norm, self.summary_norm, self.context_norm = (
                nn.LayerNorm() for _ in range(5))

    def _relu(self, name: str, x: chex.Array) -> chex.Array:
        return nn.relu(getattr(self, f"{name}_norm")(x) if self.layer_norm else x)

    def embed(self, obs: Observation) -> Embedding:
        unit = self._relu("unit", self.unit(obs.unit))  # [..., H]
        self.sow("intermediates", "unit_act", unit)
        # The units still to come, a set per target: masked mean and max over units of a shared embedding.
        pre = self.later(obs.later)  # [..., N, K, H]
        lmask = obs.later[..., :1] > 0  # [..., N, K, 1]
        lat = jnp.where(lmask, self._relu("later", pre), 0.0)
        self.sow("intermediates", "later_act", lat)
        lat_mean = lat.sum(-3) / jnp.maximum(lmask.sum(-3), 1)
        # the max of the embeddings (>= 0; 0 stands for "none"); without a normalisation, the ReLU of the max
        lat_max = lat.max(-3) if self.layer_norm else nn.relu(masked_max(pre, lmask, (-3,)))
        tgt = self._relu("target", self.target(jnp.concatenate([obs.targets, lat_mean, lat_max], -1)))  # [..., K, H]
        self.sow("intermediates", "target_act", tgt)
        opt = self.option(obs.options)  # [..., K, L, H], linear: the scorer adds to it
        tmask = obs.targets[..., -2:-1]  # [..., K, 1] target mask feature
        tgt_pool = (tgt * tmask).sum(-2) / jnp.maximum(tmask.sum(-2), 1.0)
        omask = obs.action_mask[..., 1:].reshape(opt.shape[:-1])[..., None]
        opt_pool = nn.relu(masked_max(opt, omask, (-3, -2)))  # the max of relu(opt): the ReLU of the max
        opt_pool = jnp.where(omask.any(axis=(-3, -2)), opt_pool, 0.0)
        x = self._relu("summary", self.summary(jnp.concatenate([unit, tgt_pool, opt_pool, obs.reserve], -1)))
        self.sow("intermediates", "summary_act", x)
        return Embedding(unit=unit, targets=tgt, options=opt, x=x)

    def memory(self, h: chex.Array, x: chex.Array, reset: chex.Array) -> tuple[chex.Array, chex.Array]:
        """One step of the EHR: ``(h [B, H], x [B, H], reset [B]) -> (h', context [B, H])``."""
        if not self.recurrent:
            ctx = self._relu("context", self.ehr_free(x))
            self.sow("intermediates", "context_act", ctx)
            return h, ctx
        h = jnp.where(reset[..., None], jnp.zeros_like(h), h)  # EHR state reset at episode start
        h, ctx = self.ehr(h, x)
        self.sow("intermediates", "context_act", ctx)  # the GRU state
        return h, ctx


class ActorCritic(nn.Module):
    """Encoder, policy head and critic. :meth:`__call__` is one step; a sequence is :meth:`embed` over all its
    steps at once, :meth:`memory` scanned over time, then :meth:`head` over all steps at once (the loss does
    this: only the GRU is sequential)."""

    hidden: int = 64
    recurrent: bool = True
    layer_norm: bool = False  # before every ReLU (the plasticity study's condition)

    def setup(self):
        self.encoder = Encoder(self.hidden, self.recurrent, self.layer_norm)
        self.policy = Policy(self.hidden, self.layer_norm)
        self.value = MLP((self.hidden, 1), final_scale=1.0, layer_norm=self.layer_norm)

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
        logits = option_logits(self.policy, emb, ctx, obs)
        # The return to go is J_now - J_final: the critic predicts the final cost.
        final_J = self.value(jnp.concatenate([ctx, emb.unit], -1))[..., 0]
        return logits, obs.J_now - final_J


def sequence_pass(net: "ActorCritic", params, h0: chex.Array, obs: Observation, reset: chex.Array,
                  time_major: bool = True) -> tuple[chex.Array, chex.Array]:
    """``(logits [T, B, 1 + K L], value [T, B])`` of ``net`` along sequences ``obs [T, B, ...]`` from the carries
    ``h0 [B, H]``, ``reset [T, B]`` marking episode starts: embeddings and heads of all steps at once, only the
    EHR scanned over time (:func:`gru_sequence`) -- the same as applying the network one step at a time
    (tested). With ``time_major`` off every ``[T, B]`` above is ``[B, T]`` (sequences stored one after another;
    only the ``[B, T, H]`` step summaries are transposed for the scan)."""
    emb = net.apply(params, obs, method=net.embed)
    if not net.recurrent:  # no memory: the context of every step at once
        _, ctx = net.apply(params, h0, emb.x, reset, method=net.memory)
    else:
        x = emb.x if time_major else jnp.swapaxes(emb.x, 0, 1)
        r = reset if time_major else jnp.swapaxes(reset, 0, 1)
        ctx = gru_sequence(params["params"]["encoder"]["ehr"], h0, x, r)
        ctx = ctx if time_major else jnp.swapaxes(ctx, 0, 1)
    return net.apply(params, emb, ctx, obs, method=net.head)


def gru_sequence(gru: dict, h0: chex.Array, x: chex.Array, reset: chex.Array) -> chex.Array:
    """The EHR's states ``[T, B..., H]`` along inputs ``x [T, B..., H]`` from ``h0 [B..., H]``, the state zeroed
    where ``reset [T, B...]``: flax's ``GRUCell`` (parameters ``gru``: ``ir iz in hr hz hn``) step by step, with the
    input projections of all steps done before the scan in one matrix product and the three recurrent ones
    fused into one, so that each step is one small product and a few elementwise operations."""
    H = h0.shape[-1]
    w_x = jnp.concatenate([gru[g]["kernel"] for g in ("ir", "iz", "in")], -1)  # [H, 3H]
    b_x = jnp.concatenate([gru[g]["bias"] for g in ("ir", "iz", "in")], -1)
    w_h = jnp.concatenate([gru[g]["kernel"] for g in ("hr", "hz", "hn")], -1)
    b_h = jnp.concatenate([jnp.zeros((2 * H,), w_h.dtype), gru["hn"]["bias"]])
    xs = (x.reshape(-1, H) @ w_x + b_x).reshape(x.shape[:-1] + (3 * H,))  # [T, B, 3H], one 2-D product

    def step(h, inp):
        x_t, start = inp
        h = jnp.where(start[..., None], 0.0, h)
        hh = h @ w_h + b_h
        r = jax.nn.sigmoid(x_t[..., :H] + hh[..., :H])
        z = jax.nn.sigmoid(x_t[..., H:2 * H] + hh[..., H:2 * H])
        n = jnp.tanh(x_t[..., 2 * H:] + r * hh[..., 2 * H:])
        h = (1.0 - z) * n + z * h
        return h, h

    return jax.lax.scan(step, h0, (xs, reset))[1]


class Policy(nn.Module):
    """The shared option scorer and the reserve scorer.

    The scorer's hidden layer acts on ``[option embedding, its target, context]``; it is computed as the sum of
    the (linear) option embedding and two dense maps (the same function as one dense map on the
    concatenation), so the target and context parts are computed once per target and once per step instead of
    once per option -- on a CPU the per-option matrix products dominate the cost of an update.
    """

    hidden: int
    layer_norm: bool = False

    @nn.compact
    def __call__(self, unit, tgt, opt, ctx, reserve):
        H = self.hidden
        dense = lambda name, bias=False: Dense(H, use_bias=bias, name=name,  # noqa: E731
                                               kernel_init=orthogonal(jnp.sqrt(2.0)))
        x = opt + dense("target_in", True)(tgt)[..., None, :] + dense("context_in")(ctx)[..., None, None, :]
        hidden = nn.relu(nn.LayerNorm(name="scorer_norm")(x) if self.layer_norm else x)
        self.sow("intermediates", "scorer_act", hidden)
        score = Dense(1, kernel_init=orthogonal(0.01), name="option_out")(hidden)[..., 0]
        res = MLP((H, 1), final_scale=0.01, layer_norm=self.layer_norm, name="reserve_scorer")(
            jnp.concatenate([unit, ctx, reserve], -1))[..., 0]
        return score, res  # [..., K, L], [...]


def option_logits(policy: "Policy", emb: Embedding, ctx: chex.Array, obs: Observation) -> chex.Array:
    """Masked logits ``[..., 1 + K L]`` (reserve first) of the shared option scorer."""
    k, l = emb.options.shape[-3], emb.options.shape[-2]
    option_logit, reserve_logit = policy(emb.unit, emb.targets, emb.options, ctx, obs.reserve)
    logits = jnp.concatenate([reserve_logit[..., None],
                              option_logit.reshape(option_logit.shape[:-2] + (k * l,))], axis=-1)
    return jnp.where(obs.action_mask, logits, NEG_INF)


def feed_forward_context(encoder: Encoder, emb: Embedding) -> chex.Array:
    """The memory-free context ``[..., H]`` of a feed-forward encoder, any leading shape."""
    return encoder.memory(jnp.zeros(emb.x.shape), emb.x, jnp.zeros(emb.x.shape[:-1], bool))[1]


class Actor(nn.Module):
    """A feed-forward policy (SAC's and CrossQ's actor): the option encoder and GSPPO's option scorer, no
    critic. :meth:`__call__` has the decoding signature ``(h, obs, reset) -> (h, logits, value)`` (value 0)."""

    hidden: int = 32

    def setup(self):
        self.encoder = Encoder(self.hidden, recurrent=False)
        self.policy = Policy(self.hidden)

    def initial_carry(self, batch: int) -> chex.Array:
        return jnp.zeros((batch, self.hidden))

    def logits(self, obs: Observation) -> chex.Array:
        """Masked logits ``[..., 1 + K L]``."""
        emb = self.encoder.embed(obs)
        return option_logits(self.policy, emb, feed_forward_context(self.encoder, emb), obs)

    def __call__(self, h: chex.Array, obs: Observation, reset: chex.Array):
        logits = self.logits(obs)
        return h, logits, jnp.zeros(logits.shape[:-1])


class BatchRenorm(nn.Module):
    """Batch renormalisation (Ioffe 2017) over every axis but the last, with an optional mask of the entries
    that count (``mask [...]``, the shape of ``x`` less its last axis).

    Training mode normalises by the batch's statistics, corrected towards the running ones by
    ``r = clip(sigma_B / sigma, 1/r_max, r_max)`` and ``d = clip((mu_B - mu) / sigma, -d_max, d_max)`` (both
    held fixed in the gradient), and updates the running statistics with ``momentum``; for its first
    ``warmup`` training calls ``r = 1, d = 0`` (plain batch normalisation). Inference mode uses the running
    statistics. Statistics live in the ``batch_stats`` collection."""

    momentum: float = 0.99
    r_max: float = 3.0
    d_max: float = 5.0
    warmup: int = 0
    eps: float = 1e-3

    @nn.compact
    def __call__(self, x: chex.Array, mask: chex.Array | None = None, train: bool = False) -> chex.Array:
        f = x.shape[-1]
        mean = self.variable("batch_stats", "mean", lambda: jnp.zeros((f,), jnp.float32))
        var = self.variable("batch_stats", "var", lambda: jnp.ones((f,), jnp.float32))
        steps = self.variable("batch_stats", "steps", lambda: jnp.zeros((), jnp.int32))
        scale = self.param("scale", nn.initializers.ones, (f,))
        bias = self.param("bias", nn.initializers.zeros, (f,))
        if not train:
            return (x - mean.value) / jnp.sqrt(var.value + self.eps) * scale + bias
        w = jnp.ones(x.shape[:-1], x.dtype) if mask is None else mask.astype(x.dtype)
        w = jnp.broadcast_to(w, x.shape[:-1])[..., None]
        axes = tuple(range(x.ndim - 1))
        n = jnp.maximum(w.sum(axes), 1.0)
        mu = jnp.sum(w * x, axes) / n
        sigma2 = jnp.sum(w * (x - mu) ** 2, axes) / n
        std_b, std_r = jnp.sqrt(sigma2 + self.eps), jnp.sqrt(var.value + self.eps)
        warm = steps.value < self.warmup
        r = jax.lax.stop_gradient(jnp.where(warm, 1.0, jnp.clip(std_b / std_r, 1.0 / self.r_max, self.r_max)))
        d = jax.lax.stop_gradient(jnp.where(warm, 0.0, jnp.clip((mu - mean.value) / std_r, -self.d_max,
                                                                  self.d_max)))
        if not self.is_initializing():
            m = self.momentum
            mean.value = m * mean.value + (1 - m) * jax.lax.stop_gradient(mu)
            var.value = m * var.value + (1 - m) * jax.lax.stop_gradient(sigma2)
            steps.value = steps.value + 1
        return ((x - mu) / std_b * r + d) * scale + bias


class OptionQ(nn.Module):
    """A critic over the options (SAC's and CrossQ's): ``obs -> Q [..., 1 + K L]``, predicting the final cost
    per action, ``Q = J_now - f(s, a)`` (unmasked; callers mask). ``norm``: :class:`BatchRenorm` before each
    hidden activation of the head (CrossQ), statistics over the legal options for the option layer."""

    hidden: int = 64
    norm: str = "none"  # "shared", "separate" or "none"
    brn_warmup: int = 0
    brn_momentum: float = 0.99

    @nn.compact
    def __call__(self, obs: Observation, train: bool = False, weights: chex.Array | None = None,
                 state_weights: chex.Array | None = None) -> chex.Array:
        """``weights [..., 1 + K L]``: each action's weight in the option layer's statistics (default: the
        legal actions, 1 each); ``state_weights [...]``: each state's weight in every layer's statistics
        (default 1; 0 leaves a state out of them, as CrossQ's terminal next states)."""
        H = self.hidden
        rows = jnp.ones(obs.J_now.shape) if state_weights is None else state_weights
        dense = lambda name, bias=True: nn.Dense(H, use_bias=bias, name=name,  # noqa: E731
                                                 kernel_init=orthogonal(jnp.sqrt(2.0)))

        def act(x, name, mask=None):
            if self.norm in ("shared", "separate"):
                x = BatchRenorm(momentum=self.brn_momentum, warmup=self.brn_warmup, name=name)(x, mask, train)
            return nn.relu(x)

        emb = Encoder(H, recurrent=False, name="encoder").embed(obs)
        ctx = act(dense("context")(emb.x), "context_norm", rows)
        self.sow("intermediates", "context_act", ctx)  # plasticity diagnostics (a no-op unless collected)
        k, l = emb.options.shape[-3], emb.options.shape[-2]
        x = emb.options + dense("target_in")(emb.targets)[..., None, :] + dense("context_in", False)(ctx)[
            ..., None, None, :]
        x = x.reshape(x.shape[:-3] + (k * l, H))  # [..., K L, H]
        res = dense("reserve_in")(jnp.concatenate([emb.unit, ctx, obs.reserve], -1))  # [..., H]
        if self.norm == "shared":
            # The reserve is one more option of the hidden layer: one set of statistics (over the legal
            # actions of the batch) and one output layer, so Q(reserve) and Q(option) stay on one scale.
            both = jnp.concatenate([res[..., None, :], x], -2)  # [..., 1 + K L, H]
            w = obs.action_mask if weights is None else jnp.where(obs.action_mask, weights, 0.0)
            w = w * rows[..., None]
            return obs.J_now[..., None] - nn.Dense(1, name="option_out")(act(both, "option_norm", w))[..., 0]
        option_rows = obs.action_mask[..., 1:] * rows[..., None]
        f_opt = nn.Dense(1, name="option_out")(act(x, "option_norm", option_rows))[..., 0]
        f_res = nn.Dense(1, name="reserve_out")(act(res, "reserve_norm", rows))[..., 0]
        f = jnp.concatenate([f_res[..., None], f_opt], -1)
        return obs.J_now[..., None] - f


def param_groups(params) -> dict:
    """The three NPE groups of a parameter tree (``params["params"][group]``)."""
    return {g: params["params"][g] for g in GROUPS}


def count_params(params) -> int:
    return sum(x.size for x in jax.tree_util.tree_leaves(params))
