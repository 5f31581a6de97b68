"""Soft actor-critic for discrete actions (Christodoulou 2019), as one jitted scan over updates.

One update:

1. one episode in each of ``num_envs`` environments, actions drawn from the masked categorical policy;
2. its transitions into a uniform replay buffer;
3. ``grad_steps`` gradient steps (after ``learning_starts`` environment steps), each on a minibatch:

   * critics: twin ``Q_1, Q_2`` regress on the expected soft target over the next state's legal actions,
     ``y = r + g (1 - terminal) sum_a' pi(a'|s') [min_i Qbar_i(s', a') - alpha log pi(a'|s')]``, with
     ``Qbar`` the Polyak-averaged target critics (``n_step > 1``: ``r`` the rewards of ``n`` steps, cut at
     the episode's end, ``g = gamma^n`` and ``s'`` the state ``n`` steps on; the entropy of the states between
     is left out, as in Rainbow's n-step returns);
   * policy: ``sum_a pi(a|s) [alpha log pi(a|s) - min_i Q_i(s, a)]`` over legal actions (``actor_loss
     "reverse-kl"``, SAC's), or the cross-entropy of the critics' Boltzmann policy ``softmax(Q / alpha)``
     (``"forward-kl"``; see :func:`boltzmann_cross_entropy` for why);
   * temperature: ``alpha (H(pi(.|s)) - Hbar(s))``, the target entropy of a state being a share of the log of
     its number of legal actions, ``Hbar(s) = target_entropy * log |A(s)|`` (a state with one legal action
     has target 0, which any policy meets; a fixed share of ``log |A|`` would ask for entropy where there is
     no choice);
   * the entropy ``H`` (``entropy``): of the flattened action (``"flat"``, Christodoulou's), or of the choice
     alone (``"branch"``): reserve or which target, ``P(t) = sum_l pi(t, l)``, the path left to the critics.
     The flat entropy of a target with ``L`` near-equal paths is up to ``log L`` more than the reserve's
     (one action), so its soft value pays ``alpha log L`` more for sending a unit than for keeping it;
     the branch entropy, and its target ``share * log(legal choices)``, do not. Measured, that bias is not
     what keeps these policies short of reserves (docs/design.md): flat is the default;
   * targets: ``Qbar <- (1 - tau) Qbar + tau Q``.

The critics read the option encoder and predict the final cost per action, ``Q = J_now - f(s, a)`` (see
:mod:`wta_jax.agents.rainbow` for why). Feed-forward, like the paper's baselines. The exported policy is the
actor; greedy decoding takes its most likely legal action, ``--samples`` draws from it.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import chex
import jax
import jax.numpy as jnp
import optax
from flax import struct

from wta_jax.agents.diagnostics import critic_dormant, feed_forward_diagnostics, norms, not_computed, replay_columns
from wta_jax.agents.networks import OptionQ
from wta_jax.agents.replay import (buffer_size, episode_metrics, example_transition, first_observation, gate, gather,
                                   make_buffer, masked_entropy, masked_log_softmax, observe, probe_observations,
                                   strong)
from wta_jax.env import EnvData
from wta_jax.params import Params
from wta_jax.agents.base import ALGO_HELP
from wta_jax.agents.registry import ALGOS
from wta_jax.agents.replay import ReplayConfig
from wta_jax.config import _f


@dataclasses.dataclass(frozen=True)
class SoftConfig(ReplayConfig):
    """What discrete SAC and CrossQ share: the actor, the twin critics and the temperature."""

    critic_hidden: int = _f(64, "width of the critics", low=1)
    init_alpha: float = _f(0.01, "initial temperature", above=0)
    target_entropy: float = _f(0.3, "target entropy of a state, as a share of log(number of legal actions)", low=0)
    entropy: str = _f("flat", "the entropy regularised: of the flattened action ('flat') or of the choice alone, "
                              "reserve or which target ('branch'; target: share of log(legal choices))",
                      ["flat", "branch"])
    n_step: int = _f(1, "n of the critics' n-step soft targets (rewards of n steps, cut at episode ends, then the "
                        "soft value of the state n steps on; the entropy of the states between is left out)", low=1)
    actor_q: str = _f("min", "what the policy step reads of the twin critics: their minimum (SAC's) or their mean",
                      ["min", "mean"])
    actor_loss: str = _f("forward-kl", "the policy step: SAC's reverse KL to the critics' Boltzmann policy "
                                       "softmax(Q / alpha) ('reverse-kl'; its gradient vanishes on actions the "
                                       "actor has ruled out) or the forward KL, the cross-entropy of that policy "
                                       "('forward-kl')", ["reverse-kl", "forward-kl"])
    explore: float = _f(0.0, "share of the rollout's actions drawn as a uniformly random legal choice (reserve or "
                             "a target, then one of its legal paths) instead of from the policy; the critics' "
                             "targets stay the policy's")

    def __post_init__(self):
        super().__post_init__()
        if not 0.0 <= self.explore < 1.0:
            raise ValueError(f"explore must be in [0, 1), not {self.explore}")
        if self.actor_loss not in ("reverse-kl", "forward-kl"):
            raise ValueError(f"unknown actor_loss {self.actor_loss!r}; choose reverse-kl or forward-kl")

    def network(self):
        from wta_jax.agents.networks import Actor

        return Actor(hidden=self.hidden)


@dataclasses.dataclass(frozen=True)
class SACConfig(SoftConfig):
    """Discrete SAC."""

    algo: str = _f("sac", ALGO_HELP, list(ALGOS))
    updates: int = _f(1000, "updates (each: one episode per environment, then grad_steps gradient steps)", low=1)
    tau: float = _f(0.005, "Polyak step of the target critics")

    ALGOS = ("sac",)

    def __post_init__(self):
        super().__post_init__()
        if not 0.0 < self.tau <= 1.0:  # 0 would freeze the targets at their initial weights
            raise ValueError(f"tau must be in (0, 1], not {self.tau}")


CONFIG = SACConfig

# Plasticity diagnostics of the actor (its layers as GSPPO's, no value head), the critics' dormant share, and
# the norms of the actor's groups and of the twin critics (wta_jax.agents.diagnostics), every update.
DIAGNOSTICS = replay_columns(("encoder", "policy", "critic"))
METRICS = ("critic_loss", "actor_loss", "alpha", "entropy", "target_entropy", "q_mean", "buffer_items") + DIAGNOSTICS
CURVES = ("mean_final_J", "feasible_share", "alpha", "entropy")


# --------------------------------------------------------------------------------------------- losses
ENTROPIES = ("flat", "branch")


def choice_mask(mask: chex.Array, num_paths: int) -> chex.Array:
    """``[B, 1 + K]``: which choices are legal, the reserve and each target with a legal path
    (``mask [B, 1 + K L]``)."""
    lead = mask.shape[:-1]
    return jnp.concatenate([mask[..., :1], mask[..., 1:].reshape(*lead, -1, num_paths).any(-1)], -1)


def branch_log_probs(logp: chex.Array, mask: chex.Array, num_paths: int) -> tuple[chex.Array, chex.Array]:
    """The policy's marginal over the choice, reserve or target ``t`` (``P(t) = sum_l pi(t, l)``):
    ``(log P [B, 1 + K], legal [B, 1 + K])``, ``log P`` 0 where the choice has no legal action.
    ``logp, mask [B, 1 + K L]``.

    Example:
        >>> logp = jnp.log(jnp.array([[0.5, 0.25, 0.25, 1e-9, 1e-9]]))  # reserve, target 0 by 2 paths, target 1
        >>> mask = jnp.array([[True, True, True, False, False]])
        >>> lp, legal = branch_log_probs(logp, mask, 2)
        >>> jnp.exp(lp).round(3).tolist(), legal.tolist()
        ([[0.5, 0.5, 1.0]], [[True, True, False]])
    """
    lead = logp.shape[:-1]
    opt = jnp.where(mask[..., 1:], logp[..., 1:], -1e30).reshape(*lead, -1, num_paths)  # finite: safe gradients
    legal = choice_mask(mask, num_paths)
    lp = jnp.concatenate([logp[..., :1], jax.nn.logsumexp(opt, -1)], -1)
    return jnp.where(legal, lp, 0.0), legal


def policy_entropy(logp: chex.Array, mask: chex.Array, num_paths: int, kind: str = "flat") -> chex.Array:
    """``H(pi(.|s)) [B]`` of the flattened action (``"flat"``) or of the choice alone (``"branch"``)."""
    if kind == "flat":
        return masked_entropy(logp, mask)
    if kind != "branch":
        raise ValueError(f"unknown entropy {kind!r}; choose one of {', '.join(ENTROPIES)}")
    return masked_entropy(*branch_log_probs(logp, mask, num_paths))


def soft_value(q_next: chex.Array, logp_next: chex.Array, mask: chex.Array, alpha: chex.Array,
               entropy: chex.Array | None = None) -> chex.Array:
    """``V(s') = sum_a pi(a|s') Q(s', a) + alpha H(pi(.|s'))`` over legal actions, ``[B]``.
    ``q_next [B, A]`` (the twins' minimum), ``logp_next [B, A]`` (0 where illegal), ``entropy [B]``
    (default: the flat one, which makes it ``sum_a pi [Q - alpha log pi]``)."""
    entropy = masked_entropy(logp_next, mask) if entropy is None else entropy
    return jnp.sum(jnp.where(mask, jnp.exp(logp_next) * q_next, 0.0), -1) + alpha * entropy


def twin_q(q: chex.Array, how: str = "min") -> chex.Array:
    """What the policy reads of the twin critics ``q [2, B, A]``: their minimum (SAC's clipped double Q) or their
    mean (``actor_q="mean"``: the minimum is the more pessimistic where the twins disagree, which is where
    an action is rarely taken; measured, it did not change how many units the policies keep in reserve,
    docs/design.md)."""
    if how not in ("min", "mean"):
        raise ValueError(f"unknown twin reduction {how!r}; choose min or mean")
    return q.min(0) if how == "min" else q.mean(0)


def soft_target(reward, discount, terminal, v_next) -> chex.Array:
    return reward + discount * (1.0 - terminal.astype(jnp.float32)) * v_next


def actor_loss(logp: chex.Array, q: chex.Array, mask: chex.Array, alpha: chex.Array,
               entropy: chex.Array | None = None) -> chex.Array:
    """``mean_s [-sum_a pi(a|s) Q(s, a) - alpha H(pi(.|s))]`` over legal actions (``q`` held fixed;
    ``entropy [B]`` a function of ``logp``, default the flat one: ``sum_a pi [alpha log pi - Q]``)."""
    q = jax.lax.stop_gradient(q)
    entropy = masked_entropy(logp, mask) if entropy is None else entropy
    return jnp.mean(-jnp.sum(jnp.where(mask, jnp.exp(logp) * q, 0.0), -1) - alpha * entropy)


def boltzmann_cross_entropy(logp: chex.Array, q: chex.Array, mask: chex.Array, alpha: chex.Array) -> chex.Array:
    """``mean_s [-sum_a p*(a|s) log pi(a|s)]``, ``p* = softmax(Q / alpha)`` over legal actions (held fixed): the
    forward KL from the critics' Boltzmann policy to the actor, up to a constant (``actor_loss="forward-kl"``).

    SAC's actor loss (:func:`actor_loss`) is the *reverse* KL ``KL(pi || p*)``: its gradient in the logit of
    action ``a`` is ``pi(a) (log pi(a) - log p*(a) - KL)``, which vanishes with ``pi(a)`` -- an action the
    actor has all but ruled out stays ruled out whatever the critics learn of it: in a short run SAC's critics
    rated keeping the zh in reserve best at the first step of most validation scenarios while the actor all
    but ruled it out (docs/design.md). The forward
    KL's gradient is ``pi(a) - p*(a)``: it pulls up every action the critics rate, however unlikely it is.

    Example:
        >>> logp = jnp.log(jnp.array([[1e-9, 0.5, 0.5]]))  # the reserve all but ruled out, the critics prefer it
        >>> q = jnp.array([[1.0, 0.0, 0.0]])
        >>> mask = jnp.ones((1, 3), bool)
        >>> g = jax.grad(lambda lp: boltzmann_cross_entropy(jax.nn.log_softmax(lp), q, mask, 0.1))(logp)
        >>> bool(g[0, 0] < -0.99)  # pi - p* on the reserve: about -1
        True
    """
    target = jax.nn.softmax(jnp.where(mask, jax.lax.stop_gradient(q) / alpha, -jnp.inf), -1)
    return -jnp.mean(jnp.sum(jnp.where(mask, target * logp, 0.0), -1))


def policy_and_temperature(cfg, actor, tx_actor, tx_alpha, r, obs, q_now: chex.Array, alpha: chex.Array):
    """One step of the policy and of the temperature against fixed critic values ``q_now [B, A]``.

    Returns ``(params, actor_opt, log_alpha, alpha_opt)`` after the step and ``(actor loss, entropy [B],
    target entropy [B], the actor's gradient norm)``. ``r`` holds ``params``, ``actor_opt``, ``log_alpha``,
    ``alpha_opt``."""
    mask, num_paths = obs.action_mask, obs.options.shape[-2]

    def policy_loss(params):
        logp = masked_log_softmax(actor.apply(params, obs, method=actor.logits), mask)
        entropy = policy_entropy(logp, mask, num_paths, cfg.entropy)
        if cfg.actor_loss == "forward-kl":
            return boltzmann_cross_entropy(logp, q_now, mask, alpha), entropy
        return actor_loss(logp, q_now, mask, alpha, entropy), entropy

    (a_loss, entropy), a_grads = jax.value_and_grad(policy_loss, has_aux=True)(r.params)
    a_upd, actor_opt = tx_actor.update(a_grads, r.actor_opt, r.params)
    entropy = jax.lax.stop_gradient(entropy)
    h_bar = target_entropy(mask, cfg.target_entropy, num_paths, cfg.entropy)
    al_upd, alpha_opt = tx_alpha.update(jax.grad(temperature_loss)(r.log_alpha, entropy, h_bar), r.alpha_opt,
                                        r.log_alpha)
    new = (optax.apply_updates(r.params, a_upd), actor_opt, optax.apply_updates(r.log_alpha, al_upd), alpha_opt)
    return new, (a_loss, entropy, h_bar, optax.tree.norm(a_grads))


LOSS_METRICS = METRICS[:METRICS.index("buffer_items")]


def soft_metrics(update, steps_per_update: int, stats, aux, buffer_state, diagnostics: dict) -> dict:
    """An update's metrics row: the episodes' columns, then :data:`METRICS`: from the gradient steps' ``aux``
    (critic loss, actor loss, alpha, entropy, target entropy, mean Q; each ``[grad_steps]``), the buffer's
    size and the ``diagnostics`` (:func:`soft_diagnostics`)."""
    metrics = episode_metrics(update, steps_per_update, stats)
    chex.assert_equal(len(aux), len(LOSS_METRICS))
    metrics.update(dict(zip(LOSS_METRICS, (x.mean() for x in aux))))
    metrics["buffer_items"] = buffer_size(buffer_state).astype(jnp.float32)
    metrics.update(diagnostics)
    return metrics


def soft_diagnostics(actor, before, after, critic_before, critic_after, critic_intermediates: dict, obs,
                     grad_norm: chex.Array) -> dict:
    """:data:`DIAGNOSTICS` of one update: the actor's layers on ``obs`` (after the update), the critic's dormant
    share from ``critic_intermediates`` (one forward pass of one twin on ``obs``), and the norms of the actor's
    groups and of the critics' parameters ``critic_before``, ``critic_after`` (``grad_norm``: the actor's)."""
    _, inter = actor.apply(after, obs, method=actor.logits, mutable=["intermediates"])
    out = feed_forward_diagnostics(inter["intermediates"], obs)
    out["dormant_critic"] = critic_dormant(critic_intermediates, obs)

    def groups(params, critic):
        return {"encoder": params["params"]["encoder"], "policy": params["params"]["policy"], "critic": critic}

    out.update(norms(groups(before, critic_before), groups(after, critic_after), grad_norm))
    return out


def target_entropy(mask: chex.Array, share: float, num_paths: int = 1, kind: str = "flat") -> chex.Array:
    """``Hbar(s) = share * log(number of legal actions)`` (``"branch"``: of legal choices, reserve or a target
    with a legal path), ``[B]``."""
    if kind == "branch":
        mask = choice_mask(mask, num_paths)
    return share * jnp.log(jnp.maximum(mask.sum(-1), 1).astype(jnp.float32))


def next_soft_value(cfg, q_next: chex.Array, logp_next: chex.Array, obs_next, alpha: chex.Array) -> chex.Array:
    """:func:`soft_value` of the next observations with the config's entropy."""
    mask = obs_next.action_mask
    return soft_value(q_next, logp_next, mask, alpha,
                      policy_entropy(logp_next, mask, obs_next.options.shape[-2], cfg.entropy))


def temperature_loss(log_alpha: chex.Array, entropy: chex.Array, target: chex.Array) -> chex.Array:
    """``alpha * mean(H - Hbar)``: ``alpha`` falls while the policy's entropy is above its target."""
    return jnp.exp(log_alpha) * jnp.mean(jax.lax.stop_gradient(entropy - target))


# --------------------------------------------------------------------------------------------- the program
def init_soft(cfg, actor, critic, key: chex.PRNGKey, env):
    """``(key, actor params, twin critics [2, ...], log temperature)`` of a new soft actor-critic."""
    key, k_a, k_c = jax.random.split(key, 3)
    one = first_observation(env)
    params = actor.init(k_a, one, method=actor.logits)
    critics = jax.vmap(lambda k: critic.init(k, one))(jax.random.split(k_c, 2))
    return key, params, critics, jnp.log(jnp.asarray(cfg.init_alpha, jnp.float32))



def uniform_choice_logits(mask: chex.Array, num_paths: int) -> chex.Array:
    """``[B, 1 + K L]`` logits of uniform exploration over the *choice*: reserve or a target with a legal path,
    each with probability ``1 / (legal choices)``, then a legal path of the target uniformly (``mask
    [B, 1 + K L]``). Uniform over the flat actions would keep the reserve one time in ``1 + K L``.

    Example:
        >>> mask = jnp.array([[True, True, True, True, False]])  # reserve, target 0 by 2 paths, target 1 by 1
        >>> [round(float(p), 3) for p in jnp.exp(uniform_choice_logits(mask, 2))[0]]
        [0.333, 0.167, 0.167, 0.333, 0.0]
    """
    lead = mask.shape[:-1]
    legal = choice_mask(mask, num_paths)
    n_choices = jnp.maximum(legal.sum(-1, keepdims=True), 1).astype(jnp.float32)
    per_target = mask[..., 1:].reshape(*lead, -1, num_paths).sum(-1, keepdims=True)
    per_action = jnp.concatenate([jnp.ones((*lead, 1)), jnp.broadcast_to(
        per_target, (*lead, per_target.shape[-2], num_paths)).reshape(*lead, -1)], -1)
    return jnp.where(mask, -jnp.log(n_choices) - jnp.log(jnp.maximum(per_action, 1.0)), -jnp.inf)


def make_act(actor, params, explore: float = 0.0):
    """``act(key, obs [E]) -> action [E]`` drawn from the masked categorical policy; with ``explore > 0``,
    each action is instead, with that probability, a uniformly random legal choice
    (:func:`uniform_choice_logits`). The targets are off-policy either way: exploration only changes what the
    buffer holds."""
    def act(key, obs):
        logits = actor.apply(params, obs, method=actor.logits)
        if explore == 0.0:  # static: the default program is the one without exploration
            return jax.random.categorical(key, logits)
        k_pi, k_mix, k_u = jax.random.split(key, 3)
        explored = jax.random.categorical(k_u, uniform_choice_logits(obs.action_mask, obs.options.shape[-2]))
        on_policy = jax.random.categorical(k_pi, logits)
        return jnp.where(jax.random.bernoulli(k_mix, explore, on_policy.shape), explored, on_policy)

    return act



@struct.dataclass
class RunnerState:
    params: Any  # the actor (exported)
    critic: Any  # twin critics, leading axis 2
    critic_target: Any
    log_alpha: chex.Array
    actor_opt: Any
    critic_opt: Any
    alpha_opt: Any
    buffer: Any
    key: chex.PRNGKey
    update: chex.Array


def make_parts(cfg, params_model: Params):
    actor = cfg.network()
    critic = OptionQ(hidden=cfg.critic_hidden)
    tx_actor = optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(cfg.lr))
    tx_critic = optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(cfg.lr))
    tx_alpha = optax.adam(cfg.lr)
    buffer = make_buffer(cfg.buffer_size, cfg.batch_size, prioritised=False)

    def init(key, data: EnvData) -> RunnerState:
        env = cfg.policy_env(params_model, data)
        key, params, critics, log_alpha = init_soft(cfg, actor, critic, key, env)
        return RunnerState(params=params, critic=critics, critic_target=critics, log_alpha=log_alpha,
                           actor_opt=tx_actor.init(params), critic_opt=tx_critic.init(critics),
                           alpha_opt=tx_alpha.init(log_alpha), buffer=strong(buffer.init(example_transition(env.N))),
                           key=key, update=jnp.zeros((), jnp.int32))

    def q_values(critics, obs):
        return jax.vmap(lambda c: critic.apply(c, obs))(critics)  # [2, B, A]

    def update(runner: RunnerState, data: EnvData):
        env = cfg.policy_env(params_model, data)
        key, k_idx, k_roll, k_learn = jax.random.split(runner.key, 4)

        act = make_act(actor, runner.params, cfg.explore)

        buf, stats, learn = gather(cfg, env, act, k_idx, k_roll, buffer, runner.buffer, runner.update,
                                   cfg.n_step)

        def grad_step(carry, k):
            r = carry
            batch = buffer.sample(r.buffer, k).experience
            obs, obs_next = observe(env, batch.state), observe(env, batch.next_state)
            alpha = jnp.exp(r.log_alpha)
            logp_next = masked_log_softmax(actor.apply(r.params, obs_next, method=actor.logits),
                                           obs_next.action_mask)
            q_next = q_values(r.critic_target, obs_next).min(0)
            y = jax.lax.stop_gradient(soft_target(batch.reward, batch.discount, batch.terminal,
                                                  next_soft_value(cfg, q_next, logp_next, obs_next, alpha)))

            def critic_loss(critics):
                q = q_values(critics, obs)  # [2, B, A]
                q_a = jnp.take_along_axis(q, batch.action[None, :, None], 2)[..., 0]
                return 0.5 * jnp.mean((q_a - y[None]) ** 2), q_a.mean()

            (c_loss, q_mean), c_grads = jax.value_and_grad(critic_loss, has_aux=True)(r.critic)
            c_upd, critic_opt = tx_critic.update(c_grads, r.critic_opt, r.critic)
            critics = optax.apply_updates(r.critic, c_upd)
            q_now = twin_q(q_values(critics, obs), cfg.actor_q)
            (params, actor_opt, log_alpha, alpha_opt), (a_loss, entropy, h_bar, a_norm) = policy_and_temperature(
                cfg, actor, tx_actor, tx_alpha, r, obs, q_now, alpha)
            tgt = optax.incremental_update(critics, r.critic_target, cfg.tau)
            new = r.replace(params=params, critic=critics, critic_target=tgt, log_alpha=log_alpha,
                            actor_opt=actor_opt, critic_opt=critic_opt, alpha_opt=alpha_opt)
            return gate(learn, new, r), ((c_loss, a_loss, alpha, entropy.mean(), h_bar.mean(), q_mean), a_norm)

        r, (aux, a_norm) = jax.lax.scan(grad_step, runner.replace(buffer=buf),
                                        jax.random.split(k_learn, cfg.grad_steps))
        r = r.replace(key=key, update=runner.update + 1)
        diagnostics = not_computed(DIAGNOSTICS)
        if cfg.diagnostics:
            obs_p = probe_observations(env, buffer, r.buffer, jax.random.fold_in(k_learn, cfg.grad_steps))
            _, inter = critic.apply(jax.tree_util.tree_map(lambda x: x[0], r.critic), obs_p,
                                    mutable=["intermediates"])
            diagnostics = soft_diagnostics(actor, runner.params, r.params, runner.critic, r.critic,
                                           inter["intermediates"], obs_p, a_norm.mean())
        return r, soft_metrics(r.update, cfg.num_envs * env.N, stats, aux, r.buffer, diagnostics)

    return init, update
