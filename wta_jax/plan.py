"""Decoding a trained policy into plans: greedy, or the best of sampled rollouts; batched over scenarios.

Planning takes exported parameters (:mod:`wta_jax.policy`), not training state.

Example:
    >>> policy = load_policy("checkpoints/run/params.msgpack")          # doctest: +SKIP
    >>> target, path = plan_set(policy, env_data, samples=64, key=key)  # doctest: +SKIP
"""
from __future__ import annotations

import dataclasses
import functools
import time

import chex
import jax
import jax.numpy as jnp
import numpy as np

from wta_jax.env import EnvData
from wta_jax.guard import has_open_steps, step_segments
from wta_jax.model import score_plans
from wta_jax.agents.networks import NEG_INF
from wta_jax.params import Params
from wta_jax.compile_cache import note_compiled
from wta_jax.rounds import first_round_cost, while_time_left
from wta_jax.agents.base import CommonConfig
from wta_jax.policy import Policy

PLAN_BATCH = 512  # rollouts per compiled planning call (see plan_set)
POLISH_BATCH = 256  # scenarios per compiled polishing (or repair) call
# Guarded rollouts of at least this many episodes run in a few scans (rollout_policy): about twice as fast, and
# about twice as long to compile, so smaller batches (a user's few scenarios, the tests) keep one scan.
SEGMENTED_FROM = 64



SAMPLING = ("target", "joint")
# Of the target branch; chosen for the shipped policy on validation sets (docs/measurements.md).
SAMPLE_TEMPERATURE = 2.0


def sample_action(key: chex.PRNGKey, logits: chex.Array, num_paths: int, temperature: float,
                  sampling: str = "target") -> chex.Array:
    """Draw actions from masked policy logits ``[B, 1 + K L]``; masked actions stay impossible.

    * ``"target"``: the paper's two-branch action with the target branch sampled and the path branch greedy:
      reserve or a target is drawn from the policy's marginal over them (``logsumexp`` over each target's
      paths) at ``temperature``, then that target's most likely path is taken. Diversity goes into the
      combinatorial choice (who goes where), not into near-equivalent paths.
    * ``"joint"``: the flattened action drawn from ``softmax(logits / temperature)``.

    Example:
        >>> logits = jnp.array([[0.0, 2.0, 1.0, -1e9, -1e9]])  # reserve, target 0 by paths 0 and 1, target 1 masked
        >>> int(sample_action(jax.random.PRNGKey(0), logits, num_paths=2, temperature=1e-3)[0])
        1
    """
    # Masked logits are NEG_INF (finite): keep them impossible at any temperature.
    scaled = lambda x: jnp.where(x > NEG_INF / 2, x / temperature, -jnp.inf)  # noqa: E731
    if sampling == "joint":
        return jax.random.categorical(key, scaled(logits))
    if sampling != "target":
        raise ValueError(f"unknown sampling {sampling!r}; choose one of {', '.join(SAMPLING)}")
    b = logits.shape[0]
    opt = logits[:, 1:].reshape(b, -1, num_paths)  # [B, K, L]
    branch = jnp.concatenate([logits[:, :1], jax.nn.logsumexp(opt, -1)], -1)  # [B, 1 + K]: reserve, targets
    choice = jax.random.categorical(key, scaled(branch))
    best_path = jnp.take_along_axis(jnp.argmax(opt, -1), jnp.maximum(choice - 1, 0)[:, None], 1)[:, 0]
    return jnp.where(choice == 0, 0, 1 + (choice - 1) * num_paths + best_path)


def rollout_policy(policy: Policy, p: Params, data: EnvData, index: chex.Array, key: chex.PRNGKey,
                   greedy: bool, temperature: float = 1.0, sampling: str = "target",
                   guard: bool = False, segmented: bool | None = None) -> tuple[chex.Array, chex.Array]:
    """Episodes on scenarios ``index [B]`` with the policy in its own environment (the one it was trained in,
    :meth:`CommonConfig.policy_env` of the model constants ``p``): ``target, path [B, N]``.

    Greedy episodes take the most likely action; sampled ones draw by :func:`sample_action`. ``guard`` drops
    the actions after which the plan can no longer be feasible (:meth:`AssignmentEnv.guarded_mask`) from the
    choice; the policy's inputs are unchanged. ``segmented`` (default: guarded batches of at least
    :data:`SEGMENTED_FROM`): the steps run in a few scans (:func:`wta_jax.guard.step_segments`), so that the
    guard's exact endgame looks only at the units still to come (on s1 a fifth of the work of one scan); the
    plans are the same either way.
    """
    env = policy.config.policy_env(p, data)
    net = policy.network
    b = index.shape[0]
    states = jax.vmap(env.reset_state)(index)
    obs = jax.vmap(env.observe)(states)

    def body(carry, xs, remaining=None):
        states, obs, h = carry
        k, t = xs
        h, logits, _ = net.apply(policy.params, h, obs, jnp.full((b,), t == 0))
        if guard:
            mask = jax.vmap(functools.partial(env.guarded_mask, remaining=remaining))(states)
            logits = jnp.where(mask, logits, NEG_INF)
        action = jnp.argmax(logits, -1) if greedy else sample_action(k, logits, env.L, temperature, sampling)
        states, _, _, _ = jax.vmap(env.step_state)(states, action)
        return (states, jax.vmap(env.observe)(states), h), None

    carry, keys, steps = (states, obs, net.initial_carry(b)), jax.random.split(key, env.N), jnp.arange(env.N)
    # One scan, or (guarded) a scan per run of steps that share the guard's static window.
    if segmented is None:
        segmented = guard and b >= SEGMENTED_FROM
    for start, stop, remaining in step_segments(env.N, env.K) if segmented else [(0, env.N, None)]:
        carry, _ = jax.lax.scan(functools.partial(body, remaining=remaining), carry,
                                (keys[start:stop], steps[start:stop]))
    return carry[0].target, carry[0].path


@functools.partial(jax.jit, static_argnums=(0, 1, 5, 6))
def greedy_batch(policy_cfg: CommonConfig, p: Params, params, data: EnvData, index, guard: bool,
                 segmented: bool | None = None):
    """Greedy plans ``target, path [B, N]`` of scenarios ``index [B]`` and whether each is feasible ``[B]``;
    ``guard``: the cover guard on every episode (:func:`plan_set` re-runs with it only the plans that end
    infeasible, where the episode has steps before the guard's exact endgame);
    ``segmented``: as :func:`rollout_policy`'s."""
    t, q = rollout_policy(Policy(policy_cfg, params), p, data, index, jax.random.PRNGKey(0), greedy=True,
                          guard=guard, segmented=segmented)
    return t, q, _figures(p, data, index, t[:, None], q[:, None]).feasible[:, 0]


ORDERS = ("type", "any")
_UNIT_AXIS = {"scen": ("unit_type", "unit_mask", "path_valid", "dis", "cong", "exposed", "danger"),
              "der": ("Z", "Df", "Im", "c", "allowed", "m", "web", "Pdes", "Ele", "de")}


def unit_orders(key: chex.PRNGKey, unit_type: chex.Array, unit_mask: chex.Array, count: int,
                orders: str = "type") -> chex.Array:
    """``count`` orders of the units of each scenario, ``[B, count, N]`` (``unit_type, unit_mask [B, N]``).

    Order 0 is the set's own order; the others are uniform random permutations of the real units --
    ``"type"``: within each unit type, the types in the order zh, hq, zj, bz (the order every family's
    scenarios come in, so the policy's training order); ``"any"``: across types. Padded units stay last.
    """
    b, n = unit_type.shape
    u = jax.random.uniform(key, (b, count, n))
    rank = (unit_type[:, None, :] + u) if orders == "type" else u
    rank = jnp.where(unit_mask[:, None, :], rank, 10.0 + jnp.arange(n))  # padding last, in its own order
    perm = jnp.argsort(rank, axis=-1).astype(jnp.int32)
    return perm.at[:, 0].set(jnp.arange(n, dtype=jnp.int32))


def reorder_units(data: EnvData, index: chex.Array, perm: chex.Array) -> EnvData:
    """Scenarios ``index [B]`` of the set, each with its units in the order ``perm [B, N]``: a set of ``B``
    (unit ``i`` of the new scenario ``b`` is unit ``perm[b, i]`` of the old). ``J`` does not depend on the order;
    the environment assigns units in it."""

    def take(tree, axis_names):
        out = {}
        for name in (f.name for f in dataclasses.fields(tree)):
            x = getattr(tree, name)[index]
            if name in axis_names:
                x = jax.vmap(lambda a, p_: a[p_])(x, perm)
            out[name] = x
        return tree.replace(**out)

    return EnvData(scen=take(data.scen, _UNIT_AXIS["scen"]), der=take(data.der, _UNIT_AXIS["der"]),
                   later=jax.vmap(lambda a, p_: a[p_])(data.later[index], perm), J_opt=data.J_opt[index],
                   option_order=data.option_order)


def _to_set_order(x: chex.Array, perm: chex.Array) -> chex.Array:
    """A plan's ``[B, N]`` array in the units' order ``perm [B, N]`` back in the set's order."""
    return jax.vmap(lambda v, p_: jnp.zeros_like(v).at[p_].set(v))(x, perm)


def _scenario(data: EnvData, i: chex.Array):
    """Scenario ``i`` of the set: ``(Scenario, Derived)``."""
    return jax.tree_util.tree_map(lambda x: x[i], data.scen), jax.tree_util.tree_map(lambda x: x[i], data.der)


def _figures(p: Params, data: EnvData, index, target, path):
    """Figures of plans ``target, path [B, P, N]`` of scenarios ``index [B]`` (scored with ``p``): ``[B, P]``."""
    return jax.vmap(lambda i, tt, qq: score_plans(*_scenario(data, i), p, tt, qq))(index, target, path)


def _pick_best(p: Params, data: EnvData, index, ts, qs):
    """The best (feasible first, then lowest ``J``) of plans ``ts, qs [B, P, N]``; the first wins ties."""
    b = ts.shape[0]
    f = _figures(p, data, index, ts, qs)
    best = jnp.argmin(f.J + jnp.where(f.feasible, 0.0, 1e6), -1)
    return ts[jnp.arange(b), best], qs[jnp.arange(b), best]


def _rollouts(policy: Policy, p: Params, data: EnvData, index, key, greedy: bool, temperature: float,
              sampling: str, orders: str | None):
    """One rollout per entry of ``index [R]``, in the set's unit order (``orders=None``) or in a random
    order of :func:`unit_orders` each; plans in the set's order, ``[R, N]``."""
    if orders is None:
        return rollout_policy(policy, p, data, index, key, greedy=greedy, temperature=temperature,
                              sampling=sampling)
    k_order, k_roll = jax.random.split(key)
    perm = unit_orders(k_order, data.scen.unit_type[index], data.scen.unit_mask[index], 2, orders)[:, 1]
    return _rollouts_in_order(policy, p, data, index, perm, k_roll, greedy, temperature, sampling)


def _rollouts_in_order(policy: Policy, p: Params, data: EnvData, index, perm, key, greedy: bool,
                       temperature: float = 1.0, sampling: str = "target"):
    """One rollout per entry of ``index [R]`` with its units in the order ``perm [R, N]``; plans in the set's
    order, ``[R, N]``."""
    t, q = rollout_policy(policy, p, reorder_units(data, index, perm), jnp.arange(index.shape[0]), key,
                          greedy=greedy, temperature=temperature, sampling=sampling)
    return _to_set_order(t, perm), _to_set_order(q, perm)


@functools.partial(jax.jit, static_argnums=(0, 1, 4, 9, 10, 11))
def _best_of_samples(policy_cfg: CommonConfig, p: Params, params, data: EnvData, samples: int, index, key,
                     target, path, temperature: float, sampling: str, orders: str | None = None):
    """The best (feasible first, then lowest ``J``) of the plans ``target, path [B, N]`` and ``samples``
    rollouts drawn per scenario (each in a random unit order where ``orders`` is given); the given plan wins
    ties."""
    b, n = target.shape
    ts, qs = _rollouts(Policy(policy_cfg, params), p, data, jnp.repeat(index, samples), key, False, temperature,
                       sampling, orders)
    ts = jnp.concatenate([target[:, None], ts.reshape(b, samples, n)], 1)  # the given plan is candidate 0
    qs = jnp.concatenate([path[:, None], qs.reshape(b, samples, n)], 1)
    return _pick_best(p, data, index, ts, qs)


@functools.partial(jax.jit, static_argnums=(0, 1, 4, 6))
def _best_of_starts(policy_cfg: CommonConfig, p: Params, params, data: EnvData, starts: int, index, orders: str,
                    key, target, path):
    """Multi-start: the best of the plans ``target, path [B, N]`` and greedy plans in ``starts - 1`` other
    unit orders per scenario (:func:`unit_orders`); the given plan wins ties."""
    b, n = target.shape
    perm = unit_orders(key, data.scen.unit_type[index], data.scen.unit_mask[index], starts, orders)[:, 1:]
    perm = perm.reshape(b * (starts - 1), n)
    t, q = _rollouts_in_order(Policy(policy_cfg, params), p, data, jnp.repeat(index, starts - 1), perm, key, True)
    ts = jnp.concatenate([target[:, None], t.reshape(b, starts - 1, n)], 1)
    qs = jnp.concatenate([path[:, None], q.reshape(b, starts - 1, n)], 1)
    return _pick_best(p, data, index, ts, qs)


@functools.partial(jax.jit, static_argnums=0)
def _repair_batch(p: Params, data: EnvData, index, target, path):
    from wta_jax.solvers.search import descent

    return jax.vmap(lambda i, t, q: descent(*_scenario(data, i), p, t, q, repair=True))(index, target, path)


def padded_size(n: int) -> int:
    """The least of ``1, 2, 3, 4, 6, 8, 12, 16, 24, ...`` (powers of two and 1.5 times them) at least ``n``: a
    batch padded to it wastes at most a third, from about twice as many compiled sizes as powers of two.

    Example:
        >>> [padded_size(n) for n in (1, 3, 5, 7, 82, 97)]
        [1, 3, 6, 8, 96, 128]
    """
    size = 1 << max(0, int(np.ceil(np.log2(max(n, 1)))))
    return size * 3 // 4 if size >= 4 and size * 3 // 4 >= n else size


def _guarded_greedy(policy: Policy, p: Params, data: EnvData, index: np.ndarray, target: np.ndarray,
                    path: np.ndarray, feasible: np.ndarray, batch: int = PLAN_BATCH) -> None:
    """Replace, in place, the infeasible greedy plans by guarded greedy plans (:func:`plan_set` does so where
    the episode has steps before the guard's exact endgame: s2, s4, s5).

    Where the whole episode is the guard's exact endgame (s1, s3) this is the same as guarding every episode:
    the guard is sound, so along a plan that ends feasible it never dropped the action the policy took, and
    argmax over fewer actions that still hold the argmax is the same action (the guard does not touch the
    policy's inputs). Before the endgame of longer episodes the guard also prefers certified actions (not
    sound, :meth:`~wta_jax.env.AssignmentEnv.guarded_mask`): a plan the policy made feasible on its own is
    kept as it is. Only the few infeasible plans are re-run, in batches of at most ``batch`` padded to
    :func:`padded_size` (few compiled sizes).
    """
    bad = np.flatnonzero(~feasible)
    for part in (bad[i:i + batch] for i in range(0, bad.size, batch)):
        size = padded_size(part.size)
        idx = np.concatenate([index[part], np.full(size - part.size, index[part[0]])])
        t, q, _ = greedy_batch(policy.config, p, policy.params, data, jnp.asarray(idx), True)
        target[part], path[part] = np.asarray(t)[:part.size], np.asarray(q)[:part.size]


# Polishing: iterated descent (wta_jax.solvers.search.iterated_descent), its budget tuned on validation sets
# (docs/design.md): 16 starts, then 8 chains x 8 kicks of 4 units each (larger kicks cost more time).
POLISH_CHAINS, POLISH_KICKS, POLISH_KICK = 8, 8, 4


def polish(p: Params, data: EnvData, index: chex.Array, target: chex.Array, path: chex.Array, key: chex.PRNGKey,
           kicks: int = POLISH_KICKS, chains: int = POLISH_CHAINS, seconds: float | None = None,
           kick: int = POLISH_KICK, min_rounds: int = 1, deadline: float | None = None,
           first_cost: float = 0.0) -> tuple[np.ndarray, np.ndarray, int]:
    """Local search from the plans ``target, path [B, N]`` of scenarios ``index [B]``, batched: iterated descent
    (:func:`wta_jax.solvers.search.iterated_set`: ``chains`` chains of ``kicks`` kicks of ``kick`` units,
    each followed by single-move descent).

    One round with ``seconds=None``; else rounds from the best plan so far while the time left of ``seconds``
    (for the whole batch) exceeds the last round's (the first ``min_rounds`` always run). A round never returns a
    plan worse than its start: it keeps the start unless it found a better one (feasible first, then lower
    ``J``). Returns ``(target, path, rounds)``. ``deadline`` and ``first_cost``: a wall-clock promise instead
    (:func:`wta_jax.rounds.while_time_left`).
    """
    from wta_jax.solvers.search import iterated_set

    def step(_, state):
        t, q, key = state
        key, k = jax.random.split(key)
        return (*iterated_set(p, data, index, jnp.asarray(t), jnp.asarray(q), k, chains, kicks, kick), key)

    (target, path, _), rounds = while_time_left(step, (target, path, key), seconds, min_rounds, deadline,
                                                first_cost)
    return np.asarray(target), np.asarray(path), rounds


def _per_batch(seconds: float | None, index: chex.Array) -> float | None:
    """A time per scenario as the time of a batch of scenarios ``index``."""
    return None if seconds is None else seconds * int(index.shape[0])


def program_key(kind: str, policy: Policy | None, data: EnvData, count: int, *static) -> str:
    """A name for one compiled planning program: its kind, the policy's network, the set's sizes, the batch
    and the static settings (for :func:`wta_jax.compile_cache.compiled_before`)."""
    net = "" if policy is None else f"{policy.config.algo}-{policy.config.hidden}"
    return ":".join(map(str, (kind, net, tuple(data.scen.path_valid.shape[1:]), count, *static)))


def plan_set(policy: Policy, p: Params, data: EnvData, samples: int = 0, key: chex.PRNGKey | None = None,
             batch: int = PLAN_BATCH, repair: bool = False, temperature: float = SAMPLE_TEMPERATURE,
             sampling: str = "target", guard: bool = True, starts: int = 1, orders: str = "any",
             polish_kicks: int = 0, polish_seconds: float | None = None, polish_chains: int = POLISH_CHAINS,
             sample_seconds: float | None = None, progress: str | None = None,
             wall_clock: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Plans for every scenario: greedy (``samples = 0``) or the best (feasible first, then lowest ``J``) of
    the greedy plan and ``samples`` rollouts drawn by :func:`sample_action` (``sampling``, ``temperature``).

    ``guard`` (default): greedy plans never take an action after which no feasible plan remains
    (:mod:`wta_jax.guard`; exact for s1, so every s1 greedy plan is feasible), and in longer episodes prefer
    those after which a covering completion is certain; there only the plans that end infeasible are re-run
    with it, so a plan the policy made feasible on its own stays as it is. Sampled rollouts are not
    guarded (their best already includes the guarded greedy plan).

    ``starts > 1`` (multi-start): also greedy plans in ``starts - 1`` other unit orders per scenario
    (:func:`unit_orders`, ``orders``: ``"type"`` or ``"any"``), keeping the best; with ``samples`` too, each
    sampled rollout then runs in a random order. ``polish_kicks`` (kicks per chain, one round) /
    ``polish_seconds`` (per scenario, rounds while time is left): local search from the best plan so far
    (:func:`polish`). Each stage keeps the best plan of the ones before, so
    none makes a plan worse. ``sample_seconds`` (per scenario, batched): rounds of the multi-start and sampling
    stages (``starts - 1`` new unit orders, then ``samples`` new rollouts) while the time is left, at least one
    (:func:`while_time_left`); without it, one round.

    ``batch`` rollouts go through one compiled call (the default fits a CPU's caches; docs/measurements.md).
    ``wall_clock=True`` makes ``sample_seconds`` and ``polish_seconds`` promises on the wall time of their
    stages, compilation included: each batch's rounds start only where they are expected to end within the
    batch's budget (:func:`wta_jax.rounds.while_time_left`'s ``deadline``; the first round of a stage, which
    compiles, is expected to cost :func:`wta_jax.rounds.first_round_cost` of the first greedy batch), so a
    budget shorter than a round keeps the plans of the stage before. The command line runs so.

    ``progress``: a label for a progress bar on stderr (scenarios through each stage, rate, ETA), shown once
    the planning has run for a few seconds; ``None``: silent.

    ``repair=True`` then passes every infeasible plan through single-move repair (violation first, stops as
    soon as the plan is feasible; feasible plans are untouched) -- the policy's plan, made feasible where a few
    single moves can.
    """
    if not temperature > 0:
        raise ValueError(f"the sampling temperature must be positive, not {temperature}")
    if sampling not in SAMPLING:
        raise ValueError(f"unknown sampling {sampling!r}; choose one of {', '.join(SAMPLING)}")
    if orders not in ORDERS:
        raise ValueError(f"unknown unit orders {orders!r}; choose one of {', '.join(ORDERS)}")
    if starts < 1 or samples < 0 or polish_kicks < 0 or polish_chains < 1:
        raise ValueError(f"starts >= 1, samples >= 0, polish_kicks >= 0 and polish_chains >= 1 are needed; got "
                         f"{starts}, {samples}, {polish_kicks}, {polish_chains}")
    if polish_seconds is not None and not polish_seconds > 0:
        raise ValueError(f"the polish time must be positive, not {polish_seconds}")
    if sample_seconds is not None and not sample_seconds > 0:
        raise ValueError(f"the sampling time must be positive, not {sample_seconds}")
    if sample_seconds is not None and starts == 1 and samples == 0:
        raise ValueError("a sampling time needs --samples or --starts to draw rounds of")
    if samples and not policy.config.stochastic:
        raise ValueError(f"a {policy.config.algo} network has no stochastic policy to sample from (its greedy "
                         f"plan takes the best legal action by Q); plan it greedily, with --starts for more plans")
    key = jax.random.PRNGKey(0) if key is None else key
    s = data.num_scenarios
    # Greedy plans of the whole set. Where every step is the guard's exact endgame (s1, s3) the guard runs on
    # every episode: the same plans as re-running those that end infeasible (_guarded_greedy), and now that the
    # guard costs a fraction of an episode, less time than re-running the quarter to half of them a trained
    # policy ends infeasible. Else one guarded re-run of those (in batches of their own).
    everywhere = guard and not has_open_steps(data.scen.unit_type.shape[1], data.scen.target_fp.shape[1])
    drawing, polishing = bool(starts > 1 or samples), bool(polish_kicks or polish_seconds or repair)
    bar = None
    if progress:
        from wta_jax.preprocessing.progress import Progress

        stages = "greedy" + (", draws" if drawing else "") + (", polish" if polishing else "")
        bar = Progress(s * (1 + drawing + polishing), f"{progress} ({stages})", unit="scen", delay=3.0)
    greedy = []
    g0 = time.perf_counter()
    for start in range(0, s, batch):
        greedy.append(greedy_batch(policy.config, p, policy.params, data, jnp.arange(start, min(start + batch, s)),
                                   everywhere))
        jax.block_until_ready(greedy[-1][0])
        if start == 0:
            g_first = time.perf_counter() - g0  # the first greedy batch, compile included
            start_key = program_key("greedy", policy, data, min(batch, s), guard)
        if bar is not None:
            bar.update(int(greedy[-1][0].shape[0]))
    target, path, ok = (np.concatenate([np.asarray(part) for part in parts]) for parts in zip(*greedy))
    if guard and not everywhere:
        _guarded_greedy(policy, p, data, np.arange(s), target, path, ok, batch)
    batch = max(1, batch // max(samples + starts - 1, 1))
    ts, qs = [], []
    drawn = polished = False  # whether a stage's round has run (compiled) in this call
    for start in range(0, s, batch):
        idx = jnp.arange(start, min(start + batch, s))
        key, k = jax.random.split(key)
        t, q = target[start:start + batch], path[start:start + batch]
        k_starts = jax.random.fold_in(k, 1)

        def draw(i, tq):
            """One round: greedy plans in ``starts - 1`` new unit orders, then ``samples`` new rollouts, keeping
            the best; round 0 uses the keys a single round always did, so plans without a time limit are
            unchanged."""
            t, q = map(jnp.asarray, tq)
            if starts > 1:
                t, q = _best_of_starts(policy.config, p, policy.params, data, starts, idx, orders,
                                       jax.random.fold_in(k_starts, i) if i else k_starts, t, q)
            if samples:
                t, q = _best_of_samples(policy.config, p, policy.params, data, samples, idx,
                                        jax.random.fold_in(k, 1000 + i) if i else k, t, q, float(temperature),
                                        sampling, orders if starts > 1 else None)
            return t, q

        if (starts > 1 or samples) and wall_clock and sample_seconds is not None:
            draw_key = program_key("draw", policy, data, int(idx.shape[0]), samples, starts, sampling, orders)
            (t, q), rounds = while_time_left(
                draw, (t, q), None, min_rounds=0, deadline=time.perf_counter() + _per_batch(sample_seconds, idx),
                first_cost=0.0 if drawn else first_round_cost(g_first, start_key, draw_key))
            note_compiled(start_key)
            if rounds:
                note_compiled(draw_key)
            drawn = drawn or rounds > 0
        elif starts > 1 or samples:
            (t, q), _ = while_time_left(draw, (t, q), _per_batch(sample_seconds, idx))
            if bar is not None:
                bar.update(int(idx.shape[0]))
        ts.append(np.asarray(t))
        qs.append(np.asarray(q))
    target, path = np.concatenate(ts), np.concatenate(qs)
    # Polish and repair work on one plan per scenario: batches of their own, larger than the rollouts' (the
    # rollouts' batch shrinks with the plans drawn per scenario; 8 s1 scenarios with 64 starts).
    for start in range(0, s, POLISH_BATCH):
        idx = jnp.arange(start, min(start + POLISH_BATCH, s))
        t, q = target[start:start + POLISH_BATCH], path[start:start + POLISH_BATCH]
        if (polish_kicks or polish_seconds) and wall_clock and polish_seconds is not None:
            polish_key = program_key("polish", None, data, int(idx.shape[0]), polish_kicks or POLISH_KICKS,
                                     polish_chains)
            t, q, rounds = polish(p, data, idx, t, q, jax.random.fold_in(key, start), polish_kicks or POLISH_KICKS,
                                  polish_chains, min_rounds=0,
                                  deadline=time.perf_counter() + _per_batch(polish_seconds, idx),
                                  first_cost=0.0 if polished else first_round_cost(g_first, start_key, polish_key))
            note_compiled(start_key)
            if rounds:
                note_compiled(polish_key)
            polished = polished or rounds > 0
        elif polish_kicks or polish_seconds:
            t, q, _ = polish(p, data, idx, t, q, jax.random.fold_in(key, start), polish_kicks or POLISH_KICKS,
                             polish_chains, _per_batch(polish_seconds, idx))
        if repair:
            t, q = _repair_batch(p, data, idx, jnp.asarray(t), jnp.asarray(q))
        target[start:start + POLISH_BATCH], path[start:start + POLISH_BATCH] = np.asarray(t), np.asarray(q)
        if bar is not None and polishing:
            bar.update(int(idx.shape[0]))
    if bar is not None:
        bar.close()
    return target, path
