"""Scoring plan files against scenario sets (``wta eval``)."""
from __future__ import annotations

import numpy as np
import jax.numpy as jnp

from wta_jax.env import make_env_data
from wta_jax.io import load_plans, load_set, plans_to_arrays, set_params
from wta_jax.model import FIGURE_NAMES, cost_set, figures_to_dicts, scenarios_from_set


def evaluate_arrays(data: dict, target: np.ndarray, path: np.ndarray) -> dict:
    params = set_params(data)
    env_data = make_env_data(scenarios_from_set(data), params)
    fig = cost_set(env_data.scen, env_data.der, params, jnp.asarray(target), jnp.asarray(path))
    rows = figures_to_dicts(fig)
    summary = {f"mean_{k}": float(np.mean([r[k] for r in rows])) for k in FIGURE_NAMES if k != "feasible"}
    summary["feasible_share"] = float(np.mean([r["feasible"] for r in rows]))
    summary["scenarios"] = len(rows)
    return {"scenarios": rows, "summary": summary}


def gap_to_exact(data, params, target, path, exact) -> dict:
    """Score plans ``target, path [S, N]`` of an :class:`~wta_jax.env.EnvData` against an exact solve.

    The gap ``J / J* - 1`` counts only scenarios whose plan is feasible (and where a feasible plan exists);
    an infeasible plan is a failure (docs/model.md section 4). Returns ``feasible`` (share), ``mean_gap``,
    ``median_gap``, ``p90_gap``, ``max_gap`` (NaN when no plan is feasible).
    """
    f = cost_set(data.scen, data.der, params, jnp.asarray(target), jnp.asarray(path))
    J, feas = np.asarray(f.J), np.asarray(f.feasible)
    ok = feas & np.asarray(exact.found)
    gaps = J[ok] / np.asarray(exact.optimum)[ok] - 1.0
    stat = (lambda fn: float(fn(gaps)) if gaps.size else float("nan"))  # noqa: E731
    return {"feasible": float(feas.mean()), "mean_gap": stat(np.mean), "median_gap": stat(np.median),
            "p90_gap": stat(lambda g: np.percentile(g, 90)), "max_gap": stat(np.max)}


def evaluate_file(set_path: str, plans_path: str) -> dict:
    data = load_set(set_path)
    target, path = plans_to_arrays(load_plans(plans_path), data)
    return evaluate_arrays(data, target, path)


def format_table(result: dict) -> str:
    s = result["summary"]
    lines = [f"{s['scenarios']} scenarios, feasible {s['feasible_share']:.1%}", f"{'figure':<12}{'mean':>14}"]
    for k in FIGURE_NAMES:
        if k != "feasible":
            lines.append(f"{k:<12}{s['mean_' + k]:>14.6g}")
    return "\n".join(lines)
