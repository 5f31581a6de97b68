"""Gradients summed over micro-batches: the same gradient as one pass over the whole batch, computed a slice at
a time so that a slice's activations stay in the processor's cache.

On a CPU, the PPO loss is bound by memory traffic, not arithmetic: at 1,024 environments on s1 (4 targets x 20
paths) a minibatch of 512 sequences x 14 steps holds per-option activations of ``[7,168 x 80, 32]`` floats
(73 MB), and each elementwise pass of the forward and backward reads and writes all of it. Scanning over slices
of 16 sequences keeps each slice's activations (~2 MB) in cache; ``python -m experiments train-speed``
measures what that buys (docs/measurements.md). On an accelerator, or with the batch spread over several
devices (a slice would sit on some of them only), the default is one pass over the whole batch (not measured
yet).

Example:
    >>> grads, sums = summed_grad(loss_sum, params, batch, parts=4)  # doctest: +SKIP
"""
from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp

CPU_SEQUENCES = 16  # sequences per slice on one CPU device (on this 2-core CPU 8 and 32 were no faster, 4 slower)


def per_slice(sequences: int | None) -> int:
    """A configured slice size, ``None`` resolved by device: :data:`CPU_SEQUENCES` on a single CPU device, 0
    (no slicing) elsewhere."""
    if sequences is None:
        return CPU_SEQUENCES if jax.default_backend() == "cpu" and jax.device_count() == 1 else 0
    return sequences


def micro_batches(size: int, per_part: int) -> int:
    """How many slices a batch of ``size`` rows is cut into: ``size / per_part`` where ``per_part`` divides it,
    else the nearest count above that does divide it; ``per_part`` 0 (or at least ``size``): one slice."""
    if per_part <= 0 or per_part >= size:
        return 1
    parts = -(-size // per_part)
    while size % parts:
        parts += 1
    return parts


def sliced(fn: Callable, parts: int) -> Callable:
    """``fn`` over a batch (every argument's and result's leaves ``[B, ...]``) applied ``B / parts`` rows at a
    time, one slice after another; the same results."""
    if parts == 1:
        return fn

    def run(*args):
        split = jax.tree_util.tree_map(lambda x: x.reshape((parts, -1) + x.shape[1:]), args)
        out = jax.lax.map(lambda a: fn(*a), split)
        return jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), out)

    return run


def summed_grad(loss_sum: Callable[[Any, Any], tuple[jax.Array, Any]], params, batch, parts: int):
    """``(grad, aux)`` of ``loss_sum(params, part) -> (loss, aux)`` summed over the ``parts`` slices of ``batch``
    (every leaf ``[parts, ...]``), both the gradient and ``aux`` (a pytree of arrays) added up slice by slice.

    For a loss that is a sum over the batch's samples this is the gradient of the whole batch's loss, up to
    the order of float additions."""
    grad = jax.grad(loss_sum, has_aux=True)
    if parts == 1:
        return grad(params, jax.tree_util.tree_map(lambda x: x[0], batch))

    def add(total, part):
        return jax.tree_util.tree_map(jnp.add, total, grad(params, part)), None

    one = jax.eval_shape(grad, params, jax.tree_util.tree_map(lambda x: x[0], batch))
    total, _ = jax.lax.scan(add, jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), one), batch)
    return total
