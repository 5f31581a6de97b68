"""GSPPO: the whole training as one jitted ``jax.lax.scan`` over updates (the paper's Algorithms 1-3).

One update (Algorithm 3):

1. learning rate and entropy bonus from their schedules (line 4);
2. a rollout of ``num_steps`` with the environment vmapped over ``num_envs``, auto-resetting, so episodes cross
   rollout boundaries; the EHR (GRU) state stored before each observation is consumed (Algorithm 1, line 4);
3. advantages by GAE, bootstrapped with the EHR's final state (Algorithm 1, line 7);
4. ``update_epochs`` of PPO-clip over minibatches of whole sequences of length ``seq_len``, re-running the
   GRU through each sequence from the state stored at its start (Algorithm 1, line 8; Algorithm 3, lines 12-17).
   Each minibatch's gradient is summed over slices of ``micro_batch`` sequences, and the rollout's forward
   pass runs as many rows a slice (:mod:`wta_jax.agents.microbatch`: the same numbers, in cache on a CPU).
   With ``imitation_coef > 0`` (not in the paper) every minibatch's loss also holds that weight times the
   cross-entropy of exact plans' actions, on one batch of plans per update replayed in the environment
   (:func:`wta_jax.agents.imitation.sample_expert`): cloning keeps the plans near the optimum, RL teaches
   what cloning does not, the cost of crossing the coverage boundary;
5. NPE: each parameter group shrunk towards a fresh initialisation (Algorithm 2);
6. plasticity diagnostics of the updated network (:mod:`wta_jax.agents.diagnostics`) on up to 256 rows of
   the rollout: dormant units per layer, the GRU's saturation, effective ranks, parameter norms and change.

The variants differ only in configuration: ``gsppo`` (EHR + NPE), ``ppo`` (no recurrence, no NPE),
``ppo-ehr`` (EHR, no NPE) and ``ppo-npe`` (NPE, no EHR).

Example:
    >>> train = make_train(GsppoConfig(updates=10), Params())   # doctest: +SKIP
    >>> runner, metrics = jax.jit(train)(jax.random.PRNGKey(0), env_data)  # doctest: +SKIP
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import chex
import jax
import jax.numpy as jnp
import optax
from flax import struct

from wta_jax.env import AssignmentEnv, EnvData, Observation, mean_where, normalised_reward
from wta_jax.agents.diagnostics import (COLUMNS as DIAGNOSTICS, layer_diagnostics, not_computed,
                                        parameter_diagnostics)
from wta_jax.agents.imitation import imitation_loss, sample_expert
from wta_jax.agents.microbatch import micro_batches, per_slice, sliced, summed_grad
from wta_jax.agents.networks import sequence_pass
from wta_jax.agents.npe import npe
from wta_jax.params import Params
from wta_jax.agents.base import CommonConfig
from wta_jax.config import _f


@dataclasses.dataclass(frozen=True)
class GsppoConfig(CommonConfig):
    """GSPPO and its ablations: PPO with the EHR (GRU memory) and NPE."""

    num_steps: int = _f(28, "rollout length per update (steps per environment)", low=1)
    seq_len: int = _f(14, "sequence length n_len of the recurrent minibatches (divides num_steps)", low=1)
    update_epochs: int = _f(4, "PPO epochs per update", low=1)
    num_minibatches: int = _f(4, "minibatches per epoch", low=1)
    gae_lambda: float = _f(0.95, "GAE lambda", low=0)
    clip_eps: float = _f(0.2, "PPO clip", above=0)
    vf_coef: float = _f(0.5, "value-loss weight", low=0)
    ent_start: float = _f(0.02, "entropy bonus at the first update", low=0)
    ent_end: float = _f(0.001, "entropy bonus at the last update", low=0)
    lr_start: float = _f(1e-3, "learning rate at the first update", above=0)
    lr_end: float = _f(1e-4, "learning rate at the last update", above=0)
    npe_encoder: float = _f(1e-3, "NPE beta of the encoder (EHR included): the share of a fresh initialisation "
                                  "mixed in after every update (docs/design.md says why 1e-3)", low=0)
    npe_policy: float = _f(1e-3, "NPE beta of the policy head", low=0)
    npe_value: float = _f(1e-3, "NPE beta of the value head", low=0)
    micro_batch: int | None = _f(None, "sequences per slice of a minibatch's gradient (the same gradient, summed "
                                       "a slice at a time so that a slice's activations stay in cache: "
                                       "wta_jax.agents.microbatch); 0: the whole minibatch at once; default: "
                                       "16 on one CPU device, else 0", low=0)
    layer_norm: bool = _f(False, "layer normalisation before every ReLU of the network (not inside the GRU)")
    imitation_coef: float = _f(0.0, "weight of a behaviour-cloning term beside the PPO loss: the cross-entropy of "
                                    "the training sets' exact plans' actions (solved once and cached beside each "
                                    "set; wta_jax.agents.imitation), on one minibatch of plans per update; 0: "
                                    "pure RL", low=0)

    ALGOS = ("gsppo", "ppo", "ppo-ehr", "ppo-npe")

    def __post_init__(self):
        super().__post_init__()
        if self.num_steps % self.seq_len:
            raise ValueError(f"seq_len {self.seq_len} must divide num_steps {self.num_steps}")
        if (self.num_envs * (self.num_steps // self.seq_len)) % self.num_minibatches:
            raise ValueError("num_minibatches must divide the number of sequences (num_envs * num_steps / seq_len)")
        if self.imitation_coef < 0:
            raise ValueError(f"imitation_coef must be >= 0, not {self.imitation_coef}")

    def env_steps_per_update(self, n_units: int) -> int:
        return self.num_envs * self.num_steps

    @property
    def recurrent(self) -> bool:
        return self.algo in ("gsppo", "ppo-ehr")

    @property
    def use_npe(self) -> bool:
        return self.algo in ("gsppo", "ppo-npe")

    @property
    def npe_betas(self) -> dict[str, float]:
        if not self.use_npe:
            return {}
        return {"encoder": self.npe_encoder, "policy": self.npe_policy, "value": self.npe_value}

    def network(self):
        from wta_jax.agents.networks import ActorCritic

        return ActorCritic(hidden=self.hidden, recurrent=self.recurrent, layer_norm=self.layer_norm)


CONFIG = GsppoConfig

METRICS = ("entropy", "actor_loss", "value_loss", "approx_kl", "lr", "ent_coef", "imitation_ce") + DIAGNOSTICS
CURVES = ("mean_final_J", "feasible_share", "entropy", "value_loss")


class Transition(NamedTuple):
    obs: Observation
    h: chex.Array  # [E, H] EHR state before this observation was consumed
    reset: chex.Array  # [E] this observation starts an episode
    action: chex.Array
    log_prob: chex.Array
    value: chex.Array
    reward: chex.Array
    done: chex.Array
    final_J: chex.Array  # J of the final plan where done
    feasible: chex.Array
    normalised_reward: chex.Array  # -(J / J* - 1) of the final plan where done (NaN: J* unknown)


@struct.dataclass
class RunnerState:
    params: Any
    opt_state: Any
    env_state: Any
    obs: Observation
    h: chex.Array  # [E, H]
    last_done: chex.Array  # [E]: the current observation starts an episode
    ep_return: chex.Array  # [E] return of the running episode so far
    key: chex.PRNGKey
    update: chex.Array  # [] int32, updates done


def schedules(cfg: GsppoConfig, update: chex.Array) -> tuple[chex.Array, chex.Array]:
    """Learning rate and entropy bonus of an update: linear from start to end (Algorithm 3, line 4)."""
    frac = jnp.clip(update / jnp.maximum(cfg.updates - 1, 1), 0.0, 1.0)
    return (cfg.lr_start + frac * (cfg.lr_end - cfg.lr_start),
            cfg.ent_start + frac * (cfg.ent_end - cfg.ent_start))


def make_optimizer(cfg: GsppoConfig) -> optax.GradientTransformation:
    """Adam with global-norm clipping; the learning rate follows :func:`schedules`, constant within an update."""
    per_update = cfg.update_epochs * cfg.num_minibatches
    return optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm),
                       optax.adam(learning_rate=lambda count: schedules(cfg, count // per_update)[0], eps=1e-5))


def gae(cfg: GsppoConfig, traj: Transition, last_value: chex.Array) -> tuple[chex.Array, chex.Array]:
    """Generalised advantage estimates and value targets, ``[T, E]`` each."""

    def body(carry, t):
        adv, next_value = carry
        not_done = 1.0 - t.done.astype(jnp.float32)
        delta = t.reward + cfg.gamma * next_value * not_done - t.value
        adv = delta + cfg.gamma * cfg.gae_lambda * not_done * adv
        return (adv, t.value), adv

    _, adv = jax.lax.scan(body, (jnp.zeros_like(last_value), last_value), traj, reverse=True)
    return adv, adv + traj.value


def sequences(x: chex.Array, index: chex.Array) -> chex.Array:
    """The sequences ``index [...]`` of a rollout seen as chunks, ``x [C, seq_len, E, ...]`` (``[T, E, ...]``
    reshaped, no copy): ``[..., seq_len, ...]``, sequence ``s`` being chunk ``s // E`` of environment ``s % E``,
    its steps one after another. One gather from the rollout's own layout: no transposed copy of the whole
    rollout (``[T, E, ...]`` to ``[E, T, ...]``, 200 MB of option features at 1,024 environments) is made."""
    n_env = x.shape[2]
    chunk, env = (index // n_env)[..., None], (index % n_env)[..., None]
    return x[chunk, jnp.arange(x.shape[1]), env]


def make_train(cfg: GsppoConfig, params_model: Params) -> Callable:
    """``train(key, data) -> (runner_state, metrics)``: the whole training in one scan (jit it)."""
    init, update = make_parts(cfg, params_model)

    def train(key: chex.PRNGKey, data: EnvData):
        runner = init(key, data)
        return jax.lax.scan(lambda r, _: update(r, data), runner, None, cfg.updates)

    return train


def make_parts(cfg: GsppoConfig, params_model: Params) -> tuple[Callable, Callable]:
    """``init(key, data) -> RunnerState`` and ``update(runner, data, npe_scale=1) -> (runner, metrics)`` (one
    update; ``npe_scale`` multiplies the configured NPE betas and may be traced).

    The environment is the policy's own (:meth:`GsppoConfig.policy_env`: the training penalty weight and the
    cover penalty); ``data`` holds derived quantities that do not depend on either.
    """
    net = cfg.network()
    tx = make_optimizer(cfg)
    n_env = cfg.num_envs

    def env_of(data: EnvData) -> AssignmentEnv:
        return cfg.policy_env(params_model, data)

    def init_params(key, obs):
        one = jax.tree_util.tree_map(lambda x: x[:1], obs)
        return net.init(key, net.initial_carry(1), one, jnp.ones((1,), bool))

    def init(key: chex.PRNGKey, data: EnvData) -> RunnerState:
        env = env_of(data)
        key, k_net, k_env = jax.random.split(key, 3)
        env_state, obs = jax.vmap(env.reset)(jax.random.split(k_env, n_env))
        params = init_params(k_net, obs)
        return RunnerState(params=params, opt_state=tx.init(params), env_state=env_state, obs=obs,
                           h=net.initial_carry(n_env), last_done=jnp.ones((n_env,), bool),
                           ep_return=jnp.zeros((n_env,)), key=key, update=jnp.zeros((), jnp.int32))

    def loss_sums(params, seq: Transition, adv, targets, ent_coef, count):
        """The PPO loss of sequences ``[b, seq_len]`` (batch-major) as its share of a minibatch of ``count``
        samples (its terms summed over these samples, divided by ``count``: the minibatch's loss is the sum of
        its slices'), the GRU re-run from each sequence's stored start state; ``adv`` already normalised over
        the minibatch.
        Aux: the sums of the actor and critic losses, the entropy and the approximate KL."""

        # Only the GRU is sequential: embeddings and heads run on all seq_len x b steps at once.
        logits, value = sequence_pass(net, params, seq.h[:, 0], seq.obs, seq.reset, time_major=False)
        logp_all = jax.nn.log_softmax(logits)
        logp = jnp.take_along_axis(logp_all, seq.action[..., None], -1)[..., 0]
        ratio = jnp.exp(logp - seq.log_prob)
        actor = -jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - cfg.clip_eps, 1 + cfg.clip_eps) * adv).sum()
        v_clip = seq.value + jnp.clip(value - seq.value, -cfg.clip_eps, cfg.clip_eps)
        critic = 0.5 * jnp.maximum((value - targets) ** 2, (v_clip - targets) ** 2).sum()
        entropy = -(jnp.exp(logp_all) * logp_all).sum()
        approx_kl = ((ratio - 1) - (logp - seq.log_prob)).sum()
        total = (actor + cfg.vf_coef * critic - ent_coef * entropy) / count
        return total, (actor, critic, entropy, approx_kl)

    def imitation(params, expert):
        """The behaviour-cloning term and its cross-entropy (the expert's value targets are costs, not this
        environment's returns: no value term)."""
        _, (ce, _, _) = imitation_loss(net, params, expert, value_coef=0.0)
        return cfg.imitation_coef * ce, ce

    # Cache-sized slices (wta_jax.agents.microbatch): of a minibatch's sequences for the gradient, and of the
    # environments (as many rows a slice) for the rollout's forward pass.
    mb_size = n_env * (cfg.num_steps // cfg.seq_len) // cfg.num_minibatches
    slice_sequences = per_slice(cfg.micro_batch)
    parts = micro_batches(mb_size, slice_sequences)
    rollout_parts = micro_batches(n_env, slice_sequences * cfg.seq_len)

    def update(runner: RunnerState, data: EnvData, npe_scale=1.0) -> tuple[RunnerState, dict]:
        env = env_of(data)
        lr, ent_coef = schedules(cfg, runner.update)

        def env_step(r: RunnerState, _):
            key, k_act, k_reset = jax.random.split(r.key, 3)
            h, logits, value = sliced(lambda *a: net.apply(r.params, *a), rollout_parts)(r.h, r.obs, r.last_done)
            action = jax.random.categorical(k_act, logits)
            log_prob = jnp.take_along_axis(jax.nn.log_softmax(logits), action[:, None], -1)[:, 0]
            state, reward, done, info = jax.vmap(env.step_state)(r.env_state, action)
            index = jax.random.randint(k_reset, (n_env,), 0, data.num_scenarios)
            fresh = jax.vmap(env.reset_state)(index)
            pick = lambda new, old: jnp.where(done.reshape((-1,) + (1,) * (old.ndim - 1)), new, old)  # noqa: E731
            state = jax.tree_util.tree_map(pick, fresh, state)
            obs = jax.vmap(env.observe)(state)  # auto-reset: one observation, of the state kept
            ep_return = r.ep_return + reward
            t = Transition(obs=r.obs, h=r.h, reset=r.last_done, action=action, log_prob=log_prob, value=value,
                           reward=reward, done=done, final_J=info.figures.J, feasible=info.figures.feasible,
                           normalised_reward=normalised_reward(data, info.index, info.figures.J))
            r = r.replace(env_state=state, obs=obs, h=h, last_done=done,
                          ep_return=jnp.where(done, 0.0, ep_return), key=key)
            return r, (t, jnp.where(done, ep_return, 0.0))

        runner, (traj, ep_returns) = jax.lax.scan(env_step, runner, None, cfg.num_steps)
        _, _, last_value = net.apply(runner.params, runner.h, runner.obs, runner.last_done)
        adv, targets = gae(cfg, traj, last_value)

        # Sequences of seq_len steps: the rollout's [T, E, ...] seen as [C, seq_len, E, ...] (no copy), gathered
        # per minibatch (sequences()).
        n_chunks = cfg.num_steps // cfg.seq_len
        seqs = jax.tree_util.tree_map(lambda x: x.reshape((n_chunks, cfg.seq_len) + x.shape[1:]),
                                      (traj, adv, targets))
        n_seq = n_chunks * n_env
        opt_state = runner.opt_state
        key, k_epochs, k_npe = jax.random.split(runner.key, 3)
        expert = None
        if cfg.imitation_coef > 0:
            if data.expert_action is None:
                raise ValueError("imitation_coef > 0 needs the exact plans of the training set (EnvData."
                                 "expert_action); wta train solves them where the sets are within the exact solver")
            expert = sample_expert(env, data.expert_action, jax.random.fold_in(k_npe, 1),
                                   n_seq // cfg.num_minibatches)

        def epoch(carry, key):
            params, opt_state = carry
            # Each minibatch: its sequences' indices, [minibatch, part, sequences of a part].
            order = jax.random.permutation(key, n_seq).reshape(cfg.num_minibatches, parts, mb_size // parts)

            def minibatch(carry, index):
                params, opt_state = carry
                seq, a, tg = jax.tree_util.tree_map(lambda x: sequences(x, index), seqs)
                a = (a - a.mean()) / (a.std() + 1e-8)
                count = a.size
                grads, sums = summed_grad(lambda q, part: loss_sums(q, *part, ent_coef, count), params,
                                          (seq, a, tg), parts)
                actor, critic, entropy, kl = (x / count for x in sums)
                ce = jnp.full((), jnp.nan)
                if expert is not None:
                    extra, ce = jax.grad(imitation, has_aux=True)(params, expert)
                    grads = jax.tree_util.tree_map(jnp.add, grads, extra)
                updates, opt_state = tx.update(grads, opt_state, params)
                return ((optax.apply_updates(params, updates), opt_state),
                        (actor, critic, entropy, kl, ce, optax.tree.norm(grads)))

            (params, opt_state), aux = jax.lax.scan(minibatch, (params, opt_state), order)
            return (params, opt_state), aux

        runner_params = runner.params
        (params, opt_state), aux = jax.lax.scan(epoch, (runner.params, opt_state),
                                                jax.random.split(k_epochs, cfg.update_epochs))
        if cfg.use_npe:
            params = npe(params, init_params(k_npe, runner.obs), cfg.npe_betas, npe_scale)
        runner = runner.replace(params=params, opt_state=opt_state, key=key, update=runner.update + 1)
        n_done = jnp.maximum(traj.done.sum(), 1)
        actor, critic, entropy, kl, ce, grad_norm = (x.mean() for x in aux)
        # Diagnostics of the updated network on one forward pass of `probe` rollout rows, environment e at
        # step e mod num_steps: episodes have a fixed length, so one step alone would be one unit position.
        if cfg.diagnostics:
            probe = min(n_env, max(256, 4 * cfg.hidden))  # wider than the features (for srank), capped (cost)
            rows = (jnp.arange(probe) % cfg.num_steps, jnp.arange(probe))
            obs_p, h_p, reset_p = jax.tree_util.tree_map(lambda x: x[rows], (traj.obs, traj.h, traj.reset))
            _, inter = net.apply(params, h_p, obs_p, reset_p, mutable=["intermediates"])
            diagnostics = {**layer_diagnostics(inter["intermediates"], obs_p, cfg.recurrent),
                           **parameter_diagnostics(runner_params, params, grad_norm)}
        else:
            diagnostics = not_computed(DIAGNOSTICS)
        metrics = {
            "update": runner.update,
            "env_steps": runner.update * cfg.num_steps * n_env,
            "episodes": traj.done.sum(),
            "mean_return": ep_returns.sum() / n_done,
            "mean_final_J": jnp.where(traj.done, traj.final_J, 0.0).sum() / n_done,
            "feasible_share": jnp.where(traj.done, traj.feasible, False).sum() / n_done,
            "normalised_reward": mean_where(traj.normalised_reward, traj.done),
            "entropy": entropy, "actor_loss": actor, "value_loss": critic, "approx_kl": kl,
            "lr": lr, "ent_coef": ent_coef, "imitation_ce": ce, **diagnostics,
        }
        return runner, metrics

    return init, update
