"""Rainbow DQN (Hessel et al. 2018) on the assignment environment, as one jitted scan over updates.

One update:

1. one episode in each of ``num_envs`` environments, acting greedily by the online network's mean ``Q`` over
   legal actions under fresh noise of its noisy layers, drawn for each environment (no epsilon: noisy nets
   explore);
2. its n-step transitions into the prioritised replay buffer (new items at the largest priority);
3. ``grad_steps`` gradient steps (after ``learning_starts`` environment steps), each on a minibatch drawn in
   proportion to ``priority^alpha``, weighted by ``(size * P)^-beta / max`` (``beta`` annealed to 1):
   the C51 cross-entropy against the projected double-Q target, new priorities = that loss;
4. every ``target_every`` updates the target network becomes a copy of the online one.

Pieces: distributional C51 head, dueling (value + advantage minus its masked mean), noisy nets (factorised
Gaussian, in every output layer of the head), n-step returns cut at episode ends, double Q, prioritised
replay. Masks: acting, the double-Q argmax and the dueling mean range over legal actions only; the bootstrap
reads the target distribution of the argmax action only.

**The support is the final cost.** The return to go of a state is ``J_now - J_final`` (rewards are decreases
of ``J``), and ``J_now`` starts near ``lam z_min K`` (about 40) while plans differ by hundredths. The head
therefore models the distribution of the final cost ``F``, on ``num_atoms`` atoms in ``[v_min, v_max]``, and
``Q = J_now - E[F]`` -- the same quantity GSPPO's critic predicts. The support must reach the worst plans'
cost, the all-reserve plan's ``lam z_min K + kappa K`` (40 on s1): an infeasible plan's cost is dominated by
``lam V``, and clipping it would hide how far from coverage a plan is. The projection keeps the mean of a
distribution inside the support exactly, so atoms 0.5 apart still resolve cost differences of hundredths.
The Bellman target of an n-step window
``(reward R, discount g = gamma^k)`` is affine in the next state's atoms::

    F_t = (J_t - R - g J_{t+k}) + g F_{t+k}        (not terminal)
    F_t =  J_t - R                                 (terminal: the final cost)

and is projected onto the support as in C51 (:func:`categorical_projection`).

Feed-forward, like the paper's baselines: the option encoder of :mod:`wta_jax.agents.networks` with its
memory-free context.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from wta_jax.agents.diagnostics import Q_LAYERS, feed_forward_diagnostics, norms, not_computed, replay_columns
from wta_jax.agents.networks import NEG_INF, Embedding, Encoder, feed_forward_context
from wta_jax.agents.replay import (Transition, buffer_size, episode_metrics, example_transition, first_observation,
                                   gate, gather, make_buffer, masked_argmax, observe, probe_observations, strong)
from wta_jax.env import EnvData, Observation
from wta_jax.params import Params
from wta_jax.agents.base import ALGO_HELP
from wta_jax.agents.registry import ALGOS
from wta_jax.agents.replay import ReplayConfig
from wta_jax.config import _f


@dataclasses.dataclass(frozen=True)
class RainbowConfig(ReplayConfig):
    """Rainbow DQN."""

    algo: str = _f("rainbow", ALGO_HELP, list(ALGOS))
    updates: int = _f(1000, "updates (each: one episode per environment, then grad_steps gradient steps)", low=1)
    adam_eps: float = _f(1.5e-4, "Adam epsilon (Rainbow's)", above=0)
    n_step: int = _f(3, "n of the n-step returns (cut at episode ends)", low=1)
    num_atoms: int = _f(133, "C51 atoms (the support is the final cost, see wta_jax.agents.rainbow)", low=2)
    v_min: float = _f(-2.0, "lowest atom, a final cost of the policy's environment")
    v_max: float = _f(64.0, "highest atom (costs above count as v_max); the all-reserve plan costs lam z_min K + "
                            "kappa K: 40 on s1, 60 on s2 with the default constants")
    noisy_sigma: float = _f(0.1, "sigma_0 of the factorised noisy layers (Rainbow's own is 0.5)", low=0)
    per_alpha: float = _f(0.5, "priority exponent of the replay", low=0)
    per_beta: float = _f(0.4, "importance-weight exponent at the first update, annealed to 1", low=0)
    target_every: int = _f(25, "updates between copies of the online network to the target", low=1)

    ALGOS = ("rainbow",)

    @property
    def stochastic(self) -> bool:
        return False

    def network(self):
        return RainbowQ(hidden=self.hidden, num_atoms=self.num_atoms, v_min=self.v_min, v_max=self.v_max,
                        sigma0=self.noisy_sigma)


CONFIG = RainbowConfig

# Plasticity diagnostics of the Q network (its encoder's layers; the head's groups: encoder and the rest) every
# update (wta_jax.agents.diagnostics).
DIAGNOSTICS = replay_columns(("encoder", "head"), Q_LAYERS, critic=False)
METRICS = ("loss", "q_mean", "priority_mean", "per_beta", "buffer_items") + DIAGNOSTICS
CURVES = ("mean_final_J", "feasible_share", "loss", "q_mean")


# --------------------------------------------------------------------------------------------- network
class NoisyDense(nn.Module):
    """Factorised Gaussian noisy layer (Fortunato et al. 2018): ``w = mu + sigma * f(e_in) f(e_out)^T``,
    ``f(x) = sign(x) sqrt|x|``; noise from the ``"noise"`` rng when ``noisy``, the mean weights otherwise."""

    features: int
    sigma0: float = 0.5

    @nn.compact
    def __call__(self, x: chex.Array, noisy: bool) -> chex.Array:
        n_in = x.shape[-1]
        bound = 1.0 / jnp.sqrt(n_in)
        uniform = lambda k, s: jax.random.uniform(k, s, minval=-bound, maxval=bound)  # noqa: E731
        w_mu = self.param("w_mu", uniform, (n_in, self.features))
        b_mu = self.param("b_mu", uniform, (self.features,))
        w_sigma = self.param("w_sigma", nn.initializers.constant(self.sigma0 / jnp.sqrt(n_in)),
                             (n_in, self.features))
        b_sigma = self.param("b_sigma", nn.initializers.constant(self.sigma0 / jnp.sqrt(n_in)), (self.features,))
        if not noisy:
            return x @ w_mu + b_mu
        k_in, k_out = jax.random.split(self.make_rng("noise"))
        f = lambda e: jnp.sign(e) * jnp.sqrt(jnp.abs(e))  # noqa: E731
        e_in, e_out = f(jax.random.normal(k_in, (n_in,))), f(jax.random.normal(k_out, (self.features,)))
        return x @ (w_mu + w_sigma * jnp.outer(e_in, e_out)) + b_mu + b_sigma * e_out


class RainbowQ(nn.Module):
    """Dueling C51 over the options: ``(obs) -> atom logits [..., 1 + K L, A]``.

    :meth:`__call__` has the policies' decoding signature ``(h, obs, reset) -> (h, logits, value)``: the
    logits are the masked mean ``Q`` (noise off), so greedy decoding takes the best legal action by ``Q``.
    """

    hidden: int = 32
    num_atoms: int = 133
    v_min: float = -2.0
    v_max: float = 64.0
    sigma0: float = 0.5

    def setup(self):
        H = self.hidden
        self.encoder = Encoder(H, recurrent=False)
        self.target_in = nn.Dense(H)
        self.context_in = nn.Dense(H, use_bias=False)
        self.option_out = NoisyDense(self.num_atoms, self.sigma0)
        self.reserve_in = nn.Dense(H)
        self.reserve_out = NoisyDense(self.num_atoms, self.sigma0)
        self.value_in = nn.Dense(H)
        self.value_out = NoisyDense(self.num_atoms, self.sigma0)

    @property
    def support(self) -> chex.Array:
        return jnp.linspace(self.v_min, self.v_max, self.num_atoms)

    def initial_carry(self, batch: int) -> chex.Array:
        return jnp.zeros((batch, self.hidden))

    def atoms(self, obs: Observation, noisy: bool = False) -> chex.Array:
        emb: Embedding = self.encoder.embed(obs)
        ctx = feed_forward_context(self.encoder, emb)
        k, l = emb.options.shape[-3], emb.options.shape[-2]
        x = emb.options + self.target_in(emb.targets)[..., None, :] + self.context_in(ctx)[..., None, None, :]
        adv_opt = self.option_out(nn.relu(x), noisy)  # [..., K, L, A]
        adv_res = self.reserve_out(nn.relu(self.reserve_in(jnp.concatenate([emb.unit, ctx, obs.reserve], -1))),
                                   noisy)  # [..., A]
        value = self.value_out(nn.relu(self.value_in(jnp.concatenate([ctx, emb.unit], -1))), noisy)  # [..., A]
        adv = jnp.concatenate([adv_res[..., None, :], adv_opt.reshape(adv_opt.shape[:-3] + (k * l, -1))], -2)
        mask = obs.action_mask[..., None]
        mean = jnp.sum(jnp.where(mask, adv, 0.0), -2) / jnp.maximum(mask.sum(-2), 1)
        return value[..., None, :] + adv - mean[..., None, :]  # [..., 1 + K L, A]

    def q(self, obs: Observation, noisy: bool = False) -> chex.Array:
        """``Q = J_now - E[final cost]`` per action ``[..., 1 + K L]`` (unmasked)."""
        return expected_q(self.atoms(obs, noisy), obs.J_now, self.support)

    def __call__(self, h: chex.Array, obs: Observation, reset: chex.Array):
        q = self.q(obs)
        logits = jnp.where(obs.action_mask, q, NEG_INF)
        return h, logits, logits.max(-1)


def expected_q(atom_logits: chex.Array, J_now: chex.Array, support: chex.Array) -> chex.Array:
    """``Q = J_now - E[F]`` per action ``[..., A_act]`` from atom logits ``[..., A_act, atoms]``."""
    return J_now[..., None] - jax.nn.softmax(atom_logits, -1) @ support


# --------------------------------------------------------------------------------------------- the loss
def categorical_projection(support: chex.Array, target_z: chex.Array, probs: chex.Array) -> chex.Array:
    """C51's projection of the distribution ``probs [..., A]`` on atoms ``target_z [..., A]`` onto the fixed
    ``support [A]`` (evenly spaced): each atom's mass is split between its two neighbours on the support in
    proportion to closeness, atoms outside the support go to its ends. Returns ``[..., A]``, summing as
    ``probs`` does."""
    v_min, v_max = support[0], support[-1]
    dz = (v_max - v_min) / (support.shape[0] - 1)
    tz = jnp.clip(target_z, v_min, v_max)
    weight = jnp.clip(1.0 - jnp.abs(tz[..., None, :] - support[:, None]) / dz, 0.0, 1.0)  # [..., A_out, A_in]
    return jnp.sum(weight * probs[..., None, :], -1)


def target_atoms(support: chex.Array, J_t: chex.Array, reward: chex.Array, discount: chex.Array,
                 terminal: chex.Array, J_next: chex.Array) -> chex.Array:
    """The Bellman image of the support in final-cost space, ``[B, A]`` (see the module docstring)."""
    shift = J_t - reward - discount * J_next
    moved = shift[:, None] + discount[:, None] * support[None, :]
    return jnp.where(terminal[:, None], (J_t - reward)[:, None] * jnp.ones_like(support)[None, :], moved)


def rainbow_target(net: RainbowQ, online, target, batch: Transition, obs_next: Observation, key) -> chex.Array:
    """The projected target distribution ``[B, A]``: double Q (online argmax over the next state's legal
    actions, target network's distribution of that action)."""
    q_next = net.apply(online, obs_next, True, method=net.q, rngs={"noise": key})
    a_star = masked_argmax(q_next, obs_next.action_mask)
    p_next = jax.nn.softmax(net.apply(target, obs_next, method=net.atoms), -1)
    p_star = jnp.take_along_axis(p_next, a_star[:, None, None], 1)[:, 0]  # [B, A]
    tz = target_atoms(net.support, batch.state.J, batch.reward, batch.discount, batch.terminal,
                      batch.next_state.J)
    return jax.lax.stop_gradient(categorical_projection(net.support, tz, p_star))


# --------------------------------------------------------------------------------------------- the program
def make_act(net: RainbowQ, params):
    """``act(key, obs [E]) -> action [E]``: the best legal action by ``Q`` under noise drawn for each
    environment apart (one draw shared by a whole batch makes every environment explore alike)."""

    def act(key, obs):
        def one(k, o):
            o = jax.tree_util.tree_map(lambda x: x[None], o)
            return net.apply(params, o, True, method=net.q, rngs={"noise": k})[0]

        q = jax.vmap(one)(jax.random.split(key, obs.J_now.shape[0]), obs)
        return masked_argmax(q, obs.action_mask)

    return act



@struct.dataclass
class RunnerState:
    params: Any  # online network (exported)
    target_params: Any
    opt_state: Any
    buffer: Any
    key: chex.PRNGKey
    update: chex.Array  # [] int32


def make_parts(cfg, params_model: Params):
    """``init(key, data) -> RunnerState`` and ``update(runner, data) -> (runner, metrics)``."""
    net = cfg.network()
    tx = optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(cfg.lr, eps=cfg.adam_eps))
    buffer = make_buffer(cfg.buffer_size, cfg.batch_size, prioritised=True, priority_exponent=cfg.per_alpha)

    def init(key: chex.PRNGKey, data: EnvData) -> RunnerState:
        env = cfg.policy_env(params_model, data)
        key, k_net, k_noise = jax.random.split(key, 3)
        one = first_observation(env)
        params = net.init({"params": k_net, "noise": k_noise}, one, True, method=net.atoms)
        return RunnerState(params=params, target_params=params, opt_state=tx.init(params),
                           buffer=strong(buffer.init(example_transition(env.N))), key=key,
                           update=jnp.zeros((), jnp.int32))

    def loss_fn(params, target_params, batch: Transition, weights, env, keys):
        obs = observe(env, batch.state)
        obs_next = observe(env, batch.next_state)
        m = rainbow_target(net, params, target_params, batch, obs_next, keys[0])
        logits = net.apply(params, obs, True, method=net.atoms, rngs={"noise": keys[1]})  # [B, 1 + K L, A]
        logp = jax.nn.log_softmax(jnp.take_along_axis(logits, batch.action[:, None, None], 1)[:, 0], -1)
        ce = -jnp.sum(m * logp, -1)  # [B]
        q = expected_q(logits, obs.J_now, net.support)
        q_taken = jnp.take_along_axis(q, batch.action[:, None], 1)[:, 0]
        return jnp.sum(weights * ce) / jnp.maximum(jnp.sum(weights > 0), 1), (ce, q_taken)

    def update(runner: RunnerState, data: EnvData):
        env = cfg.policy_env(params_model, data)
        key, k_idx, k_roll, k_learn = jax.random.split(runner.key, 4)

        act = make_act(net, runner.params)

        buf, stats, learn = gather(cfg, env, act, k_idx, k_roll, buffer, runner.buffer, runner.update, cfg.n_step)

        beta = cfg.per_beta + (1.0 - cfg.per_beta) * jnp.minimum(runner.update / max(cfg.updates - 1, 1), 1.0)

        def grad_step(carry, k):
            params, opt_state, buf = carry
            k_s, k_a, k_b = jax.random.split(k, 3)
            sample = buffer.sample(buf, k_s)
            prob = sample.probabilities
            w = jnp.where(prob > 0, (buffer_size(buf) * jnp.maximum(prob, 1e-12)) ** -beta, 0.0)  # sum-tree guard
            w = w / jnp.maximum(w.max(), 1e-12)
            (loss, (ce, q)), grads = jax.value_and_grad(loss_fn, has_aux=True)(
                params, runner.target_params, sample.experience, w, env, (k_a, k_b))
            upd, new_opt = tx.update(grads, opt_state, params)
            new_params = optax.apply_updates(params, upd)
            new_buf = buffer.set_priorities(buf, sample.indices, jnp.where(prob > 0, ce + 1e-6, 0.0))
            params, opt_state, buf = gate(learn, (new_params, new_opt, new_buf), (params, opt_state, buf))
            return (params, opt_state, buf), (loss, q.mean(), ce.mean(), optax.tree.norm(grads))

        (params, opt_state, buf), (loss, q, pr, g_norm) = jax.lax.scan(
            grad_step, (runner.params, runner.opt_state, buf), jax.random.split(k_learn, cfg.grad_steps))
        done, runner_params = runner.update + 1, runner.params
        target_params = jax.tree_util.tree_map(lambda a, b: jnp.where(done % cfg.target_every == 0, a, b),
                                               params, runner.target_params)
        runner = runner.replace(params=params, target_params=target_params, opt_state=opt_state, buffer=buf,
                                key=key, update=done)
        metrics = episode_metrics(runner.update, cfg.num_envs * env.N, stats)
        metrics.update({"loss": loss.mean(), "q_mean": q.mean(), "priority_mean": pr.mean(),
                        "per_beta": beta, "buffer_items": buffer_size(buf).astype(jnp.float32)})
        if not cfg.diagnostics:
            metrics.update(not_computed(DIAGNOSTICS))
        else:
            obs_p = probe_observations(env, buffer, buf, jax.random.fold_in(k_learn, cfg.grad_steps))
            _, inter = net.apply(params, obs_p, method=net.q, mutable=["intermediates"])  # noise off

            def groups(p):
                return {"encoder": p["params"]["encoder"],
                        "head": {k: v for k, v in p["params"].items() if k != "encoder"}}

            metrics.update(feed_forward_diagnostics(inter["intermediates"], obs_p, Q_LAYERS))
            metrics.update(norms(groups(runner_params), groups(params), g_norm.mean()))
        return runner, metrics

    return init, update
