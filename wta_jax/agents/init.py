"""An orthogonal initialiser in plain JAX operations (Householder QR), for every layer of the networks.

Why not ``flax.linen.initializers.orthogonal``: it calls LAPACK's QR (``jnp.linalg.qr``), and on the CPU of
jax 0.10.2 several batched QR kernels running at once deadlock in the runtime's shared thread pool (each waits
in ``ParallelBatchMap`` for pool threads the others hold). Vmapping training seeds batches every QR of the
network's initialisation -- and NPE draws a fresh initialisation inside the jitted program after every
update -- so ``wta train --seeds 3`` hung with the CPU idle. Reproduced on its own: six QRs vmapped over 8 keys
never return on this 2-core machine, over 2 or 3 keys they do. Householder reflections are a handful of
matrix-vector products per column, fast at these sizes, and contain no custom call.

The draw has the same law as flax's (and as ``scipy.stats.ortho_group``): the Q factor of a standard normal
matrix, its columns' signs fixed by ``R``'s diagonal, which makes it Haar-distributed.

Example:
    >>> w = orthogonal(jnp.sqrt(2.0))(jax.random.PRNGKey(0), (22, 32))  # doctest: +SKIP
    >>> jnp.allclose(w.T @ w, 2.0 * jnp.eye(32), atol=1e-5)               # doctest: +SKIP
"""
from __future__ import annotations

import math

import chex
import jax
import jax.numpy as jnp


def householder_qr(a: chex.Array) -> tuple[chex.Array, chex.Array]:
    """Thin QR of a tall matrix ``a [n, m]`` (``n >= m``): ``q [n, m]`` with orthonormal columns and upper
    triangular ``r [m, m]``, ``a = q @ r``."""
    n, m = a.shape
    rows = jnp.arange(n)

    def reflect(j, carry):
        r, q = carry  # r [n, m] being reduced, q [n, n] the product of the reflections so far
        x = jnp.where(rows >= j, r[:, j], 0.0)
        norm = jnp.sqrt(jnp.sum(x * x))
        alpha = -jnp.where(x[j] >= 0, 1.0, -1.0) * norm
        v = x - alpha * (rows == j)
        v = v / jnp.maximum(jnp.sqrt(jnp.sum(v * v)), 1e-30)
        r = r - 2.0 * jnp.outer(v, v @ r)
        q = q - 2.0 * jnp.outer(q @ v, v)
        return r, q

    r, q = jax.lax.fori_loop(0, m, reflect, (a, jnp.eye(n, dtype=a.dtype)))
    return q[:, :m], jnp.triu(r[:m])


def orthogonal(scale: float = 1.0):
    """A flax-style initialiser ``init(key, shape, dtype)``: a random orthogonal matrix times ``scale`` (rows
    of a wide matrix, columns of a tall one, orthonormal); leading axes of ``shape`` are flattened into rows."""

    def init(key: chex.PRNGKey, shape, dtype=jnp.float32) -> chex.Array:
        rows, cols = math.prod(shape[:-1]), shape[-1]
        n, m = max(rows, cols), min(rows, cols)
        q, r = householder_qr(jax.random.normal(key, (n, m), jnp.float32))
        q = q * jnp.where(jnp.diag(r) >= 0, 1.0, -1.0)[None, :]
        if rows < cols:
            q = q.T
        return (scale * q).reshape(shape).astype(dtype)

    return init
