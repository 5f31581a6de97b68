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
