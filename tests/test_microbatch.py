"""Cache-sized slices of the training computation: the same numbers as one pass over the whole batch."""
from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wta_jax.env import make_env_data
from wta_jax.io import set_params
from wta_jax.model import scenarios_from_set
from wta_jax.agents.gsppo import GsppoConfig, make_parts, sequences
from wta_jax.agents.microbatch import micro_batches, sliced, summed_grad
from wta_jax.agents.networks import Dense, masked_max

from tiny import TINY


def test_slice_counts_divide_the_batch():
    assert micro_batches(512, 8) == 64
    assert micro_batches(512, 0) == 1 and micro_batches(16, 32) == 1
    assert micro_batches(12, 5) == 3  # 12 / 5 -> 3 slices of 4 (the nearest count above that divides)
    assert micro_batches(7, 2) == 7


def test_summed_grad_and_sliced_equal_the_whole_batch():
    w = jax.random.normal(jax.random.PRNGKey(0), (3, 2))
    x = jax.random.normal(jax.random.PRNGKey(1), (12, 3))

    def loss(w, xs):
        y = jnp.tanh(xs @ w)
        return (y ** 2).sum(), y.sum()

    g_all, aux_all = jax.grad(loss, has_aux=True)(w, x)
    g_sum, aux_sum = summed_grad(loss, w, x.reshape(4, 3, 3), 4)
    np.testing.assert_allclose(g_sum, g_all, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(aux_sum, aux_all, rtol=1e-6, atol=1e-6)
    f = lambda a, b: (a @ w, b * 2.0)  # noqa: E731
    for got, want in zip(sliced(f, 3)(x, x[:, 0]), f(x, x[:, 0])):
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)


def test_masked_max_and_its_gradient_are_jax_own_ties_included():
    x = jnp.array([[1.0, 3.0, 3.0, -1.0], [2.0, 5.0, 0.5, 0.5], [-2.0, -3.0, 4.0, 1.0]])
    mask = jnp.array([[True, True, True, True], [True, False, True, True], [False, False, False, False]])
    weights = jnp.array([1.0, -2.0, 0.5])

    def mine(x):
        return (jnp.where(mask.any(-1), masked_max(x, mask, (-1,)), 0.0) * weights).sum()

    def jaxs(x):
        return (jnp.where(mask.any(-1), jnp.where(mask, x, -jnp.inf).max(-1), 0.0) * weights).sum()

    np.testing.assert_allclose(mine(x), jaxs(x))
    np.testing.assert_allclose(jax.grad(mine)(x), jax.grad(jaxs)(x))  # the tie in row 0 shares its gradient
    assert float(jax.grad(mine)(x)[0, 1]) == 0.5


def test_sequences_are_chunks_of_each_environments_rollout():
    T, E, seq_len = 6, 5, 3
    x = jax.random.normal(jax.random.PRNGKey(0), (T, E, 2, 4))
    index = jnp.array([[0, 7], [9, 4]])  # sequence s: chunk s // E of environment s % E
    got = sequences(x.reshape((T // seq_len, seq_len) + x.shape[1:]), index)
    chex.assert_shape(got, (2, 2, seq_len, 2, 4))
    for (i, j), s in np.ndenumerate(np.asarray(index)):
        chunk, env = divmod(int(s), E)
        np.testing.assert_array_equal(got[i, j], x[chunk * seq_len:(chunk + 1) * seq_len, env])


def test_dense_over_rows_is_flax_dense_with_its_names():
    import flax.linen as nn

    x = jax.random.normal(jax.random.PRNGKey(1), (3, 4, 5, 7))
    mine, flax_own = Dense(6), nn.Dense(6)
    params = mine.init(jax.random.PRNGKey(2), x)
    structure = jax.tree_util.tree_structure
    assert structure(params) == structure(flax_own.init(jax.random.PRNGKey(2), x))  # kernel, bias
    y = mine.apply(params, x)
    chex.assert_shape(y, (3, 4, 5, 6))
    np.testing.assert_allclose(y, flax_own.apply(params, x), rtol=1e-6, atol=1e-6)
    g = jax.grad(lambda p: (mine.apply(p, x) ** 2).sum())(params)
    want = jax.grad(lambda p: (flax_own.apply(p, x) ** 2).sum())(params)
    jax.tree_util.tree_map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5), g, want)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["gsppo"])  # the recurrent one; the sum over slices is the same for ppo
def test_an_update_in_slices_equals_one_in_a_single_pass(zug_set, algo):
    """One update (rollout, PPO epochs, NPE) with the rollout's forward pass and each minibatch's gradient cut
    into slices gives the parameters and metrics of the same update in one pass, to float rounding."""
    p = set_params(zug_set)
    data = make_env_data(scenarios_from_set(zug_set), p)
    out = {}
    for micro in (0, 2):  # 2 sequences a slice: 8 slices of a 16-sequence minibatch, rollout in 2 slices
        cfg = GsppoConfig(algo=algo, updates=1, micro_batch=micro, **TINY)
        init, update = make_parts(cfg, p)
        runner = jax.jit(init)(jax.random.PRNGKey(3), data)
        out[micro] = jax.jit(update)(runner, data)
    (r0, m0), (r2, m2) = out[0], out[2]
    chex.assert_trees_all_close(r2.params, r0.params, rtol=1e-5, atol=1e-6)
    for k in ("entropy", "actor_loss", "value_loss", "approx_kl", "mean_final_J"):
        np.testing.assert_allclose(m2[k], m0[k], rtol=1e-4, atol=1e-6, err_msg=k)
    assert not jax.tree_util.tree_all(jax.tree_util.tree_map(lambda a, b: bool(jnp.all(a == b)), r0.params,
                                                              runner.params))  # the update did move them
