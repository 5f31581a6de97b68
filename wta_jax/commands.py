"""Subcommands beyond ``prep`` and ``render``; importing this module registers them with :mod:`wta_jax.cli`."""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys

from wta_jax.assign import AssignConfig
from wta_jax.cli import COMMANDS
from wta_jax.config import _f
from wta_jax.training.config import ALGOS, CONFIGS, TrainConfig, config_class


@dataclasses.dataclass(frozen=True)
class BenchConfig:
    what: str = _f("prep", "what to measure (train includes plan; diagnostics: updates with the plasticity "
                           "diagnostics on and off)", ["prep", "model", "train", "plan", "diagnostics"])
    algo: str = _f("gsppo", "with --what train: gsppo (its full figures, then planning), another algorithm, or "
                            "all (the seven algorithms at 256 and 1,024 environments); with --what diagnostics: "
                            "that algorithm, or all seven",
                   ["all", *ALGOS])
    map: str | None = _f(None, "map for prep (default: the bundled map)")
    count: int = _f(20, "scenarios per family (prep) or per solver check (model)")
    seed: int = _f(12345, "seed of the benchmark's scenarios")
    policy: str | None = _f(None, "with --what plan: the trained policy whose guarded greedy planning is timed "
                                  "(default: the shipped one)")
    json_out: str | None = _f(None, "also write the figures to this JSON file")


def cmd_bench(cfg: BenchConfig, args: argparse.Namespace) -> int:
    from wta_jax import bench
    from wta_jax.io import atomic_write_text

    if cfg.what == "prep":
        res = bench.bench_prep(cfg.map, cfg.count, cfg.seed)
    elif cfg.what == "model":
        res = bench.bench_model(cfg.count, cfg.seed)
    elif cfg.what == "plan":
        res = bench.bench_plan(cfg.seed, policy_file=cfg.policy)
    elif cfg.what == "diagnostics":
        res = bench.bench_diagnostics(cfg.seed, ALGOS if cfg.algo == "all" else (cfg.algo,))
    elif cfg.algo == "gsppo":
        res = bench.bench_train(cfg.seed)
    else:
        res = bench.bench_algos(cfg.seed, ALGOS if cfg.algo == "all" else (cfg.algo,))
    if cfg.json_out:
        atomic_write_text(cfg.json_out, json.dumps(res, indent=2) + "\n")
    return 0


COMMANDS["bench"] = (BenchConfig, cmd_bench, "print speed and memory figures", False)


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    set: str = _f("scenarios.npz", "scenario set (.npz)")
    plans: str = _f("plans.json", "plan file (JSON, one plan per scenario)")
    json: bool = _f(False, "print exactly one JSON object instead of a table")


def cmd_eval(cfg: EvalConfig, args: argparse.Namespace) -> int:
    from wta_jax.evaluate import evaluate_file, format_table

    result = evaluate_file(cfg.set, cfg.plans)
    if cfg.json:
        print(json.dumps(result))
    else:
        print(format_table(result))
    return 0


@dataclasses.dataclass(frozen=True)
class SolveConfig:
    set: str = _f("scenarios.npz", "scenario set (.npz)")
    method: str = _f("local", "solver", ["exact", "ga", "greedy", "ils", "local", "random"])
    out: str = _f("plans.json", "output plan file (JSON)")
    seed: int = _f(0, "random seed (ga, local, random)")
    time_limit: float | None = _f(None, "seconds per scenario for the heuristics (local, ils, ga run in rounds)")
    samples: int = _f(1, "random: best of this many rollouts")
    chains: int = _f(32, "local, ils: parallel annealing / iterated-descent chains")
    steps: int = _f(2000, "local: annealing steps per round")
    kicks: int = _f(32, "ils: kicks per chain per round (each moves 3 units, then descends)")
    population: int = _f(128, "ga: population")
    generations: int = _f(200, "ga: generations per round")


def cmd_solve(cfg: SolveConfig, args: argparse.Namespace) -> int:
    import numpy as np

    from wta_jax.env import make_env_data
    from wta_jax.io import arrays_to_plans, load_set, set_params, write_plans
    from wta_jax.model import scenarios_from_set
    from wta_jax.solvers import solve

    data = load_set(cfg.set)
    params = set_params(data)
    env_data = make_env_data(scenarios_from_set(data), params)
    res = solve(cfg.method, params, env_data, seed=cfg.seed, time_limit=cfg.time_limit, samples=cfg.samples,
                chains=cfg.chains, steps=cfg.steps, population=cfg.population, generations=cfg.generations,
                kicks=cfg.kicks)
    write_plans(cfg.out, arrays_to_plans(res.target, res.path))
    s = len(res.found)
    missing = np.flatnonzero(~res.found)
    print(f"{cfg.method}: {s} scenarios, {res.seconds_per_scenario * 1000:.1f} ms per scenario (compile included), "
          f"feasible {res.found.mean():.1%}; wrote {cfg.out}")
    if missing.size:
        listed = f"{missing[:20].tolist()}{' ...' if missing.size > 20 else ''}"
        if cfg.method == "exact":
            print(f"no feasible plan exists for scenarios {listed} (their plans are all reserve)", file=sys.stderr)
        else:
            print(f"no feasible plan found for scenarios {listed}", file=sys.stderr)
    return 0


COMMANDS["eval"] = (EvalConfig, cmd_eval, "score plans: J, T, M, S, De, V, feasible, path length, makespan", False)
COMMANDS["solve"] = (SolveConfig, cmd_solve, "plan with exact, ga, greedy, ils, local or random", False)


@dataclasses.dataclass(frozen=True)
class TrainCommand:
    family: str = _f("s1", "scenario family of the prepared training set; several, comma-separated (s1,s2,s3), "
                           "train on all sizes at once (padded to the largest, every update draws from all)")
    set: tuple[str, ...] = _f((), "training set(s) (.npz); several are padded to a common size and trained on "
                                  "together; default: prepare one per --family on --map")
    map: str | None = _f(None, "map for the prepared training set (default: the bundled map)")
    count: int = _f(1000, "scenarios in each prepared training set")
    set_seed: int = _f(0, "seed of the prepared training set")
    seeds: int = _f(1, "independent training seeds, vmapped in one program")
    seed: int = _f(0, "base random seed")
    out: str = _f("checkpoints/run", "run folder")
    resume: bool = _f(False, "continue from the last checkpoint in --out")
    chunk: int = _f(10, "updates per compiled chunk (progress line and checkpoint after each)")
    distributed: bool = _f(False, "call jax.distributed.initialize() first (multi-host; configured by env)")
    init: str | None = _f(None, "start from these exported parameters (a params.msgpack of the same algorithm and "
                                "network, e.g. experiments/imitation.py's); the optimiser starts afresh")
    optima: str = _f("auto", "exact optima of the training scenarios, for the normalised_reward column of "
                             "metrics.csv: auto (solved once where the exact solver handles the set, cached "
                             "beside it as <set>.optima.npz), off (the column holds NaN)", ["auto", "off"])

    union_configs = CONFIGS  # every algorithm's config fields are --options of `wta train` too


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


def training_optima(set_paths: list[str]):
    """``J* [S]`` of the training scenarios in :func:`training_data`'s order, or ``None`` where some set is
    beyond the exact solver (:func:`wta_jax.solvers.set_optima`)."""
    import numpy as np

    from wta_jax.solvers import set_optima

    parts = []
    for path in set_paths:
        J_opt = set_optima(path)
        if J_opt is None:
            print(f"train: {path} is beyond the exact solver; normalised_reward stays NaN", flush=True)
            return None
        parts.append(J_opt)
    return np.concatenate(parts)


def training_plans(set_paths: list[str], n_units: int, n_paths: int):
    """``expert_action [S, N]`` of the training scenarios in :func:`training_data`'s order, for padded sizes
    ``n_units``, ``n_paths`` (padded units in reserve, action 0; a row of -1 where no feasible plan exists):
    the exact plans of each set (:func:`wta_jax.solvers.set_plans`). Raises ``ValueError`` where a set is
    beyond the exact solver."""
    import numpy as np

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


def cmd_train(cfg: TrainCommand, args: argparse.Namespace) -> int:
    import os

    from wta_jax.config import config_from_args

    algo = getattr(args, "algo", "gsppo")
    cls = config_class(algo)
    own = {f.name for f in dataclasses.fields(cls)}
    foreign = sorted(({f.name for c in CONFIGS for f in dataclasses.fields(c)} - own) & set(vars(args)))
    if foreign:
        raise ValueError(f"--algo {algo} has no option {', '.join('--' + n.replace('_', '-') for n in foreign)}")
    train_cfg = config_from_args(cls, args)
    set_paths = list(cfg.set)
    record = {}
    if not set_paths:
        # Prepare the training sets before JAX starts its threads (the workers are forked).
        from preprocessing.scenarios import FAMILIES, generate_set, load_map, write_set
        from wta_jax.params import Params

        families = [f.strip() for f in cfg.family.split(",") if f.strip()]
        unknown = [f for f in families if f not in FAMILIES]
        if not families or unknown:
            raise ValueError(f"--family: unknown {unknown or cfg.family!r}; choose from {', '.join(FAMILIES)}, "
                             f"comma-separated")
        os.makedirs(cfg.out, exist_ok=True)
        ctx = None
        for family in families:
            set_path = os.path.join(cfg.out, f"train_{family}_{cfg.count}_{cfg.set_seed}.npz")
            if not os.path.exists(set_path):
                params = Params().to_dict()
                ctx = ctx or load_map(cfg.map, params)
                write_set(set_path, generate_set(ctx, family, cfg.count, cfg.set_seed, params,
                                                 workers=os.cpu_count() or 1))
            set_paths.append(set_path)
        record["prepared_set"] = {"map": cfg.map or "bundled", "family": ",".join(families), "count": cfg.count,
                                  "seed": cfg.set_seed}
    import jax

    if cfg.distributed:
        jax.distributed.initialize()
    from wta_jax.env import make_env_data
    from wta_jax.io import load_set, set_params
    from wta_jax.model import scenarios_from_set
    from wta_jax.training.driver import train_run

    data = training_data([load_set(path) for path in set_paths])
    params = set_params(data)
    record["train_set"] = os.path.abspath(set_paths[0]) if len(set_paths) == 1 else [os.path.abspath(path) for path
                                                                                      in set_paths]
    J_opt = training_optima(set_paths) if cfg.optima == "auto" else None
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
    if cfg.init:
        from wta_jax.plan import load_policy

        init_params = load_policy(cfg.init).params
        record["init"] = os.path.abspath(cfg.init)
    summary = train_run(train_cfg, params, env_data, cfg.out, seeds=cfg.seeds, seed=cfg.seed, chunk=cfg.chunk,
                        resume=cfg.resume, record=record, init_params=init_params)
    print(f"trained {cfg.seeds} seed(s), {summary['env_steps']:,} env steps each in {summary['seconds']:.0f} s; "
          f"wrote {cfg.out}/params.msgpack (seed {summary['best_seed']}), metrics.csv, learning_curve.png")
    return 0


@dataclasses.dataclass(frozen=True)
class PlanConfig:
    params: str | None = _f(None, "exported parameters (default: the shipped policy, installed with the package)")
    set: str = _f("scenarios.npz", "scenario set (.npz)")
    out: str = _f("plans.json", "output plan file (JSON)")
    samples: int = _f(0, "0: greedy decoding; S: best of the greedy plan and S sampled rollouts")
    temperature: float = _f(2.0, "sampling temperature of the --samples rollouts (> 1: more diverse; the "
                                 "default is wta_jax.plan.SAMPLE_TEMPERATURE)")
    sampling: str = _f("target", "target: sample who goes where, take the best path; joint: sample (target, path)",
                       ["target", "joint"])
    seed: int = _f(0, "sampling seed")
    repair: bool = _f(False, "pass infeasible plans through single-move repair (feasible plans untouched)")
    guard: bool = _f(True, "greedy plans never take an action after which no feasible plan remains (the cover "
                           "guard, wta_jax.guard; exact on s1)")
    starts: int = _f(1, "multi-start: the best of greedy plans in this many unit orders (the first: the set's)")
    sample_seconds: float | None = _f(None, "seconds per scenario of drawing (batched): rounds of --starts unit "
                                            "orders and --samples rollouts while time is left, at least one; "
                                            "the best plan found is kept")
    orders: str = _f("any", "unit orders of --starts (and of the samples with it): any permutation, or "
                            "within types only", ["any", "type"])
    polish: float | None = _f(None, "seconds per scenario of local search from the best plan (batched; rounds "
                                    "while time is left, at least one)")
    polish_kicks: int = _f(0, "kicks per chain in a round of polishing (iterated descent; one round unless "
                              "--polish; 0: 8 when --polish is given)")
    polish_chains: int = _f(8, "iterated-descent chains per scenario when polishing")


def cmd_plan(cfg: PlanConfig, args: argparse.Namespace) -> int:
    import time

    import jax
    import numpy as np

    from wta_jax.env import make_env_data
    from wta_jax.io import arrays_to_plans, load_set, set_params, write_plans
    from wta_jax.model import cost_set, scenarios_from_set
    from wta_jax.plan import load_policy, plan_set

    if cfg.temperature <= 0:  # before any loading; plan_set refuses it too, without naming the option
        raise ValueError(f"--temperature must be positive, got {cfg.temperature}")
    policy = load_policy(cfg.params)
    data = load_set(cfg.set)
    p = set_params(data)
    env_data = make_env_data(scenarios_from_set(data), p)
    t0 = time.perf_counter()
    target, path = plan_set(policy, p, env_data, cfg.samples, jax.random.PRNGKey(cfg.seed), repair=cfg.repair,
                            temperature=cfg.temperature, sampling=cfg.sampling, guard=cfg.guard, starts=cfg.starts,
                            orders=cfg.orders, polish_kicks=cfg.polish_kicks,
                            polish_seconds=cfg.polish, polish_chains=cfg.polish_chains,
                            sample_seconds=cfg.sample_seconds)
    dt = time.perf_counter() - t0
    fig = cost_set(env_data.scen, env_data.der, p, jax.numpy.asarray(target), jax.numpy.asarray(path))
    write_plans(cfg.out, arrays_to_plans(target, path))
    s = target.shape[0]
    how = "greedy" if cfg.samples == 0 else f"best of {cfg.samples} samples"
    how += f", {cfg.starts} unit orders" if cfg.starts > 1 else ""
    how += f", rounds for {cfg.sample_seconds:g} s per scenario" if cfg.sample_seconds else ""
    how += ", polished" if cfg.polish or cfg.polish_kicks else ""
    print(f"planned {s} scenarios ({how}) in "
          f"{dt:.2f} s, {1000 * dt / s:.2f} ms per scenario (compile included); mean J "
          f"{float(np.mean(fig.J)):.4f}, feasible {float(np.mean(fig.feasible)):.1%}; wrote {cfg.out}")
    return 0


COMMANDS["train"] = (TrainCommand, cmd_train, "train GSPPO, an ablation or an RL baseline on a scenario set",
                     False)
COMMANDS["plan"] = (PlanConfig, cmd_plan, "plan with a trained policy (greedy or sampled)", False)


@dataclasses.dataclass(frozen=True)
class DemoConfig:
    out: str = _f("demo", "folder for the demo's files")
    map: str | None = _f(None, "map (default: the bundled Helsinki map)")
    train_count: int = _f(200, "training scenarios (s1)")
    test_count: int = _f(32, "held-out scenarios (s1, another seed)")
    updates: int = _f(40, "PPO updates")
    num_envs: int = _f(256, "environments")
    samples: int = _f(16, "sampled rollouts per scenario for the sampled plan")


def cmd_demo(cfg: DemoConfig, args: argparse.Namespace) -> int:
    """The main job in miniature: prepare, train, plan, compare with exact, render."""
    import os

    from preprocessing.scenarios import generate_set, load_map, write_set
    from wta_jax.params import Params

    os.makedirs(cfg.out, exist_ok=True)
    params = Params().to_dict()
    ctx = load_map(cfg.map, params)
    paths = {}
    for name, count, seed in (("train", cfg.train_count, 0), ("test", cfg.test_count, 1)):
        paths[name] = os.path.join(cfg.out, f"{name}.npz")
        if not os.path.exists(paths[name]):
            write_set(paths[name], generate_set(ctx, "s1", count, seed, params, workers=os.cpu_count() or 1))
    import jax

    from wta_jax.env import make_env_data
    from wta_jax.io import arrays_to_plans, load_set, set_params, write_plans
    from wta_jax.evaluate import gap_to_exact
    from wta_jax.model import scenarios_from_set
    from wta_jax.plan import load_policy, plan_set
    from wta_jax.render import render_scenario
    from wta_jax.training.driver import train_run
    from wta_jax.solvers import solve

    train = load_set(paths["train"])
    p = set_params(train)
    run_dir = os.path.join(cfg.out, "run")
    train_run(TrainConfig(updates=cfg.updates, num_envs=cfg.num_envs), p,
              make_env_data(scenarios_from_set(train), p), run_dir, chunk=10, record={"train_set": paths["train"]})
    test = load_set(paths["test"])
    data = make_env_data(scenarios_from_set(test), p)
    exact = solve("exact", p, data)
    write_plans(os.path.join(cfg.out, "plans_exact.json"), arrays_to_plans(exact.target, exact.path))
    policy = load_policy(os.path.join(run_dir, "params.msgpack"))
    print(f"held-out s1 scenarios: {data.num_scenarios}; exact {exact.seconds_per_scenario * 1000:.0f} ms per scenario")
    for label, s in (("greedy", 0), (f"best of {cfg.samples}", cfg.samples)):
        t, q = plan_set(policy, p, data, s, jax.random.PRNGKey(0))
        g = gap_to_exact(data, p, t, q, exact)
        name = "plans_greedy.json" if s == 0 else "plans_sampled.json"
        write_plans(os.path.join(cfg.out, name), arrays_to_plans(t, q))
        print(f"policy, {label:12s}: feasible {g['feasible']:6.1%}, mean gap to exact {100 * g['mean_gap']:6.2f} %")
    plans = arrays_to_plans(t, q)
    render_scenario(test, 0, os.path.join(cfg.out, "plan.png"), plan=plans[0],
                    title="held-out scenario 0: the policy's plan (best of samples)")
    print(f"wrote {cfg.out}/: train.npz, test.npz, run/ (params.msgpack, metrics.csv, learning_curve.png), "
          f"plans_*.json, plan.png")
    return 0


COMMANDS["demo"] = (DemoConfig, cmd_demo, "the main job in miniature: prep, train, plan, compare with exact, render",
                    False)


def cmd_assign(cfg: AssignConfig, args: argparse.Namespace) -> int:
    """From a map and FORCES.json to plan.json, plan.geojson, plan.png, plan.md (and scenario.npz)."""
    from wta_jax.assign import assign

    assign(cfg, list(getattr(args, "param", []) or []))
    return 0


COMMANDS["assign"] = (AssignConfig, cmd_assign, "plan a user's forces on a map: plan.json, plan.geojson, "
                                                "plan.png, plan.md", True)


@dataclasses.dataclass(frozen=True)
class ExportConfig:
    set: str = _f("scenarios.npz", "scenario set (.npz)")
    plans: str = _f("plans.json", "plan file (JSON, one plan per scenario; or a plan.json of wta assign)")
    index: int = _f(0, "scenario index in the set")
    out: str = _f("plan.geojson", "output GeoJSON: the plan's paths, units and targets")
    candidates: str | None = _f(None, "also write every candidate path of the scenario to this GeoJSON file")


def cmd_export(cfg: ExportConfig, args: argparse.Namespace) -> int:
    from wta_jax.describe import plan_record
    from wta_jax.geojson import candidates_geojson, plan_geojson, write_geojson
    from wta_jax.io import load_plans, load_set, plans_to_arrays

    data = load_set(cfg.set)
    s = data["path_valid"].shape[0]
    if not 0 <= cfg.index < s:
        raise ValueError(f"--index {cfg.index} out of range 0..{s - 1} of {cfg.set}")
    target, path = plans_to_arrays(load_plans(cfg.plans), data)  # validates every plan against the set
    record = plan_record(data, cfg.index, target[cfg.index], path[cfg.index])
    doc, lonlat = plan_geojson(data, cfg.index, record)
    cand = candidates_geojson(data, cfg.index, record)[0] if cfg.candidates else None
    write_geojson(cfg.out, doc)
    if cand is not None:
        write_geojson(cfg.candidates, cand)
    if not lonlat:
        print("warning: the set's map has no known CRS: coordinates are the map's metres, not longitude/latitude",
              file=sys.stderr)
    print(f"wrote {cfg.out}" + (f" and {cfg.candidates}" if cfg.candidates else "") +
          f": scenario {cfg.index}, {sum(1 for u in record['units'] if u['target'] >= 0)} paths, "
          f"J {record['figures']['J']:.4f}, {'feasible' if record['figures']['feasible'] else 'infeasible'}")
    return 0


COMMANDS["export"] = (ExportConfig, cmd_export, "write a plan of a set as GeoJSON (longitude/latitude)", False)
