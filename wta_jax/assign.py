"""From a map and a user's forces to a plan in a folder (``wta assign``): the whole pipeline for one situation.

    FORCES.json + map -> preprocessing (paths and metrics, once) -> a one-scenario set (scenario.npz)
      -> a solver: exact, the policy (its guarded greedy plan and sampled rollouts, then iterated descent in
         the time left), or local search
      -> plan.json (the plan, every figure of docs/model.md section 4, the groups), plan.geojson, plan.png, plan.md

``auto`` takes the exact solver wherever it is affordable (every force of up to :data:`AUTO_EXACT_UNITS` units,
a few seconds at most), so its plan is the proven optimum there; above that, the policy, polished by iterated
descent until :data:`AUTO_SECONDS` (or ``--time-limit``), then the certifying solver (``highs``) from that plan
for :data:`AUTO_CERTIFY_SECONDS` (``--certify-seconds``), which may improve the plan and proves a bound on the
optimum. ``plan.md`` and the last line say which: "optimal (proven)", "within X % of optimal (proven)" or
"best found in S s". Every output is written into a staging folder first and moved into
the output folder only once all of them exist, so an error leaves nothing behind, and a finished run replaces
each file atomically.

Example:
    >>> result = assign(AssignConfig(forces="examples/forces_helsinki.json", out="plan"))  # doctest: +SKIP
    >>> result["method"]                                                                   # doctest: +SKIP
    'exact'
"""
from __future__ import annotations

import dataclasses
import os
import shutil
import sys
import tempfile
import time
from typing import Any

import numpy as np

from wta_jax.config import _f
from wta_jax.solvers.exact import MAX_UNITS

METHODS = ("auto", "exact", "highs", "policy", "local")
AUTO_EXACT_UNITS = MAX_UNITS  # auto takes the exact solver wherever it runs
AUTO_SECONDS = 5.0  # auto's default search time above it
AUTO_CERTIFY_SECONDS = 25.0  # auto, above it: then the certifying solver for this long
OUTPUTS = ("plan.json", "plan.geojson", "plan.png", "plan.md", "scenario.npz")


@dataclasses.dataclass(frozen=True)
class AssignConfig:
    forces: str = _f("FORCES.json", "the forces: units and targets with positions (docs/assign.md; examples/)")
    map: str | None = _f(None, "map: .shp, .geojson or a raster image; default the bundled Helsinki map")
    out: str = _f("plan", "output folder (made if missing; its plan files are replaced)")
    method: str = _f("auto", "auto: the exact solver up to 12 units (the proven optimum), else the policy, "
                             "polished until --time-limit (default 5 s), then highs from its plan for "
                             "--certify-seconds; highs: the certifying solver alone (--time-limit, default 30 s)",
                     list(METHODS))
    certify_seconds: float | None = _f(None, "auto above 12 units, policy: seconds of the certifying solver from the "
                                             "policy's plan (a proven bound on the optimum; it may improve the "
                                             "plan); default 25 s for auto, 0 (none) for policy", low=0)
    time_limit: float | None = _f(None, "seconds for the search: local search's budget; with the policy, the "
                                        "time after its own plans goes to iterated descent from its best plan", above=0)
    policy: str | None = _f(None, "exported policy parameters (default: the shipped policy)")
    starts: int = _f(1, "policy: best of greedy plans in this many unit orders (multi-start; the first is the "
                        "file's order, guarded)", low=1)
    samples: int = _f(63, "policy: also this many sampled rollouts (each in a random unit order with --starts > 1); "
                          "sampling beat as many unit orders on held-out sets (docs/measurements.md)", low=0)
    seed: int = _f(0, "random seed (sampling, local search)")
    candidates: bool = _f(False, "also write plan_candidates.geojson: every candidate path with its metrics")


def _say(msg: str) -> None:
    print(msg, file=sys.stderr)


def _params(doc_params: dict, cli_params: list[str]):
    """The model constants: defaults, then the forces file's ``params``, then ``--param NAME=VALUE``."""
    import argparse

    from wta_jax.preprocessing.forces import ForcesError
    from wta_jax.config import params_from_args
    from wta_jax.params import Params

    d = Params().to_dict()
    d.update(doc_params)
    try:
        base = Params.from_dict(d)
    except (TypeError, ValueError) as exc:
        raise ForcesError(f"the forces file's params are not valid model constants: {exc}") from exc
    return params_from_args(argparse.Namespace(param=cli_params), base)


def _solve(cfg: AssignConfig, params, env_data, n_units: int
           ) -> tuple[np.ndarray, np.ndarray, str, str, float | None]:
    """``(target [1, N], path [1, N], method, what it did, proven lower bound on J* or None)``."""
    target, path, method, detail, bound = _plan(cfg, params, env_data, n_units)
    seconds = cfg.certify_seconds
    if seconds is None:
        seconds = AUTO_CERTIFY_SECONDS if cfg.method == "auto" and method == "policy" else 0.0
    if method != "policy" or seconds <= 0:
        return target, path, method, detail, bound
    from wta_jax.solvers import _numpy_scenario
    from wta_jax.solvers.certify import certify

    _say(f"certifying with highs from that plan for up to {seconds:g} s")
    c = certify(_numpy_scenario(env_data, 0), params, seconds, [(target[0], path[0])])
    if c.found and _cost(params, env_data, c.target, c.path) < _cost(params, env_data, target[0], path[0]):
        target, path = c.target[None], c.path[None]
        detail += f"; then highs improved it ({c.seconds:.1f} s)"
    else:
        detail += f"; then highs ({c.seconds:.1f} s)"
    return target, path, method, detail, c.bound


def _cost(params, env_data, target: np.ndarray, path: np.ndarray) -> float:
    """``J`` of one plan of the one-scenario ``env_data`` (``inf`` where infeasible)."""
    import jax.numpy as jnp

    from wta_jax.model import cost_set

    f = cost_set(env_data.scen, env_data.der, params, jnp.asarray(target)[None], jnp.asarray(path)[None])
    return float(f.J[0]) if bool(f.feasible[0]) else np.inf


def _plan(cfg: AssignConfig, params, env_data, n_units: int
          ) -> tuple[np.ndarray, np.ndarray, str, str, float | None]:
    """``(target [1, N], path [1, N], method, what it did, bound)`` of the method asked for (``bound``: highs')."""
    import jax

    from wta_jax.solvers import solve

    method, time_limit = cfg.method, cfg.time_limit
    if method == "auto":
        method = "exact" if n_units <= AUTO_EXACT_UNITS else "policy"
        if method == "policy" and time_limit is None:
            time_limit = AUTO_SECONDS
    budget = "" if method == "exact" or time_limit is None else f" for up to {time_limit:g} s"
    _say(f"solving with {method}{budget} ({n_units} units)")
    if method == "exact":
        if cfg.time_limit is not None:
            _say("note: --time-limit does not bound the exact solver (it always runs to the optimum)")
        res = solve("exact", params, env_data)
        if res.found[0]:
            return res.target, res.path, "exact", f"the optimum, {res.seconds_per_scenario:.2f} s", None
        _say("warning: no feasible plan exists for these forces (the exact solver proved it); writing local "
             "search's least-cost plan, which is infeasible")
        res = solve("local", params, env_data, seed=cfg.seed, time_limit=cfg.time_limit)
        return res.target, res.path, "local", "no feasible plan exists (exact); local search's least J", None
    if method == "highs":
        res = solve("highs", params, env_data, time_limit=time_limit)
        return (res.target, res.path, "highs", f"branch and price over groups, "
                f"{res.seconds_per_scenario:.1f} s", float(res.bound[0]))
    if method == "local":
        res = solve("local", params, env_data, seed=cfg.seed, time_limit=time_limit, wall_clock=True)
        budget = "" if time_limit is None else f" within {time_limit:g} s"
        return res.target, res.path, "local", f"local search{budget}, {res.seconds_per_scenario:.2f} s", None
    # The policy: its guarded greedy plan (the floor: a plan exists however short the time), then sampled
    # rollouts (and other unit orders), then iterated descent from the best plan, each only where it is expected
    # to end within the time limit (wall clock, compilation included).
    import jax.numpy as jnp

    from wta_jax.policy import load_policy
    from wta_jax.compile_cache import note_compiled
    from wta_jax.plan import SAMPLE_TEMPERATURE, plan_set, polish, program_key
    from wta_jax.rounds import first_round_cost

    t0 = time.perf_counter()
    deadline = None if time_limit is None else t0 + time_limit
    policy = load_policy(cfg.policy)
    samples, starts = cfg.samples, cfg.starts
    if samples and not policy.config.stochastic:  # a Q-network (Rainbow) has no policy to sample from
        _say(f"note: a {policy.config.algo} policy cannot be sampled; its {samples} samples become {samples} more "
             f"unit orders")
        samples, starts = 0, starts + samples
    key = jax.random.PRNGKey(cfg.seed)
    target, path = plan_set(policy, params, env_data, 0, key)
    g = time.perf_counter() - t0  # the guarded greedy plan, loading and compiling included
    parts = ["the guarded greedy plan"]
    start_key = program_key("greedy", policy, env_data, 1, True)
    draw_key = program_key("draw", policy, env_data, 1, samples, starts, "target", "any")
    polish_key = program_key("polish", None, env_data, 1, 16, 32)
    if samples or starts > 1:
        if deadline is None or deadline - time.perf_counter() > first_round_cost(g, start_key, draw_key):
            target, path = plan_set(policy, params, env_data, samples, key, starts=starts,
                                    temperature=policy.temperature or SAMPLE_TEMPERATURE)
            note_compiled(draw_key)
            parts[0] = "best of the guarded greedy plan" + (f", {starts - 1} more unit orders" if starts > 1 else "") \
                + (f" and {samples} samples" if samples else "")
        else:
            parts.append(f"no time left for the {samples} samples")
    detail = f"{', '.join(parts)}, {time.perf_counter() - t0:.2f} s"
    if deadline is not None:  # rounds of iterated descent (32 chains x 16 kicks) while one fits
        target, path, rounds = polish(params, env_data, jnp.arange(1), target, path, jax.random.PRNGKey(cfg.seed + 1),
                                      kicks=16, chains=32, min_rounds=0, deadline=deadline,
                                      first_cost=first_round_cost(g, start_key, polish_key))
        if rounds:
            note_compiled(polish_key)
        detail += f"; then {rounds} round(s) of iterated descent from its best plan within {time_limit:g} s"
    note_compiled(start_key)
    if deadline is not None and time.perf_counter() > deadline + 0.1 * time_limit:
        _say(f"note: planning took {time.perf_counter() - t0:.1f} s against --time-limit {time_limit:g}: the "
             f"guarded greedy plan alone took {g:.1f} s (compiling; compiled programs are cached, so later runs "
             f"of these sizes are faster)")
    return np.asarray(target), np.asarray(path), "policy", detail, None


def _publish(staging: str, out: str, names: list[str]) -> None:
    """Move the finished files from ``staging`` into ``out`` (one rename each; the folder if it is new)."""
    if not os.path.exists(out):
        os.replace(staging, out)
        return
    for name in names:
        os.replace(os.path.join(staging, name), os.path.join(out, name))
    shutil.rmtree(staging, ignore_errors=True)


def assign(cfg: AssignConfig, cli_params: list[str] | None = None) -> dict[str, Any]:
    """Run ``wta assign``: see the module docstring. Returns the plan record (as in ``plan.json``).

    Raises:
        ValueError (``ForcesError``, ``MapError``, ``PlacementError``, ``UnreachableError``, ``WtaFileError``):
            bad input, named; nothing is written then.
    """
    from wta_jax.preprocessing.forces import load_forces, place_forces, forces_set
    from wta_jax.preprocessing.scenarios import load_map, write_set
    from wta_jax.params import Params

    if cfg.method not in METHODS:
        raise ValueError(f"unknown method {cfg.method!r}; choose one of {', '.join(METHODS)}")
    if cfg.time_limit is not None and not cfg.time_limit > 0:
        raise ValueError(f"--time-limit must be positive, got {cfg.time_limit}")
    if cfg.samples < 0 or cfg.starts < 1:
        raise ValueError(f"--samples must be >= 0 and --starts >= 1, got {cfg.samples} and {cfg.starts}")
    out = os.path.abspath(cfg.out)
    parent = os.path.dirname(out)
    if not os.path.isdir(parent):
        raise ValueError(f"cannot write {cfg.out}: folder {parent} does not exist")
    if os.path.exists(out) and not os.path.isdir(out):
        raise ValueError(f"cannot write into {cfg.out}: it is a file, not a folder")
    doc = load_forces(cfg.forces, Params().to_dict())
    n_units = len(doc["unit_ids"])
    if cfg.method == "exact" and n_units > AUTO_EXACT_UNITS:  # before the map is loaded
        raise ValueError(f"--method exact handles at most {AUTO_EXACT_UNITS} units; {cfg.forces} has {n_units}. "
                         f"Use --method auto, policy or local")
    if cfg.method == "policy" or (cfg.method == "auto" and n_units > AUTO_EXACT_UNITS):
        from wta_jax.policy import DEFAULT_POLICY

        policy_file = cfg.policy or DEFAULT_POLICY
        if not os.path.exists(policy_file):  # before any work
            raise ValueError(f"parameter file {policy_file} does not exist")
    params = _params(doc["params"], cli_params or [])
    ctx = load_map(cfg.map, params.to_dict())
    src = os.path.basename(cfg.forces)
    forces = place_forces(doc, ctx, src)
    t0 = time.perf_counter()
    arrays = forces_set(ctx, forces, params.to_dict(), cfg.forces)
    prep_s = time.perf_counter() - t0
    valid = arrays["path_valid"][0]
    for i, name in enumerate(forces.unit_ids):
        if not valid[i].any():
            _say(f"warning: {src}: units[{i}] {name!r} reaches no target on this map; it stays in reserve")
    n, k, l = valid.shape
    _say(f"prepared {n} units, {k} targets, up to {l} paths per pair on {ctx.raster.name} in {prep_s:.2f} s")

    staging = tempfile.mkdtemp(prefix=".wta-assign-", dir=parent)
    from wta_jax.preprocessing.fileio import _umask

    os.chmod(staging, 0o777 & ~_umask())  # mkdtemp makes 0700; the folder gets the permissions mkdir would give
    try:
        set_path = os.path.join(staging, "scenario.npz")
        write_set(set_path, arrays)
        record = _plan_into(cfg, staging, set_path, n, prep_s)
        names = list(OUTPUTS) + (["plan_candidates.geojson"] if cfg.candidates else [])
        _publish(staging, out, names)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    f = record["figures"]
    print(f"{record['method']} ({record['method_detail']}): J {f['J']:.4f}, "
          f"{'feasible' if f['feasible'] else 'INFEASIBLE'}; {len(record['reserve'])} of {n} units in reserve; "
          f"wrote {cfg.out}/: {', '.join(names)}")
    print(f"plan: {record['optimality']}")
    return record


def _plan_into(cfg: AssignConfig, folder: str, set_path: str, n_units: int, prep_s: float) -> dict[str, Any]:
    """Solve the one-scenario set at ``set_path`` and write every output into ``folder``."""
    import json

    from wta_jax.describe import plan_markdown, plan_record
    from wta_jax.env import make_env_data
    from wta_jax.geojson import candidates_geojson, plan_geojson, write_geojson
    from wta_jax.io import atomic_write_text, load_set, set_params
    from wta_jax.model import scenarios_from_set
    from wta_jax.render import render_scenario

    data = load_set(set_path)
    p = set_params(data)
    env_data = make_env_data(scenarios_from_set(data), p)
    t0 = time.perf_counter()
    target, path, method, detail, bound = _solve(cfg, p, env_data, n_units)
    solve_s = time.perf_counter() - t0
    J = _cost(p, env_data, target[0], path[0])
    if method == "exact":
        optimality = "optimal (proven)"
    elif detail.startswith("no feasible plan exists") or bound == np.inf:
        optimality = "no feasible plan exists (proven); the least-cost plan found"
    elif bound is not None and np.isfinite(J) and bound > 0:
        from wta_jax.solvers.certify import OPTIMAL_GAP

        gap = J / bound - 1.0
        optimality = "optimal (proven)" if gap <= OPTIMAL_GAP else f"within {gap:.2%} of optimal (proven)"
    else:
        optimality = f"best found in {solve_s:.1f} s (not proven optimal)"
    record = plan_record(data, 0, target[0], path[0], extra={
        "method": method, "method_requested": cfg.method, "method_detail": detail, "optimality": optimality,
        "bound": None if bound is None or not np.isfinite(bound) else bound,
        "seconds": {"preprocessing": prep_s, "solve": solve_s}, "forces": os.path.abspath(cfg.forces),
        "map": str(np.asarray(data["map_source"])), "scenario": "scenario.npz"})
    atomic_write_text(os.path.join(folder, "plan.json"), json.dumps(record, indent=1) + "\n")
    atomic_write_text(os.path.join(folder, "plan.md"),
                      plan_markdown(record, title=f"Plan for {os.path.basename(cfg.forces)} on "
                                                  f"{np.asarray(data['map_name'])}"))
    doc, lonlat = plan_geojson(data, 0, record)
    write_geojson(os.path.join(folder, "plan.geojson"), doc)
    if not lonlat:
        _say("warning: the map's CRS is not known, so plan.geojson holds the map's metres, not longitude/latitude")
    if cfg.candidates:
        write_geojson(os.path.join(folder, "plan_candidates.geojson"), candidates_geojson(data, 0, record)[0])
    f = record["figures"]
    render_scenario(data, 0, os.path.join(folder, "plan.png"), plan=record,
                    title=f"{method}: J = {f['J']:.4f}, {'feasible' if f['feasible'] else 'INFEASIBLE'}")
    return record
