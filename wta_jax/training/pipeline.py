"""From scenario sets to what the driver trains on: sets prepared or loaded, padded together, their exact
optima and exact plans, the environment data.

``wta train`` runs :func:`prepare_sets` (scenario drawing, which forks workers, so before JAX's runtime
starts), then :func:`training_inputs`, then :func:`wta_jax.training.driver.train_run`.
"""
from __future__ import annotations

import os
from typing import Any

import numpy as np

from wta_jax.params import Params


def prepare_sets(families: str, count: int, seed: int, map_path: str | None, out: str,
                 prefix: str = "train") -> tuple[list[str], dict]:
    """Sets for comma-separated ``families`` (``"s1"``, ``"s1,s2,s3"``), drawn on ``map_path`` (None: the
    bundled map) into ``out/<prefix>_<family>_<count>_<seed>.npz`` unless already there: ``(paths, record)``,
    the record for ``config.json``."""
    from wta_jax.preprocessing.scenarios import FAMILIES, generate_set, load_map, write_set

    names = [f.strip() for f in families.split(",") if f.strip()]
    unknown = [f for f in names if f not in FAMILIES]
    if not names or unknown:
        raise ValueError(f"--family: unknown {unknown or families!r}; choose from {', '.join(FAMILIES)}, "
                         f"comma-separated")
    os.makedirs(out, exist_ok=True)
    ctx, paths = None, []
    for family in names:
        path = os.path.join(out, f"{prefix}_{family}_{count}_{seed}.npz")
        if not os.path.exists(path):
            params = Params().to_dict()
            ctx = ctx or load_map(map_path, params)
            write_set(path, generate_set(ctx, family, count, seed, params, workers=os.cpu_count() or 1))
        paths.append(path)
    record = {"map": map_path or "bundled", "family": ",".join(names), "count": count, "seed": seed}
    return paths, record


def training_data(sets: list[dict]) -> dict:
    """One training set from several: a single set as it is; several padded to the largest ``N``, ``K``, ``L``
    (:func:`wta_jax.model.pad_scenarios`, masks for the padding). They must share the model constants."""
    from wta_jax.io import WtaFileError, set_params
    from wta_jax.model import pad_scenarios

    if len(sets) == 1:
        return sets[0]
    first = set_params(sets[0])
    for i, d in enumerate(sets[1:], 1):
        if set_params(d) != first:
            raise WtaFileError(f"training set {i} was made with other model constants than set 0 (params_json); "
                               f"sets trained on together must share them")
    out = pad_scenarios(sets)
    out["params_json"] = sets[0]["params_json"]
    return out


def training_optima(set_paths: list[str]) -> np.ndarray | None:
    """``J* [S]`` of the training scenarios in :func:`training_data`'s order, or ``None`` where some set is
    beyond the exact solver (:func:`wta_jax.solvers.set_optima`)."""
    from wta_jax.solvers import set_optima

    parts = []
    for path in set_paths:
        J_opt = set_optima(path)
        if J_opt is None:
            print(f"train: {path} is beyond the exact solver; normalised_reward stays NaN", flush=True)
            return None
        parts.append(J_opt)
    return np.concatenate(parts)


def training_plans(set_paths: list[str], n_units: int, n_paths: int) -> np.ndarray:
    """``expert_action [S, N]`` of the training scenarios in :func:`training_data`'s order, for padded sizes
    ``n_units``, ``n_paths`` (padded units in reserve, action 0; a row of -1 where no feasible plan exists):
    the exact plans of each set (:func:`wta_jax.solvers.set_plans`). Raises ``ValueError`` where a set is
    beyond the exact solver."""
    from wta_jax.agents.imitation import expert_actions
    from wta_jax.solvers import set_plans

    parts = []
    for path in set_paths:
        plans = set_plans(path)
        if plans is None:
            raise ValueError(f"--imitation-coef: {path} is beyond the exact solver, so it has no exact plans to "
                             f"imitate; train on sets within it, or with --imitation-coef 0")
        actions = expert_actions(plans["target"], plans["path"], n_paths)
        actions = np.pad(actions, ((0, 0), (0, n_units - actions.shape[1])))
        actions[~np.asarray(plans["found"], bool)] = -1
        parts.append(actions)
    return np.concatenate(parts)


def training_inputs(train_cfg: Any, set_paths: list[str], optima: str = "auto",
                    init: str | None = None) -> tuple[Params, Any, dict, Any]:
    """What :func:`wta_jax.training.driver.train_run` takes for ``set_paths``: ``(params, env_data, record,
    init_params)``. ``optima``: ``"auto"`` (the exact optima where the solver handles every set, for the
    ``normalised_reward`` column) or ``"off"``; the exact plans are added where ``train_cfg.imitation_coef > 0``;
    ``init``: exported parameters to start from (``None``: a fresh initialisation)."""
    from wta_jax.env import make_env_data
    from wta_jax.io import load_set, set_params
    from wta_jax.model import scenarios_from_set

    data = training_data([load_set(path) for path in set_paths])
    params = set_params(data)
    record: dict[str, Any] = {"train_set": os.path.abspath(set_paths[0]) if len(set_paths) == 1
                              else [os.path.abspath(path) for path in set_paths]}
    J_opt = training_optima(set_paths) if optima == "auto" else None
    record["optima"] = "exact, per training scenario" if J_opt is not None else "none"
    scen = scenarios_from_set(data)
    expert_action = None
    if getattr(train_cfg, "imitation_coef", 0.0) > 0:
        from wta_jax.agents.imitation import check_expert_actions

        _, n_units, _, n_paths = scen.path_valid.shape
        expert_action = training_plans(set_paths, n_units, n_paths)
        record["imitation"] = f"exact plans of {int((expert_action[:, 0] >= 0).sum())} training scenarios"
    env_data = make_env_data(scen, params, J_opt, expert_action)
    if expert_action is not None:
        check_expert_actions(train_cfg.policy_env(params, env_data), expert_action)
    init_params = None
    if init:
        from wta_jax.policy import load_policy

        init_params = load_policy(init).params
        record["init"] = os.path.abspath(init)
    return params, env_data, record, init_params
