"""Heuristics in JAX, vmapped over the scenarios of a set: greedy, random, repair, descent, iterated descent
and annealing.

All of them score plans with :func:`wta_jax.model.cost` (many plans per call), so the one definition of ``J``
decides everything. A plan is ``target [N]`` (-1 reserve) and ``path [N]``.
"""
from __future__ import annotations

import functools

import chex
import jax
import jax.numpy as jnp

from wta_jax.env import AssignmentEnv, EnvData
from wta_jax.model import Derived, Scenario, cost, move_figures
from wta_jax.params import Params

REPAIR_WEIGHT = 1e4  # while repairing, a unit of violation outweighs any achievable change of J
# Units moved by one kick of iterated descent by default (`wta solve --method ils`, the anytime table's
# "iterated descent" rows; untuned). The policy's polish uses 4, tuned on validation sets (plan.POLISH_KICK).
KICK = 3


def rollout(env: AssignmentEnv, index: chex.Array, key: chex.PRNGKey, mode: str) -> tuple[chex.Array, chex.Array]:
    """One episode on scenario ``index``: ``mode='greedy'`` takes the legal action that lowers ``J`` of the
    partial plan most (reserve counts as 0); ``mode='random'`` a uniform legal action."""
    state, obs = env.reset_to(index)

    def body(carry, k):
        state, obs = carry
        if mode == "greedy":
            scores = jnp.concatenate([jnp.zeros((1,)), obs.options[..., 0].reshape(-1)])
            a = jnp.argmin(jnp.where(obs.action_mask, scores, jnp.inf))
        else:
            a = jax.random.categorical(k, jnp.where(obs.action_mask, 0.0, -jnp.inf))
        state, obs, _, _, _ = env.step(state, a)
        return (state, obs), None

    (state, _), _ = jax.lax.scan(body, (state, obs), jax.random.split(key, env.N))
    return state.target, state.path


def legal_actions(scen: Scenario, der: Derived) -> chex.Array:
    """``[N, 1 + K L]`` bool: reserve, or an allowed path (plan-level caps are left to the cost)."""
    n = scen.unit_type.shape[0]
    opt = der.allowed.reshape(n, -1) & scen.unit_mask[:, None]
    return jnp.concatenate([jnp.ones((n, 1), bool), opt], axis=1)


def decode(action: chex.Array, L: int) -> tuple[chex.Array, chex.Array]:
    target = jnp.where(action > 0, (action - 1) // L, -1).astype(jnp.int32)
    path = jnp.where(action > 0, (action - 1) % L, 0).astype(jnp.int32)
    return target, path


def encode(target: chex.Array, path: chex.Array, L: int) -> chex.Array:
    return jnp.where(target >= 0, 1 + target * L + path, 0).astype(jnp.int32)


def descent(scen: Scenario, der: Derived, p: Params, target: chex.Array, path: chex.Array, repair: bool = False,
            max_iters: int = 200) -> tuple[chex.Array, chex.Array]:
    """Best-improvement local search over single-unit moves (every unit, every legal action), each step scoring
    the whole neighbourhood at once (:func:`wta_jax.model.move_figures`).

    Moves are ranked by violation first, then ``J``, so a feasible plan stays feasible and an infeasible one is
    repaired where a sequence of single moves can. ``repair=True`` stops as soon as the plan is feasible.
    """
    l = der.c.shape[2]
    legal = legal_actions(scen, der)

    def cond(c):
        it, plan, improved = c
        return (it < max_iters) & improved

    def body(c):
        it, (t, q), _ = c
        J, V = move_figures(scen, der, p, t, q)
        en = J + REPAIR_WEIGHT * V  # [N, A]
        cur = encode(t, q, l)
        # A move's gain against its own row's "stay" entry: both share that row's base, so rounding cancels.
        stay = jnp.take_along_axis(en, cur[:, None], 1)
        gain = jnp.where(legal, stay - en, -jnp.inf)
        flat = jnp.argmax(gain)
        i, a = flat // gain.shape[1], flat % gain.shape[1]
        better = gain.reshape(-1)[flat] > 1e-6 * jnp.maximum(1.0, jnp.abs(stay[i, 0]))
        newt, newq = decode(cur.at[i].set(a), l)
        t, q = jnp.where(better, newt, t), jnp.where(better, newq, q)
        if repair:
            better = better & ~cost(scen, der, p, t, q).feasible
        return it + 1, (t, q), better

    go = ~cost(scen, der, p, target, path).feasible if repair else jnp.asarray(True)
    _, plan, _ = jax.lax.while_loop(cond, body, (0, (target, path), go))
    return plan


def iterated_descent(scen: Scenario, der: Derived, p: Params, key: chex.PRNGKey, target: chex.Array,
                     path: chex.Array, chains: int = 8, kicks: int = 8, kick: int = KICK
                     ) -> tuple[chex.Array, chex.Array, chex.Array]:
    """Iterated local search (Lourenco et al. 2003) from one plan: descent to a local optimum, then ``chains``
    parallel chains, each ``kicks`` times: send ``kick`` random units to random legal actions, descend again
    (:func:`descent`, at most ``4 N`` moves) and keep the result where it is better (violation first, then
    ``J``). A kick moves several units at once, which single-move descent cannot; the descent that follows
    repairs what the kick broke. Near an optimum (the policy's plans) this closes most of the gap in a few kicks.

    Returns the best plan of the chains and its energy ``(target, path, J + REPAIR_WEIGHT V)``.
    """
    n, _, l = der.c.shape
    legal = legal_actions(scen, der)
    real = jnp.where(scen.unit_mask, 0.0, -jnp.inf)

    def energy(t, q):
        f = cost(scen, der, p, t, q)
        return f.J + REPAIR_WEIGHT * f.V

    t0, q0 = descent(scen, der, p, target, path)

    def chain(kc):
        def body(_, c):
            kc, t, q, e = c
            kc, ku, ka = jax.random.split(kc, 3)
            units = jax.random.categorical(ku, real, shape=(kick,))
            acts = jax.random.categorical(ka, jnp.where(legal[units], 0.0, -jnp.inf))  # [kick]
            nt, nq = descent(scen, der, p, *decode(encode(t, q, l).at[units].set(acts), l), max_iters=4 * n)
            en = energy(nt, nq)
            keep = en < e
            return kc, jnp.where(keep, nt, t), jnp.where(keep, nq, q), jnp.where(keep, en, e)

        return jax.lax.fori_loop(0, kicks, body, (kc, t0, q0, energy(t0, q0)))[1:]

    ts, qs, es = jax.vmap(chain)(jax.random.split(key, chains))
    w = jnp.argmin(es)
    return ts[w], qs[w], es[w]


def anneal(scen: Scenario, der: Derived, p: Params, key: chex.PRNGKey, target: chex.Array, path: chex.Array,
           chains: int = 32, steps: int = 2000, t_hi: float = 0.05, t_lo: float = 5e-4
           ) -> tuple[chex.Array, chex.Array, chex.Array]:
    """Simulated annealing, ``chains`` parallel chains from one start plan; moves re-assign one unit (a legal
    action) or swap two units' targets (each then takes a random allowed path there).

    Returns the best *feasible* plan seen ``(target, path, J)``; ``J = inf`` if none was feasible.
    """
    n, k, l = der.c.shape
    legal = legal_actions(scen, der)
    real = scen.unit_mask
    decay = (t_lo / t_hi) ** (1.0 / max(steps - 1, 1))

    def propose(kk, t, q):
        k1, k2, k3, k4, k5 = jax.random.split(kk, 5)
        cur = encode(t, q, l)
        i = jax.random.categorical(k1, jnp.where(real, 0.0, -jnp.inf))
        a = jax.random.categorical(k2, jnp.where(legal[i], 0.0, -jnp.inf))
        single = cur.at[i].set(a)
        i2 = jax.random.categorical(k3, jnp.where(real, 0.0, -jnp.inf))

        def repath(unit, tgt, kq):
            ok = der.allowed[unit, jnp.maximum(tgt, 0)]
            qq = jax.random.categorical(kq, jnp.where(ok, 0.0, -jnp.inf))
            return jnp.where((tgt >= 0) & ok.any(), 1 + tgt * l + qq, 0)

        ka, kb = jax.random.split(k4)
        swap = cur.at[i].set(repath(i, t[i2], ka)).at[i2].set(repath(i2, t[i], kb))
        new = jnp.where(jax.random.uniform(k5) < 0.7, single, swap)
        return decode(new, l)

    def chain(kc):
        def body(s, carry):
            kc, t, q, e, best_t, best_q, best_j, temp = carry
            kc, kp, ku = jax.random.split(kc, 3)
            nt, nq = propose(kp, t, q)
            f = cost(scen, der, p, nt, nq)
            accept = (f.J < e) | (jax.random.uniform(ku) < jnp.exp(-(f.J - e) / temp))
            t, q, e = jnp.where(accept, nt, t), jnp.where(accept, nq, q), jnp.where(accept, f.J, e)
            improve = accept & f.feasible & (f.J < best_j)
            best_t, best_q = jnp.where(improve, nt, best_t), jnp.where(improve, nq, best_q)
            best_j = jnp.where(improve, f.J, best_j)
            return kc, t, q, e, best_t, best_q, best_j, temp * decay

        f0 = cost(scen, der, p, target, path)
        init = (kc, target, path, f0.J, target, path, jnp.where(f0.feasible, f0.J, jnp.inf), jnp.asarray(t_hi))
        out = jax.lax.fori_loop(0, steps, body, init)
        return out[4], out[5], out[6]

    bt, bq, bj = jax.vmap(chain)(jax.random.split(key, chains))
    w = jnp.argmin(bj)
    return bt[w], bq[w], bj[w]


@functools.partial(jax.jit, static_argnums=(0, 3))
def greedy_set(p: Params, data: EnvData, indices: chex.Array, repair: bool = True):
    """Myopic greedy on every scenario, then (``repair``) single-move repair of infeasible plans."""
    env = AssignmentEnv(p, data)
    keys = jax.random.split(jax.random.PRNGKey(0), indices.shape[0])
    t, q = jax.vmap(lambda i, kk: rollout(env, i, kk, "greedy"))(indices, keys)
    if repair:
        t, q = jax.vmap(lambda i, tt, qq: descent(_at(data.scen, i), _at(data.der, i), p, tt, qq, repair=True)
                        )(indices, t, q)
    return t, q


@functools.partial(jax.jit, static_argnums=(0, 4))
def random_set(p: Params, data: EnvData, indices: chex.Array, key: chex.PRNGKey, samples: int = 1):
    """Best of ``samples`` uniform legal rollouts per scenario (by ``J``, feasible ones first)."""
    env = AssignmentEnv(p, data)

    def one(i, kk):
        ts, qs = jax.vmap(lambda k2: rollout(env, i, k2, "random"))(jax.random.split(kk, samples))
        f = jax.vmap(lambda tt, qq: cost(_at(data.scen, i), _at(data.der, i), p, tt, qq))(ts, qs)
        w = jnp.argmin(f.J + jnp.where(f.feasible, 0.0, 1e6))
        return ts[w], qs[w]

    return jax.vmap(one)(indices, jax.random.split(key, indices.shape[0]))


@functools.partial(jax.jit, static_argnums=(0, 6, 7, 8, 9))
def local_set(p: Params, data: EnvData, indices: chex.Array, target: chex.Array, path: chex.Array,
              key: chex.PRNGKey, chains: int = 32, steps: int = 2000, t_hi: float = 0.05, t_lo: float = 5e-4):
    """Annealing from the given plans (temperature ``t_hi`` down to ``t_lo``), then best-improvement descent;
    keeps the start plan if nothing feasible better was found."""

    def one(i, t0, q0, kk):
        scen, der = _at(data.scen, i), _at(data.der, i)
        bt, bq, bj = anneal(scen, der, p, kk, t0, q0, chains, steps, t_hi, t_lo)
        f0 = cost(scen, der, p, t0, q0)
        use = bj < jnp.where(f0.feasible, f0.J, jnp.inf)
        t, q = jnp.where(use, bt, t0), jnp.where(use, bq, q0)
        return descent(scen, der, p, t, q, repair=False)

    return jax.vmap(one)(indices, target, path, jax.random.split(key, indices.shape[0]))


@functools.partial(jax.jit, static_argnums=(0, 6, 7, 8))
def iterated_set(p: Params, data: EnvData, indices: chex.Array, target: chex.Array, path: chex.Array,
                 key: chex.PRNGKey, chains: int = 8, kicks: int = 8, kick: int = KICK):
    """:func:`iterated_descent` from the given plans ``target, path [B, N]`` of scenarios ``indices [B]``;
    a scenario keeps its start plan unless a better one (feasible first, then lower ``J``) was found."""

    def one(i, t0, q0, kk):
        scen, der = _at(data.scen, i), _at(data.der, i)
        t, q, _ = iterated_descent(scen, der, p, kk, t0, q0, chains, kicks, kick)
        f0, f = cost(scen, der, p, t0, q0), cost(scen, der, p, t, q)
        use = (f.feasible & ~f0.feasible) | ((f.feasible == f0.feasible) & (f.J < f0.J))
        return jnp.where(use, t, t0), jnp.where(use, q, q0)

    return jax.vmap(one)(indices, target, path, jax.random.split(key, indices.shape[0]))


def _at(tree, i):
    return jax.tree_util.tree_map(lambda x: x[i], tree)
