"""Held-out evaluation of a trained policy against the exact optimum (issue: GSPPO quality targets).

First the sampling temperature of ``--samples`` is chosen on a validation set (the training map, another
seed: 500), never on the sets reported. Then for each evaluation set (drawn with a seed the training never
saw, on the training map and on a map the policy never trained on): solve exactly, plan greedily, with
``--samples`` (target sampling at the chosen temperature, and joint sampling at T = 1 for comparison), and
with repair -- greedy plans with the cover guard (the default) and, as ``greedy-unguarded``, without it --
and report the feasible share and the mean optimality gap ``J / J* - 1`` over scenarios where the plan is
feasible (an infeasible plan is a failure, not a gap). Writes
``experiments/results/eval_<name>.json`` and prints a table.

    python experiments/evaluate_policy.py --params checkpoints/default/params.msgpack
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

SECOND_MAP = os.path.join(ROOT, "tests", "data", "maps", "zug_bahnhof", "zug_bahnhof.shp")


def make_set(map_path, family, count, seed, out):
    from preprocessing.scenarios import generate_set, load_map, write_set
    from wta_jax.params import Params

    if not os.path.exists(out):
        os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)  # a fresh checkout has no sets folder
        params = Params().to_dict()
        write_set(out, generate_set(load_map(map_path, params), family, count, seed, params,
                                    workers=os.cpu_count() or 1))
    return out


def held_out_set(family: str, where: str, count: int, seed: int = 999, folder: str | None = None) -> str:
    """A held-out set of ``family``, made once in ``folder`` (default ``experiments/results/sets``) and then
    reused: ``where = "helsinki"``, the bundled map (``heldout_<family>_<count>_<seed>.npz``), or ``"zug"``, a
    map no policy trains on (``zug_...``)."""
    if where not in ("helsinki", "zug"):
        raise ValueError(f"unknown held-out map {where!r}; choose helsinki or zug")
    tag = "heldout" if where == "helsinki" else "zug"
    out = os.path.join(folder or os.path.join(HERE, "results", "sets"), f"{tag}_{family}_{count}_{seed}.npz")
    return make_set(None if where == "helsinki" else SECOND_MAP, family, count, seed, out)


def write_report(stem: str, doc: dict, markdown: str) -> None:
    """``<stem>.json`` (``doc``) and ``<stem>.md`` (``markdown``), each written whole or not at all; prints the
    Markdown."""
    from wta_jax.io import atomic_write_text

    atomic_write_text(stem + ".json", json.dumps(doc, indent=1))
    atomic_write_text(stem + ".md", markdown)
    print(markdown)


def load_data(set_path):
    """``(params, EnvData)`` of a set file."""
    from wta_jax.env import make_env_data
    from wta_jax.io import load_set, set_params
    from wta_jax.model import scenarios_from_set

    d = load_set(set_path)
    p = set_params(d)
    return p, make_env_data(scenarios_from_set(d), p)


def load(set_path):
    """``(params, EnvData, exact SolveResult)`` of a set file."""
    from wta_jax.solvers import solve

    p, data = load_data(set_path)
    return p, data, solve("exact", p, data)


def decode(policy, p, data, exact, samples, seed, repair=False, temperature=1.0, sampling="target", guard=True):
    """Plan the set once to compile, then time a second, identical call; figures against ``exact``."""
    import jax

    from wta_jax.evaluate import gap_to_exact
    from wta_jax.plan import plan_set

    run = lambda: plan_set(policy, p, data, samples, jax.random.PRNGKey(seed), repair=repair,  # noqa: E731
                           temperature=temperature, sampling=sampling, guard=guard)
    run()
    t0 = time.perf_counter()
    t, q = run()
    sec = time.perf_counter() - t0
    return {**gap_to_exact(data, p, t, q, exact), "ms_per_scenario": 1000 * sec / data.num_scenarios}


def choose_temperature(policy, val_path, samples, seed, temperatures):
    """The sampling temperature with the least mean gap (feasible share first) on the validation set."""
    p, data, exact = load(val_path)
    sweep = {}
    for temp in temperatures:
        sweep[temp] = decode(policy, p, data, exact, samples, seed, temperature=temp)
        print(f"validation: best of {samples} at T = {temp:g}: feasible {sweep[temp]['feasible']:6.1%}, mean gap "
              f"{100 * sweep[temp]['mean_gap']:.2f} %", flush=True)
    best = min(temperatures, key=lambda t: (-sweep[t]["feasible"], sweep[t]["mean_gap"]))
    return best, {str(t): v for t, v in sweep.items()}


def evaluate(policy, set_path, samples, seed, temperature):
    p, data, exact = load(set_path)
    out = {"set": os.path.basename(set_path), "scenarios": int(data.num_scenarios),
           "exact_seconds_per_scenario": exact.seconds_per_scenario, "exact_feasible": float(exact.found.mean())}
    for label, s, rep, kw in (("greedy", 0, False, {}),
                              ("greedy-unguarded", 0, False, {"guard": False}),
                              (f"samples{samples}", samples, False, {"temperature": temperature}),
                              (f"samples{samples}-joint-T1", samples, False, {"sampling": "joint"}),
                              ("greedy+repair", 0, True, {}),
                              (f"samples{samples}+repair", samples, True, {"temperature": temperature})):
        out[label] = decode(policy, p, data, exact, s, seed, repair=rep, **kw)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default=os.path.join(ROOT, "checkpoints", "default", "params.msgpack"))
    ap.add_argument("--family", default="s1")
    ap.add_argument("--count", type=int, default=256)
    ap.add_argument("--seed", type=int, default=999, help="seed of the held-out sets (training used 0)")
    ap.add_argument("--val-seed", type=int, default=500, help="seed of the validation set that picks T")
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--temperatures", default="2,5,10,20",
                    help="sampling temperatures tried on the validation set (one value: no sweep)")
    ap.add_argument("--name", default="default")
    args = ap.parse_args(argv)
    from wta_jax.plan import load_policy

    policy = load_policy(args.params)
    res_dir = os.path.join(HERE, "results")
    os.makedirs(res_dir, exist_ok=True)
    temps = [float(t) for t in args.temperatures.split(",")]
    sweep = {}
    if len(temps) == 1:
        temperature = temps[0]
    else:
        val = make_set(None, args.family, args.count, args.val_seed,
                       os.path.join(res_dir, f"validation_{args.family}_{args.val_seed}.npz"))
        temperature, sweep = choose_temperature(policy, val, args.samples, args.seed, temps)
        print(f"chosen on the validation set: T = {temperature:g}")
    sets = {"helsinki_kluuvi (training map)": make_set(None, args.family, args.count, args.seed,
                                                       os.path.join(res_dir, f"heldout_{args.family}_{args.seed}.npz")),
            "zug_bahnhof (never trained on)": make_set(SECOND_MAP, args.family, args.count, args.seed,
                                                      os.path.join(res_dir, f"zug_{args.family}_{args.seed}.npz"))}
    results = {}
    for name, path in sets.items():
        r = evaluate(policy, path, args.samples, args.seed, temperature)
        results[name] = r
        for label, x in r.items():
            if not isinstance(x, dict):
                continue
            print(f"{name:32s} {label:22s} feasible {x['feasible']:6.1%}  mean gap {100 * x['mean_gap']:6.2f} %  "
                  f"median {100 * x['median_gap']:6.2f} %  p90 {100 * x['p90_gap']:6.2f} %  "
                  f"{x['ms_per_scenario']:.3f} ms/scenario")
    with open(os.path.join(res_dir, f"eval_{args.name}.json"), "w") as fh:
        json.dump({"params": args.params, "args": vars(args), "temperature": temperature,
                   "validation_sweep": sweep, "results": results}, fh, indent=2)
    return results


if __name__ == "__main__":
    main()
