"""Heuristics in JAX, vmapped over the scenarios of a set: greedy, random, repair, descent and annealing.

All of them score plans with :func:`wta_jax.model.cost` (many plans per call), so the one definition of ``J``
decides everything. A plan is ``target [N]`` (-1 reserve) and ``path [N]``.
"""
from __future__ import annotations

import functools

import chex
import jax
import jax.numpy as jnp

from wta_jax.env import AssignmentEnv, EnvData
from wta_jax.model import Derived, Scenario, cost
from wta_jax.params import Params

REPAIR_WEIGHT = 1e4  # while repairing, a unit of violation outweighs any achievable change of J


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


def _energy(scen, der, p, target, path):
    f = cost(scen, der, p, target, path)
    return f.J + REPAIR_WEIGHT * f.V, f


def descent(scen: Scenario, der: Derived, p: Params, target: chex.Array, path: chex.Array, repair: bool = False,
            max_iters: int = 200) -> tuple[chex.Array, chex.Array]:
    """Best-improvement local search over single-unit moves (every unit, every legal action).

    Moves are ranked by violation first, then ``J``, so a feasible plan stays feasible and an infeasible one is
    repaired where a sequence of single moves can. ``repair=True`` stops as soon as the plan is feasible.
    """
    n, k, l = der.c.shape
    legal = legal_actions(scen, der)
    acts = jnp.arange(1 + k * l)

    def neighbours(plan):
        t, q = plan
        cur = encode(t, q, l)

        def one(i, a):
            tt, qq = decode(cur.at[i].set(a), l)
            return _energy(scen, der, p, tt, qq)[0]

        e = jax.vmap(lambda i: jax.vmap(lambda a: one(i, a))(acts))(jnp.arange(n))  # [N, A]
        return jnp.where(legal, e, jnp.inf), cur

    def cond(c):
        it, plan, e, improved = c
        return (it < max_iters) & improved

    def body(c):
        it, plan, e, _ = c
        en, cur = neighbours(plan)
        flat = jnp.argmin(en)
        i, a = flat // en.shape[1], flat % en.shape[1]
        better = en.reshape(-1)[flat] < e - 1e-7
        newt, newq = decode(cur.at[i].set(a), l)
        t, q = plan
        plan = (jnp.where(better, newt, t), jnp.where(better, newq, q))
        e_new = jnp.where(better, en.reshape(-1)[flat], e)
        if repair:
            f = cost(scen, der, p, *plan)
            better = better & ~f.feasible
        return it + 1, plan, e_new, better

    e0 = _energy(scen, der, p, target, path)[0]
    if repair:
        go = ~cost(scen, der, p, target, path).feasible
    else:
        go = jnp.asarray(True)
    _, plan, _, _ = jax.lax.while_loop(cond, body, (0, (target, path), e0, go))
    return plan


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


def _at(tree, i):
    return jax.tree_util.tree_map(lambda x: x[i], tree)
