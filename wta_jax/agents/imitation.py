"""Imitation of exact plans: the policy's network learns the exact solver's action at every step of its plans
(behaviour cloning), as one jitted scan over gradient steps.

The exact solver (:mod:`wta_jax.solvers.exact`) plans every scenario of up to 12 units; replayed in the
environment's unit order, an optimal plan is a trajectory of ``N`` observations and the actions that build it.
Cloning those trajectories turns the RL policy's near-optimal plans into nearer ones for the sizes the solver
reaches (and, through the size-independent network, for the others), and is cheap: ``N x S`` supervised rows.

One gradient step, for each family's trajectories ``[N, S_f, ...]``: a minibatch of ``batch`` scenarios, the
network run along each trajectory (:func:`~wta_jax.agents.networks.sequence_pass`, as in GSPPO's loss), and the loss

    cross-entropy of the expert's action under the masked policy  +  value_coef * (value - (J_now - J*))^2

(the critic predicts the return to go, ``J_now - J_final``; along an optimal plan ``J_final = J*``), summed over
the families. Optimal plans are not unique, so the cross-entropy stays well above 0 even when the policy's
greedy plans are optimal.

**The policy's own states (DAgger, Ross et al. 2011).** Cloning shows the policy only states on optimal
plans; once its greedy plan leaves one, it is in states it never learned from, and its errors compound.
:func:`completion_labels` labels the states the policy itself reaches: at each step of its plan, the action the
best completion of the plan so far takes (:func:`wta_jax.solvers.exact.solve_exact` with the prefix fixed).
:func:`policy_trajectories` replays the policy's plans with those labels; trained on beside the expert's
trajectories (each a family of :func:`make_imitation`), the policy learns to recover from its own mistakes.

Example:
    >>> actions = expert_actions(target, path, env.L)                     # doctest: +SKIP
    >>> traj = expert_trajectories(env, jnp.arange(S), actions)           # doctest: +SKIP
    >>> train = make_imitation(net, optax.adam(3e-4), [traj], batch=256)  # doctest: +SKIP
    >>> params, opt_state, metrics = jax.jit(train, static_argnums=3)(params, opt_state, key, 500)  # doctest: +SKIP
"""
from __future__ import annotations

from typing import Callable, NamedTuple, Sequence

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax

from wta_jax.agents.networks import sequence_pass
from wta_jax.agents.replay import masked_log_softmax
from wta_jax.env import AssignmentEnv, Observation

METRICS = ("loss", "cross_entropy", "value_loss", "accuracy")


class Trajectories(NamedTuple):
    """Expert trajectories of ``S`` scenarios, time-major: ``obs [N, S, ...]``, ``action [N, S]``,
    ``final_J [S]`` (the environment's ``J`` of the finished plan: ``J*`` where the plan is optimal)."""

    obs: Observation
    action: chex.Array
    final_J: chex.Array


def expert_actions(target: np.ndarray, path: np.ndarray, num_paths: int) -> np.ndarray:
    """The environment's actions ``[S, N]`` of plans ``target, path [S, N]``: 0 for the reserve (target -1),
    ``1 + target * L + path`` otherwise."""
    target, path = np.asarray(target), np.asarray(path)
    return np.where(target >= 0, 1 + target * num_paths + path, 0).astype(np.int32)


def completion_labels(env_data, p, target: np.ndarray, path: np.ndarray, num_paths: int,
                      optimum: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
                      progress: str | None = None, rtol: float = 1e-6
                      ) -> tuple[np.ndarray, np.ndarray, int]:
    """The expert's action at every state of the plans ``target, path [S, N]`` (unit ``i`` decided at step ``i``):
    ``(labels [S, N], ok [S], solves)``.

    ``labels[s, i]`` is the plan's own action where that action still allows a best completion of the plan's
    first ``i`` decisions (within ``rtol`` of its ``J``: optimal plans are often not unique, and a label that
    swaps one optimal action for another would only teach noise), else the action (as :func:`expert_actions`)
    of unit ``i`` in a best completion. ``ok[s]`` is False where the plan decides in a state that no feasible
    completion follows (the labels from there on are the plan's own: use ``ok`` to drop such rows); a plan
    whose last action alone makes it infeasible keeps ``ok`` (every state it decides in has its label).
    ``optimum``: the scenarios' known optimal plans and their ``J``, ``(target, path [S, N], J [S])`` (a best
    completion of the empty prefix), saving one solve each. The solver runs once per step where the plan's
    action differs from its current best completion's (the best completion with that action fixed serves the
    next step too).
    ``progress``: a label for a progress line on stderr (as :func:`wta_jax.solvers.solve`'s), or None.
    """
    from wta_jax.preprocessing.progress import Progress
    from wta_jax.solvers import _numpy_scenario
    from wta_jax.solvers.exact import solve_exact

    target, path = np.asarray(target), np.asarray(path)
    own = expert_actions(target, path, num_paths)
    labels, ok, solves = own.copy(), np.ones(len(target), bool), 0
    bar = Progress(len(target), progress, unit="scen") if progress else None

    def encoded(plan):  # a solver's (target, path, J) as (actions [N], J); None stays None
        return None if plan is None else (expert_actions(plan[0], plan[1], num_paths), float(plan[2]))

    for s in range(len(target)):
        d = _numpy_scenario(env_data, s)
        if optimum is None:
            best = encoded(solve_exact(d, p))
            solves += 1
        else:
            best = encoded((optimum[0][s], optimum[1][s], optimum[2][s]))
        for i in range(target.shape[1]):
            if best is None:
                ok[s] = False
                break
            if best[0][i] == own[s, i]:
                continue
            labels[s, i] = best[0][i]
            nxt = encoded(solve_exact(d, p, (target[s, :i + 1], path[s, :i + 1])))  # the plan's own action fixed
            solves += 1
            if nxt is not None and nxt[1] <= best[1] + rtol * abs(best[1]):
                labels[s, i] = own[s, i]  # a tie: the plan's action is as good
            best = nxt
        if bar is not None:
            bar.update()
    return labels, ok, solves


def policy_trajectories(env: AssignmentEnv, index: chex.Array, actions: chex.Array, labels: chex.Array
                        ) -> Trajectories:
    """The policy's own plans ``actions [S, N]`` replayed in scenarios ``index [S]``, each step labelled with
    the expert's action there (``labels [S, N]``, :func:`completion_labels`); ``final_J`` is the policy's plan's,
    so the critic learns the policy's own return to go. Raises ``ValueError`` where an action or a label is
    illegal in the state it belongs to."""
    own = _checked_replay(jax.jit(lambda i, a: replay_plans(env, i, a)), index, actions)
    traj = own._replace(action=jnp.asarray(labels, jnp.int32).T)
    _check_legal(traj.obs.action_mask, traj.action, "labels")
    return traj


def replay_plans(env: AssignmentEnv, index: chex.Array, actions: chex.Array) -> Trajectories:
    """The trajectories of ``actions [S, N]`` replayed in scenarios ``index [S]`` (pure, jittable; unchecked:
    see :func:`expert_trajectories`)."""

    def one(i, a):
        def body(s, ai):
            obs = env.observe(s)
            s2, _, _, _ = env.step_state(s, ai)
            return s2, obs

        final, obs = jax.lax.scan(body, env.reset_state(i), a)
        return obs, final.J

    obs, final_J = jax.vmap(one)(index, actions)
    return Trajectories(obs=jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 0, 1), obs), action=actions.T,
                        final_J=final_J)


def sample_expert(env: AssignmentEnv, expert_action: chex.Array, key: chex.PRNGKey, batch: int) -> Trajectories:
    """The replayed exact plans of ``batch`` scenarios drawn uniformly, with replacement, among those of
    ``expert_action [S, N]`` (:attr:`wta_jax.env.EnvData.expert_action`) that hold one (rows of -1 do not)."""
    known = (expert_action[:, 0] >= 0).astype(jnp.float32)
    index = jax.random.choice(key, known.shape[0], (batch,), p=known / jnp.maximum(known.sum(), 1.0))
    return replay_plans(env, index, expert_action[index])


def expert_trajectories(env: AssignmentEnv, index: chex.Array, actions: chex.Array) -> Trajectories:
    """Replay ``actions [S, N]`` in scenarios ``index [S]``; raises ``ValueError`` if any action is out of range
    or illegal where it is taken (the environment would take the reserve instead, and a plan that does not fit
    the scenarios would teach wrong actions silently)."""
    return _checked_replay(jax.jit(lambda i, a: replay_plans(env, i, a)), index, actions)


def _checked_replay(replay: Callable, index, actions) -> Trajectories:
    """``replay(index, actions)``, raising ``ValueError`` where an action is out of range or illegal."""
    traj = replay(jnp.asarray(index), jnp.asarray(actions))
    _check_legal(traj.obs.action_mask, traj.action, "expert actions")
    return traj


def _check_legal(action_mask: chex.Array, action: chex.Array, what: str) -> None:
    """Raise ``ValueError`` unless every ``action [N, S]`` is in range and legal under ``action_mask [N, S, A]``."""
    n_actions = action_mask.shape[-1]
    in_range = (action >= 0) & (action < n_actions)
    legal = in_range & jnp.take_along_axis(action_mask, jnp.clip(action, 0, n_actions - 1)[..., None], -1)[..., 0]
    if not bool(legal.all()):
        n_bad = int((~legal).sum())
        raise ValueError(f"{n_bad} {what} are illegal in the environment where they are taken; the plans "
                         f"do not belong to these scenarios")


def check_expert_actions(env: AssignmentEnv, expert_action: np.ndarray, chunk: int = 1024) -> None:
    """Raise ``ValueError`` unless every known plan of ``expert_action [S, N]`` (rows of -1: none) is legal
    where it is taken in ``env`` (as :func:`expert_trajectories` checks, in chunks of ``chunk`` scenarios)."""
    expert_action = np.asarray(expert_action)
    known = np.flatnonzero(expert_action[:, 0] >= 0)
    if known.size == 0:
        raise ValueError("no scenario of the training set has an exact plan to imitate")
    replay = jax.jit(lambda i, a: replay_plans(env, i, a))  # one program for every full chunk
    for start in range(0, known.size, chunk):
        index = known[start:start + chunk]
        _checked_replay(replay, index, expert_action[index])


def imitation_loss(net, params, traj: Trajectories, value_coef: float = 0.5):
    """``(loss, (cross_entropy, value_loss, accuracy))`` of ``net`` along trajectories ``[N, B, ...]``."""
    obs, action = traj.obs, traj.action
    n, b = action.shape
    reset = jnp.zeros((n, b), bool).at[0].set(True)
    logits, value = sequence_pass(net, params, net.initial_carry(b), obs, reset)
    logp = masked_log_softmax(logits, obs.action_mask)
    ce = -jnp.take_along_axis(logp, action[..., None], -1)[..., 0].mean()
    v_loss = jnp.mean((value - (obs.J_now - traj.final_J[None])) ** 2)
    accuracy = (jnp.argmax(logits, -1) == action).mean()
    return ce + value_coef * v_loss, (ce, v_loss, accuracy)


def make_imitation(net, tx: optax.GradientTransformation, data: Sequence[Trajectories], batch: int = 256,
                   value_coef: float = 0.5) -> Callable:
    """``train(params, opt_state, key, steps) -> (params, opt_state, metrics)``, ``metrics[name] [steps]``
    (:data:`METRICS`): ``steps`` gradient steps in one ``lax.scan`` (jit it with ``steps`` static), each on a
    minibatch of ``min(batch, S_f)`` scenarios drawn without replacement from every family ``f`` of ``data``."""

    def loss(params, key):
        total, parts = 0.0, jnp.zeros(3)
        for f, traj in enumerate(data):  # families differ in shape: a static loop
            s = traj.action.shape[1]
            pick = jax.random.choice(jax.random.fold_in(key, f), s, (min(batch, s),), replace=False)
            mb = jax.tree_util.tree_map(lambda x: x[:, pick] if x.ndim > 1 else x[pick], traj)
            l_f, aux = imitation_loss(net, params, mb, value_coef)
            total, parts = total + l_f, parts + jnp.stack(aux) / len(data)
        return total, parts

    def train(params, opt_state, key, steps: int):
        def step(carry, k):
            params, opt_state = carry
            (l, parts), grads = jax.value_and_grad(loss, has_aux=True)(params, k)
            updates, opt_state = tx.update(grads, opt_state, params)
            return (optax.apply_updates(params, updates), opt_state), jnp.concatenate([l[None], parts])

        (params, opt_state), rows = jax.lax.scan(step, (params, opt_state), jax.random.split(key, steps))
        return params, opt_state, {name: rows[:, i] for i, name in enumerate(METRICS)}

    return train
