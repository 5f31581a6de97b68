"""The paper's baseline: an adaptive genetic algorithm (AGA, Srinivas & Patnaik 1994), in JAX.

A chromosome is one action per unit (``0`` reserve, ``1 + j L + k``). Fitness is ``-J`` (the penalty ``lam V``
included), the whole population scored by the vmapped cost. Per generation: binary tournament selection,
uniform crossover with the adaptive probability ``pc = k1 (f_max - f') / (f_max - f_avg)`` for ``f' >= f_avg``
(``k3`` below), where ``f'`` is the fitter parent, and mutation with ``pm = k2 (f_max - f) / (f_max - f_avg)``
for ``f >= f_avg`` (``k4`` below), applied as one gene redrawn among the unit's legal actions. The adaptive
rates vanish for the best solution, which is also carried over unchanged (elitism). The initial population is
uniform over legal actions, with the greedy plan as one member.
"""
from __future__ import annotations

import functools

import chex
import jax
import jax.numpy as jnp

from wta_jax.env import EnvData
from wta_jax.model import cost
from wta_jax.params import Params
from wta_jax.solvers.search import _at, decode, encode, legal_actions

K1 = K3 = 1.0
K2 = K4 = 0.5


def aga(scen, der, p: Params, key: chex.PRNGKey, seed_target: chex.Array, seed_path: chex.Array,
        population: int = 128, generations: int = 200):
    """Returns the best feasible plan found ``(target, path, J)`` (``J = inf`` if none)."""
    n, k, l = der.c.shape
    legal = legal_actions(scen, der)
    key, k0 = jax.random.split(key)
    pop = jax.random.categorical(k0, jnp.where(legal, 0.0, -jnp.inf)[None], shape=(population, n))
    pop = pop.at[0].set(encode(seed_target, seed_path, l))

    def fitness(pop):
        f = jax.vmap(lambda a: cost(scen, der, p, *decode(a, l)))(pop)
        return -f.J, f

    def generation(carry, kg):
        pop, fit, best_a, best_j = carry
        ks, kc, kx, km, kg1, kg2 = jax.random.split(kg, 6)
        fmax, favg = fit.max(), fit.mean()
        spread = jnp.maximum(fmax - favg, 1e-9)
        # Binary tournament.
        a, b = jax.random.randint(ks, (2, population), 0, population)
        parents = jnp.where((fit[a] >= fit[b])[:, None], pop[a], pop[b])
        pfit = jnp.maximum(fit[a], fit[b])
        # Uniform crossover of consecutive pairs with the adaptive pc.
        pa, pb = parents[0::2], parents[1::2]
        fpair = jnp.maximum(pfit[0::2], pfit[1::2])
        pc = jnp.where(fpair >= favg, K1 * (fmax - fpair) / spread, K3)
        do = jax.random.uniform(kc, (population // 2,)) < pc
        swap = jax.random.bernoulli(kx, 0.5, (population // 2, n)) & do[:, None]
        kids = jnp.concatenate([jnp.where(swap, pb, pa), jnp.where(swap, pa, pb)])
        kfit, _ = fitness(kids)
        # Mutation with the adaptive pm: one gene redrawn among the unit's legal actions.
        pm = jnp.where(kfit >= favg, K2 * (fmax - kfit) / spread, K4)
        mut = jax.random.uniform(km, (population,)) < pm
        gene = jax.random.randint(kg1, (population,), 0, n)
        newval = jax.random.categorical(kg2, jnp.where(legal[gene], 0.0, -jnp.inf))
        kids = jnp.where(mut[:, None] & (jnp.arange(n)[None] == gene[:, None]), newval[:, None], kids)
        kfit, kf = fitness(kids)
        # Elitism: the best so far replaces the worst child.
        worst = jnp.argmin(kfit)
        kids = kids.at[worst].set(pop[jnp.argmax(fit)])
        kfit = kfit.at[worst].set(fmax)
        feas_j = jnp.where(kf.feasible, kf.J, jnp.inf)
        w = jnp.argmin(feas_j)
        better = feas_j[w] < best_j
        best_a = jnp.where(better, kids[w], best_a)
        best_j = jnp.where(better, feas_j[w], best_j)
        return (kids, kfit, best_a, best_j), None

    fit, f = fitness(pop)
    feas_j = jnp.where(f.feasible, f.J, jnp.inf)
    w = jnp.argmin(feas_j)
    init = (pop, fit, pop[w], feas_j[w])
    (_, _, best_a, best_j), _ = jax.lax.scan(generation, init, jax.random.split(key, generations))
    t, q = decode(best_a, l)
    return t, q, best_j


@functools.partial(jax.jit, static_argnums=(0, 6, 7))
def ga_set(p: Params, data: EnvData, indices: chex.Array, seed_target: chex.Array, seed_path: chex.Array,
           key: chex.PRNGKey, population: int = 128, generations: int = 200):
    def one(i, t0, q0, kk):
        scen, der = _at(data.scen, i), _at(data.der, i)
        t, q, j = aga(scen, der, p, kk, t0, q0, population, generations)
        f0 = cost(scen, der, p, t0, q0)
        use = j <= jnp.where(f0.feasible, f0.J, jnp.inf)
        return jnp.where(use, t, t0), jnp.where(use, q, q0)

    return jax.vmap(one)(indices, seed_target, seed_path, jax.random.split(key, indices.shape[0]))
