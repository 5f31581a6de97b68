"""CrossQ (Bhatt et al. 2024) adapted to discrete actions, as one jitted scan over updates.

CrossQ is SAC without target networks: the critics carry batch renormalisation, and the current and next
observations pass through them **in one joint batch**, so the normalisation statistics are those of both
distributions and the bootstrap ``Q(s', .)`` is computed by the same (training-mode) network as ``Q(s, a)``,
then held fixed (``stop_gradient``). One update is :mod:`wta_jax.agents.sac`'s with these changes:

* critics: :class:`~wta_jax.agents.networks.OptionQ` with :class:`~wta_jax.agents.networks.BatchRenorm`
  before each hidden activation of the head (``critic_norm``); no target critics, no Polyak step;
* the policy and the temperature are updated every ``policy_delay`` critic steps (default 1, not the
  authors' 3: a short run has few critic steps, and the delay left its actor a third of them; the measured
  effect is in docs/design.md), reading the critics normalised by the
  minibatch's own statistics (``actor_stats``; the authors read them in inference mode);
* Adam with ``beta1 = adam_b1`` (0.5, the authors' choice) for every network;
* batch renormalisation behaves as batch normalisation for its first ``brn_warmup`` share of the run's
  critic steps (the authors use 100k steps, more than a whole short run has), then renormalises with
  ``r_max = 3``, ``d_max = 5``.

What the discrete adaptation changed (nobody publishes one): the soft target is SAC-discrete's expectation
over the next state's legal actions instead of one sampled next action; the target entropy is SAC-discrete's
per-state ``target_entropy * log |A(s)|``; and the normalised layers are those of the option-scoring head.
CrossQ normalises over ``(s, a)`` rows; a critic that scores every action at once has no such rows, so here
the hidden layer of the head holds one row per legal action of each state of the joint batch -- every
``(target, path)`` option **and the reserve** (``critic_norm="shared"``: one set of statistics, one output
layer) -- and the context layer one row per state. Normalising the reserve in a layer of its own
(``"separate"``, the first design) let ``Q(reserve)`` and ``Q(option)`` drift apart, and the policy
collapsed to all-reserve plans.

**Terminal next states are left out of the statistics** (``norm_terminal=False``). An episode here ends after
its last unit, and the "next state" of the last step is the finished plan: no decision is taken there, its
``Q`` is never bootstrapped from (``1 - terminal`` is 0) and so no loss anchors it, yet counted in the joint
batch it is one state in ``N`` of the next states' statistics. Counted, every normalised design diverged
after a hundred-odd updates; left out, the same critic trains as smoothly as one without normalisation
(docs/design.md gives the runs). In the authors' tasks
a terminal observation is a real state of the system, one the critic also meets as a current state.

An ablation, not CrossQ: ``target_tau > 0`` bootstraps from Polyak-averaged copies of the critics' weights
(SAC's ``Qbar <- (1 - tau) Qbar + tau Q``), passed through the same joint batch with the same statistics, so
that the one thing changed is whether the bootstrap moves with every critic step (``target_tau = 1`` is CrossQ
itself). It asks whether the missing target network lets one minibatch shock the critics.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import chex
import jax
import jax.numpy as jnp
import optax
from flax import struct

from wta_jax.agents.diagnostics import not_computed
from wta_jax.agents.networks import OptionQ
from wta_jax.agents.replay import (example_transition, gate, gather, make_buffer, masked_log_softmax, observe,
                                   probe_observations, strong)
from wta_jax.agents.sac import (init_soft, make_act, next_soft_value, policy_and_temperature, soft_diagnostics,
                                soft_metrics, soft_target, twin_q)
from wta_jax.agents.sac import DIAGNOSTICS as SAC_DIAGNOSTICS, METRICS as SAC_METRICS
from wta_jax.env import EnvData, Observation
from wta_jax.params import Params
from wta_jax.agents.base import ALGO_HELP
from wta_jax.agents.registry import ALGOS
from wta_jax.agents.sac import SoftConfig
from wta_jax.config import _f


@dataclasses.dataclass(frozen=True)
class CrossQConfig(SoftConfig):
    """CrossQ adapted to discrete actions."""

    algo: str = _f("crossq", ALGO_HELP, list(ALGOS))
    updates: int = _f(800, "updates (each: one episode per environment, then grad_steps gradient steps)", low=1)
    adam_b1: float = _f(0.5, "Adam beta1 of every network (the authors' 0.5)")
    policy_delay: int = _f(1, "critic steps per policy and temperature step (the authors' 3 leaves a short run's "
                              "actor few steps)", low=1)
    brn_warmup: float = _f(0.1, "share of the run's critic steps during which batch renormalisation is plain "
                                "batch normalisation", low=0)
    brn_momentum: float = _f(0.99, "momentum of the running statistics", low=0)
    critic_norm: str = _f("shared", "batch renormalisation in the critics: 'shared' (the reserve is one more option "
                                    "of the normalised hidden layer, one output layer), 'separate' (the reserve "
                                    "and option layers normalised apart) or 'none' (SAC without target networks, "
                                    "an ablation)", ["shared", "separate", "none"])
    norm_weights: bool = _f(False, "statistics of the normalised option layer over the actions of the loss, (s, a) "
                                   "and (s', a' ~ pi), as CrossQ's (s, a) batches, instead of over every legal "
                                   "action")
    norm_terminal: bool = _f(False, "terminal next states count in the critics' normalisation statistics "
                                    "(off by default: their Q is never bootstrapped from, so nothing anchors it)")
    actor_stats: str = _f("batch", "statistics the policy step reads the critics with: 'batch' (the minibatch's "
                                   "own), 'joint' (the joint batch of current and next observations) or "
                                   "'running' (inference mode)", ["batch", "joint", "running"])
    target_tau: float = _f(0.0, "an ablation, not CrossQ: 0 bootstraps from the critics being trained (CrossQ's "
                                "way); above 0, from Polyak-averaged copies of them (this step), passed through "
                                "the same joint batch")

    ALGOS = ("crossq",)

    def __post_init__(self):
        super().__post_init__()
        if not 0.0 <= self.target_tau <= 1.0:
            raise ValueError(f"target_tau must be in [0, 1], not {self.target_tau}")


CONFIG = CrossQConfig

METRICS = SAC_METRICS  # its metrics.csv columns are SAC's (written by sac.soft_metrics)
DIAGNOSTICS = SAC_DIAGNOSTICS
CURVES = ("mean_final_J", "feasible_share", "alpha", "entropy")


@struct.dataclass
class RunnerState:
    params: Any  # the actor (exported)
    critic: Any  # twin critics' params and batch statistics, leading axis 2
    critic_target: Any  # Polyak-averaged copies of the critics' params (the target_tau ablation), else None
    log_alpha: chex.Array
    actor_opt: Any
    critic_opt: Any
    alpha_opt: Any
    buffer: Any
    key: chex.PRNGKey
    update: chex.Array


def joint(a: Observation, b: Observation) -> Observation:
    """The current and next observations as one batch ``[2B, ...]``."""
    return jax.tree_util.tree_map(lambda x, y: jnp.concatenate([x, y], 0), a, b)


def make_parts(cfg, params_model: Params):
    actor = cfg.network()
    warmup = int(cfg.brn_warmup * cfg.updates * cfg.grad_steps)
    critic = OptionQ(hidden=cfg.critic_hidden, norm=cfg.critic_norm, brn_warmup=warmup, brn_momentum=cfg.brn_momentum)
    adam = lambda: optax.adam(cfg.lr, b1=cfg.adam_b1)  # noqa: E731
    tx_actor = optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), adam())
    tx_critic = optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), adam())
    tx_alpha = adam()
    buffer = make_buffer(cfg.buffer_size, cfg.batch_size, prioritised=False)

    def init(key, data: EnvData) -> RunnerState:
        env = cfg.policy_env(params_model, data)
        key, params, critics, log_alpha = init_soft(cfg, actor, critic, key, env)
        critics = {"params": critics["params"], "batch_stats": critics.get("batch_stats", {})}
        target = critics["params"] if cfg.target_tau > 0 else None
        return RunnerState(params=params, critic=critics, critic_target=target, log_alpha=log_alpha,
                           actor_opt=tx_actor.init(params),
                           critic_opt=tx_critic.init(critics["params"]), alpha_opt=tx_alpha.init(log_alpha),
                           buffer=strong(buffer.init(example_transition(env.N))), key=key,
                           update=jnp.zeros((), jnp.int32))

    def q_train(params, stats, obs, weights=None, train=True, rows=None):
        """``Q [2, B, A]`` of the twins and their new batch statistics: training mode (the batch's statistics,
        the running ones updated) or inference mode (``train=False``: the running statistics, unchanged).
        ``rows [B]``: each state's weight in the statistics (default 1)."""
        def one(p, s):
            if cfg.critic_norm == "none" or not train:
                return critic.apply({"params": p, "batch_stats": s}, obs), {"batch_stats": s}
            return critic.apply({"params": p, "batch_stats": s}, obs, train=True, weights=weights,
                                state_weights=rows, mutable=["batch_stats"])

        q, new = jax.vmap(one)(params, stats)
        return q, new["batch_stats"]

    def update(runner: RunnerState, data: EnvData):
        env = cfg.policy_env(params_model, data)
        key, k_idx, k_roll, k_learn = jax.random.split(runner.key, 4)

        act = make_act(actor, runner.params, cfg.explore)

        buf, stats, learn = gather(cfg, env, act, k_idx, k_roll, buffer, runner.buffer, runner.update,
                                   cfg.n_step)
        b = cfg.batch_size

        def grad_step(r: RunnerState, xs):
            k, policy_step = xs
            batch = buffer.sample(r.buffer, k).experience
            obs, obs_next = observe(env, batch.state), observe(env, batch.next_state)
            alpha = jnp.exp(r.log_alpha)
            logp_next = masked_log_softmax(actor.apply(r.params, obs_next, method=actor.logits),
                                           obs_next.action_mask)
            both = joint(obs, obs_next)
            # A terminal next state is the plan's end, not a decision state: its Q is never used (nothing is
            # bootstrapped from it), and norm_terminal=False keeps it out of the statistics too.
            rows = jnp.concatenate([jnp.ones(b), jnp.where(cfg.norm_terminal, 1.0, 1.0 - batch.terminal)], 0)
            w_both = None
            if cfg.norm_weights:  # the statistics of (s, a) and (s', a' ~ pi), as in CrossQ
                w_both = jnp.concatenate([jax.nn.one_hot(batch.action, obs.action_mask.shape[-1]),
                                          jnp.exp(logp_next)], 0)
            q_lagged = None
            if cfg.target_tau > 0:  # the ablation: the same joint pass, with the Polyak-averaged weights
                q_lagged = q_train(r.critic_target, r.critic["batch_stats"], both, w_both, rows=rows)[0][:, b:]

            def critic_loss(params):
                q, new_stats = q_train(params, r.critic["batch_stats"], both, w_both, rows=rows)  # [2, 2B, A]
                q_now, q_next = q[:, :b], jax.lax.stop_gradient(q[:, b:] if q_lagged is None else q_lagged)
                v_next = next_soft_value(cfg, q_next.min(0), logp_next, obs_next, alpha)
                y = jax.lax.stop_gradient(soft_target(batch.reward, batch.discount, batch.terminal, v_next))
                q_a = jnp.take_along_axis(q_now, batch.action[None, :, None], 2)[..., 0]
                return 0.5 * jnp.mean((q_a - y[None]) ** 2), (new_stats, q_a.mean())

            (c_loss, (new_stats, q_mean)), c_grads = jax.value_and_grad(critic_loss, has_aux=True)(
                r.critic["params"])
            c_upd, critic_opt = tx_critic.update(c_grads, r.critic_opt, r.critic["params"])
            critics = {"params": optax.apply_updates(r.critic["params"], c_upd), "batch_stats": new_stats}
            target = None
            if cfg.target_tau > 0:
                target = optax.incremental_update(critics["params"], r.critic_target, cfg.target_tau)
            # The policy and temperature, every policy_delay critic steps, on the updated critics normalised by
            # this minibatch's statistics (the running ones are left as they are; see the module docstring).
            if cfg.actor_stats == "running":
                q_now = twin_q(q_train(critics["params"], critics["batch_stats"], obs, train=False)[0], cfg.actor_q)
            elif cfg.actor_stats == "joint":
                q_now = twin_q(q_train(critics["params"], critics["batch_stats"], both, w_both, rows=rows)[0][:, :b],
                               cfg.actor_q)
            else:
                w_now = None
                if cfg.norm_weights:
                    w_now = jax.nn.softmax(actor.apply(r.params, obs, method=actor.logits))
                q_now = twin_q(q_train(critics["params"], critics["batch_stats"], obs, w_now)[0], cfg.actor_q)
            stepped, (a_loss, entropy, h_bar, a_norm) = policy_and_temperature(cfg, actor, tx_actor, tx_alpha, r,
                                                                               obs, q_now, alpha)
            delayed = gate(policy_step, stepped,
                           (r.params, r.actor_opt, r.log_alpha, r.alpha_opt))
            params, actor_opt, log_alpha, alpha_opt = delayed
            new = r.replace(params=params, critic=critics, critic_target=target, critic_opt=critic_opt,
                            actor_opt=actor_opt, log_alpha=log_alpha, alpha_opt=alpha_opt)
            return gate(learn, new, r), ((c_loss, a_loss, alpha, entropy.mean(), h_bar.mean(), q_mean), a_norm)

        # The policy and temperature step on every policy_delay-th critic step, counted across updates.
        steps = runner.update * cfg.grad_steps + jnp.arange(cfg.grad_steps)
        policy_steps = steps % cfg.policy_delay == cfg.policy_delay - 1
        r, (aux, a_norm) = jax.lax.scan(grad_step, runner.replace(buffer=buf),
                                        (jax.random.split(k_learn, cfg.grad_steps), policy_steps))
        r = r.replace(key=key, update=runner.update + 1)
        # Diagnostics of one twin in inference mode (the running statistics), on a probe minibatch; the actor's
        # gradient norm over the steps that took a policy step.
        diagnostics = not_computed(DIAGNOSTICS)
        if cfg.diagnostics:
            obs_p = probe_observations(env, buffer, r.buffer, jax.random.fold_in(k_learn, cfg.grad_steps))
            twin0 = jax.tree_util.tree_map(lambda x: x[0], r.critic)
            _, inter = critic.apply(twin0, obs_p, mutable=["intermediates"])
            took = policy_steps.astype(jnp.float32)
            diagnostics = soft_diagnostics(actor, runner.params, r.params, runner.critic["params"],
                                           r.critic["params"], inter["intermediates"], obs_p,
                                           jnp.sum(a_norm * took) / jnp.maximum(took.sum(), 1.0))
        return r, soft_metrics(r.update, cfg.num_envs * env.N, stats, aux, r.buffer, diagnostics)

    return init, update
