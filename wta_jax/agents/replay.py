"""What the off-policy algorithms (Rainbow, SAC, CrossQ) share: whole-episode collection with n-step
transitions, compact states, and the replay buffer on the device (flashbax).

**Compact states.** An observation holds every option's features (``[K, L, 22]`` and more), far too much to
keep hundreds of thousands of; the environment is deterministic and its observation a pure function of its
state. The buffer therefore stores :class:`Compact` states -- the scenario index, the step, the plan so far
and its cost -- and a minibatch's observations are recomputed from them (:func:`observe`), exactly.

**Episodes.** Every episode of a set lasts ``N`` steps (one unit a step, padded units included), so each
update runs exactly one episode in each of ``num_envs`` environments (:func:`collect_episodes`), from
scenarios drawn uniformly, and cuts its n-step returns at the episode's end with full knowledge of the
episode: no transition waits for a later update.

**n-step transitions.** From step ``t`` with ``k = min(n, N - t)`` steps left in the window::

    reward   = sum_{j < k} gamma^j r_{t+j}
    discount = gamma^k
    terminal = (t + k == N)          # then nothing is bootstrapped
    next     = the state at t + k

Example:
    >>> buffer = make_buffer(capacity=10_000, batch_size=256, prioritised=True)          # doctest: +SKIP
    >>> state = buffer.init(example_transition)                                          # doctest: +SKIP
    >>> trans, stats = collect_episodes(env, act, key, index, n_step=3, gamma=1.0)       # doctest: +SKIP
    >>> state = buffer.add(state, trans)                                                 # doctest: +SKIP
"""
from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import chex
import jax
import jax.numpy as jnp

from wta_jax.env import AssignmentEnv, Observation, State, mean_where, normalised_reward
from wta_jax.agents.base import CommonConfig
from wta_jax.config import _f


@dataclasses.dataclass(frozen=True)
class ReplayConfig(CommonConfig):
    """What the off-policy baselines share. One update runs one whole episode in each environment
    (``num_envs * N`` steps), stores its transitions, then takes ``grad_steps`` gradient steps."""

    num_envs: int = _f(256, "environments, one whole episode each per update", low=1)
    updates: int = _f(2000, "updates (each: one episode per environment, then grad_steps gradient steps)", low=1)
    max_grad_norm: float = _f(10.0, "gradient clipping", above=0)
    lr: float = _f(1e-3, "learning rate (Adam) of every network", above=0)
    buffer_size: int = _f(100_000, "replay buffer capacity (transitions)", low=1)
    batch_size: int = _f(256, "minibatch size", low=1)
    grad_steps: int = _f(16, "gradient steps per update (fewer leave each transition replayed less than once "
                             "and the networks under-trained; docs/measurements.md)", low=1)
    learning_starts: int = _f(5_000, "environment steps before the first gradient step", low=0)

    ALGOS = ("rainbow", "sac", "crossq")

    def __post_init__(self):
        super().__post_init__()
        if self.buffer_size < self.batch_size:
            raise ValueError(f"buffer_size {self.buffer_size} must be at least batch_size {self.batch_size}")

    def env_steps_per_update(self, n_units: int) -> int:
        return self.num_envs * n_units


class Compact(NamedTuple):
    """A state of the environment without its scenario tensors (those are looked up by ``index``)."""

    index: chex.Array  # [] int32 scenario of the set
    step: chex.Array  # [] int32 the unit being assigned
    target: chex.Array  # [N] int32, -1 reserve
    path: chex.Array  # [N] int32
    J: chex.Array  # [] float32 the environment's cost of the plan so far


class Transition(NamedTuple):
    """An n-step transition (one per environment step; leading axes as stored)."""

    state: Compact
    action: chex.Array  # [] int32
    reward: chex.Array  # [] float32, discounted sum of the window's rewards
    discount: chex.Array  # [] float32, gamma^k
    terminal: chex.Array  # [] bool, the window reaches the episode's end
    next_state: Compact


class EpisodeStats(NamedTuple):
    """Of the ``E`` episodes an update ran, ``[E]`` each: return, final ``J`` (the model's), feasibility and the
    normalised reward ``-(J / J* - 1)`` (NaN where the set holds no optimum)."""

    ret: chex.Array
    final_J: chex.Array
    feasible: chex.Array
    normalised_reward: chex.Array


def compact(state: State) -> Compact:
    return Compact(index=state.index, step=state.step, target=state.target, path=state.path, J=state.J)


def expand(env: AssignmentEnv, c: Compact) -> State:
    """The full state of a compact one (one state; vmap it)."""
    return env.reset_state(c.index).replace(step=c.step, target=c.target, path=c.path, J=c.J)


def observe(env: AssignmentEnv, c: Compact) -> Observation:
    """Observations ``[B, ...]`` of compact states ``[B]``: the same as the environment gave when acting."""
    return jax.vmap(lambda x: env.observe(expand(env, x)))(c)


def n_step_windows(rewards: chex.Array, n: int, gamma: float) -> tuple[chex.Array, chex.Array, chex.Array, chex.Array]:
    """n-step sums of the rewards ``[T, E]`` of whole episodes (``T`` steps each).

    Returns ``reward [T, E]``, ``discount [T]`` (``gamma^k``), ``terminal [T]`` and ``offset [T]`` (``k``).
    """
    t_len = rewards.shape[0]
    t = jnp.arange(t_len)
    k = jnp.minimum(n, t_len - t)  # [T] steps in each window
    padded = jnp.concatenate([rewards, jnp.zeros((n,) + rewards.shape[1:], rewards.dtype)], 0)
    total = jnp.zeros_like(rewards)
    for j in range(n):  # n is small and static
        total = total + (gamma ** j) * padded[j:j + t_len] * (j < k)[:, None]
    return total, jnp.asarray(gamma, jnp.float32) ** k, t + k == t_len, k


def collect_episodes(env: AssignmentEnv, act: Callable, key: chex.PRNGKey, index: chex.Array, n_step: int,
                     gamma: float) -> tuple[Transition, EpisodeStats, chex.Array]:
    """One whole episode in each environment of scenarios ``index [E]``.

    ``act(key, obs) -> action [E]`` chooses among legal actions (``obs.action_mask``). Returns the ``N * E``
    n-step transitions (time-major, flattened), the episodes' stats, and the actions ``[N, E]`` taken with
    the masks they were taken under (``[N, E, 1 + K L]``) for checks.
    """
    states = jax.vmap(env.reset_state)(index)

    def body(states, k):
        obs = jax.vmap(env.observe)(states)
        action = act(k, obs)
        new, reward, _, info = jax.vmap(env.step_state)(states, action)
        return new, (compact(states), action, reward, info.figures, obs.action_mask)

    final, (seq, actions, rewards, figs, masks) = jax.lax.scan(body, states, jax.random.split(key, env.N))
    total, discount, terminal, k = n_step_windows(rewards, n_step, gamma)
    # States at times 0..N (the last one final); the window of step t ends at t + k.
    all_states = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b[None]], 0), seq, compact(final))
    nxt = jax.tree_util.tree_map(lambda x: x[jnp.arange(env.N) + k], all_states)
    e = index.shape[0]
    trans = Transition(state=seq, action=actions, reward=total,
                       discount=jnp.broadcast_to(discount[:, None], (env.N, e)),
                       terminal=jnp.broadcast_to(terminal[:, None], (env.N, e)), next_state=nxt)
    flat = jax.tree_util.tree_map(lambda x: x.reshape((env.N * e,) + x.shape[2:]), trans)
    last = jax.tree_util.tree_map(lambda x: x[-1], figs)
    stats = EpisodeStats(ret=rewards.sum(0), final_J=last.J, feasible=last.feasible,
                         normalised_reward=normalised_reward(env.data, index, last.J))
    return flat, stats, (actions, masks)


def gather(cfg, env: AssignmentEnv, act: Callable, k_index: chex.PRNGKey, k_roll: chex.PRNGKey, buffer, state,
           update: chex.Array, n_step: int):
    """One update's experience: one episode in each of ``cfg.num_envs`` environments, from scenarios drawn
    uniformly, written into the buffer. Returns ``(buffer state, EpisodeStats, learn)``, ``learn`` telling
    whether ``cfg.learning_starts`` environment steps have been taken once this update's are counted."""
    index = jax.random.randint(k_index, (cfg.num_envs,), 0, env.data.num_scenarios)
    trans, stats, _ = collect_episodes(env, act, k_roll, index, n_step, cfg.gamma)
    learn = (update + 1) * cfg.num_envs * env.N >= cfg.learning_starts
    return buffer.add(state, trans), stats, learn


def first_observation(env: AssignmentEnv) -> Observation:
    """The first observation of scenario 0 with a batch axis of 1 (to initialise networks)."""
    _, obs = env.reset_to(jnp.zeros((), jnp.int32))
    return jax.tree_util.tree_map(lambda x: x[None], obs)


# --------------------------------------------------------------------------------------------- the buffer
def make_buffer(capacity: int, batch_size: int, prioritised: bool, priority_exponent: float = 0.5):
    """A flashbax item buffer of transitions on the device: ``init(example)``, ``add(state, batch [B])``,
    ``sample(state, key)`` (``.experience``; prioritised: also ``.indices``, ``.probabilities``) and, when
    prioritised, ``set_priorities(state, indices, priorities)`` (flashbax raises them to the exponent itself:
    pass ``|delta|``). New items get the largest priority seen so far."""
    import flashbax as fbx

    if prioritised:
        return fbx.make_prioritised_item_buffer(max_length=capacity, min_length=batch_size,
                                                sample_batch_size=batch_size, add_batches=True,
                                                priority_exponent=priority_exponent, device="cpu")
    return fbx.make_item_buffer(max_length=capacity, min_length=batch_size, sample_batch_size=batch_size,
                                add_batches=True)


def buffer_size(state) -> chex.Array:
    """Items stored in a flashbax item buffer's state."""
    cap = jax.tree_util.tree_leaves(state.experience)[0].shape[1]
    return jnp.where(state.is_full, cap, state.current_index)


def example_transition(n_units: int) -> Transition:
    """One zero transition (the buffer's item layout) for ``N = n_units``."""
    c = Compact(index=jnp.zeros((), jnp.int32), step=jnp.zeros((), jnp.int32),
                target=jnp.zeros((n_units,), jnp.int32), path=jnp.zeros((n_units,), jnp.int32),
                J=jnp.zeros((), jnp.float32))
    return Transition(state=c, action=jnp.zeros((), jnp.int32), reward=jnp.zeros(()), discount=jnp.zeros(()),
                      terminal=jnp.zeros((), bool), next_state=c)


def episode_metrics(update: chex.Array, steps_per_update: int, stats: EpisodeStats) -> dict:
    """The columns every off-policy algorithm logs first, from the update's episodes."""
    return {"update": update, "env_steps": update * steps_per_update, "episodes": jnp.asarray(stats.ret.shape[0]),
            "mean_return": stats.ret.mean(), "mean_final_J": stats.final_J.mean(),
            "feasible_share": stats.feasible.mean().astype(jnp.float32),
            "normalised_reward": mean_where(stats.normalised_reward, jnp.ones_like(stats.feasible))}


def probe_observations(env, buffer, buffer_state, key: chex.PRNGKey):
    """Observations of one minibatch of states drawn from the buffer: what the plasticity diagnostics read."""
    return observe(env, buffer.sample(buffer_state, key).experience.state)


def strong(tree):
    """Every leaf with a strong dtype. flashbax's buffer state holds weakly typed scalars, and the state an
    update returns holds strong ones; without this, the second call of a compiled update would compile anew."""
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=jnp.asarray(x).dtype), tree)


def gate(flag: chex.Array, new, old):
    """``new`` where ``flag`` (a traced bool) else ``old``, leaf by leaf (learning starts after warm-up)."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(flag, a, b), new, old)


# --------------------------------------------------------------------------------------------- masked maths
def masked_log_softmax(logits: chex.Array, mask: chex.Array) -> chex.Array:
    """``log pi`` over legal actions; ``-inf``-free: illegal entries are 0 and must be masked by the caller."""
    x = jnp.where(mask, logits, -jnp.inf)
    out = x - jax.nn.logsumexp(x, -1, keepdims=True)
    return jnp.where(mask, out, 0.0)


def masked_entropy(logp: chex.Array, mask: chex.Array) -> chex.Array:
    """``-sum_a pi log pi`` over legal actions (``where``, never ``0 * -inf``)."""
    return -jnp.sum(jnp.where(mask, jnp.exp(logp) * logp, 0.0), -1)


def masked_argmax(values: chex.Array, mask: chex.Array) -> chex.Array:
    return jnp.argmax(jnp.where(mask, values, -jnp.inf), -1)
