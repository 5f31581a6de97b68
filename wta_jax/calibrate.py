"""Calibrating a policy's decoding on validation scenarios: the sampling temperature that gives the best plans.

The temperature of sampled rollouts (``wta plan --samples``) suits one policy and not another: a policy whose
distribution is sharp needs a higher temperature to draw plans other than its greedy one. So it travels with
the policy: :func:`calibrate_temperature` picks it on a validation set (never the held-out sets a policy is
scored on), and :func:`wta_jax.policy.update_extra` stores it in the policy's file as ``sample_temperature``,
which :func:`wta_jax.plan.plan_set`'s callers use unless told otherwise.

Example:
    >>> best, rows = calibrate_temperature(policy, p, data, samples=64)   # doctest: +SKIP
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from wta_jax.env import EnvData
from wta_jax.model import cost_set
from wta_jax.params import Params
from wta_jax.plan import plan_set
from wta_jax.policy import Policy

TEMPERATURES = (1.0, 2.0, 3.0, 5.0, 10.0)
TOLERANCE = 1e-3  # mean J within this share of the best counts as a tie: the lowest such temperature is taken


def calibrate_temperature(policy: Policy, p: Params, data: EnvData, samples: int = 64,
                          temperatures: tuple[float, ...] = TEMPERATURES, seed: int = 0
                          ) -> tuple[float, list[dict]]:
    """The temperature of ``temperatures`` whose best-of-``samples`` plans (with the guarded greedy plan) have
    the lowest mean ``J`` on ``data`` -- the lowest temperature within :data:`TOLERANCE` of the best, as
    differences that small are the validation set's noise -- and one row per temperature:
    ``{"temperature", "mean_J", "feasible"}``. Every temperature draws with the same keys."""
    if not policy.config.stochastic:
        raise ValueError(f"a {policy.config.algo} network has no stochastic policy: it has no temperature")
    rows = []
    for T in temperatures:
        t, q = plan_set(policy, p, data, samples, jax.random.PRNGKey(seed), temperature=float(T))
        fig = cost_set(data.scen, data.der, p, jnp.asarray(t), jnp.asarray(q))
        rows.append({"temperature": float(T), "mean_J": float(np.mean(fig.J)),
                     "feasible": float(np.mean(fig.feasible))})
    least = min(r["mean_J"] for r in rows)
    best = min(r["temperature"] for r in rows if r["mean_J"] <= least * (1 + TOLERANCE))
    return best, rows
