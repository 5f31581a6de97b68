"""The orthogonal initialiser in plain JAX (wta_jax/agents/init.py): flax's draw, without LAPACK's QR."""
from __future__ import annotations

import flax.linen as nn
import jax
import numpy as np
import pytest

from wta_jax.agents.init import householder_qr, orthogonal
from wta_jax.agents.gsppo import GsppoConfig, make_parts


@pytest.mark.parametrize("shape,scale", [((22, 32), 2.0 ** 0.5), ((32, 32), 1.0), ((81, 16), 0.01), ((4, 5, 3), 1.0)])
def test_orthogonal_equals_flax_draw(shape, scale):
    """Same key, same matrix as flax's LAPACK-based initialiser (the QR with R's diagonal made positive is
    unique), so the law is the same Haar draw; and it is orthogonal."""
    key = jax.random.PRNGKey(7)
    ours = np.asarray(orthogonal(scale)(key, shape))
    theirs = np.asarray(nn.initializers.orthogonal(scale)(key, shape))
    assert ours.shape == shape
    np.testing.assert_allclose(ours, theirs, atol=2e-5 * max(scale, 1.0))
    w = ours.reshape(-1, shape[-1])
    gram = w.T @ w if w.shape[0] >= w.shape[1] else w @ w.T
    np.testing.assert_allclose(gram, scale ** 2 * np.eye(gram.shape[0]), atol=1e-4 * max(scale ** 2, 1.0))


def test_householder_qr_reconstructs():
    a = jax.random.normal(jax.random.PRNGKey(3), (12, 5))
    q, r = householder_qr(a)
    np.testing.assert_allclose(np.asarray(q @ r), np.asarray(a), atol=1e-5)
    np.testing.assert_allclose(np.asarray(q.T @ q), np.eye(5), atol=1e-5)
    assert np.allclose(np.tril(np.asarray(r), -1), 0.0)


@pytest.mark.slow
def test_training_program_has_no_lapack_qr(zug_set):
    """The cause of the `--seeds 3` hang: batched LAPACK QR kernels deadlocking on the CPU. Neither the
    vmapped initialisation nor an update (NPE draws fresh parameters) may contain one."""
    from wta_jax.env import make_env_data
    from wta_jax.io import set_params
    from wta_jax.model import scenarios_from_set

    p = set_params(zug_set)
    data = make_env_data(scenarios_from_set(zug_set), p)
    cfg = GsppoConfig(num_envs=8, num_steps=4, seq_len=2, update_epochs=1, num_minibatches=2, hidden=8)
    init, update = make_parts(cfg, p)
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    hlo_init = jax.jit(jax.vmap(init, (0, None))).lower(keys, data).as_text()
    runner = jax.eval_shape(jax.vmap(init, (0, None)), keys, data)
    hlo_update = jax.jit(jax.vmap(update, (0, None))).lower(runner, data).as_text()
    for hlo in (hlo_init, hlo_update):
        assert "geqrf" not in hlo.lower() and "orgqr" not in hlo.lower()
    # the check can fail: flax's own initialiser does put the QR kernel there
    flax_hlo = jax.jit(jax.vmap(lambda k: nn.initializers.orthogonal()(k, (8, 8)))).lower(keys).as_text()
    assert "geqrf" in flax_hlo.lower()
