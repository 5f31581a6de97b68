"""Held-out evaluation of a trained policy against the exact optimum (issue: GSPPO quality targets).

For each evaluation set (drawn with a seed the training never saw, on the training map and on a map the policy
never trained on): solve exactly, plan greedily and with ``--samples``, and report the feasible share and the
mean optimality gap ``J / J* - 1`` over scenarios where the plan is feasible (an infeasible plan is a
failure, not a gap). Writes ``experiments/results/eval_<name>.json`` and prints a table.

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
        params = Params().to_dict()
        write_set(out, generate_set(load_map(map_path, params), family, count, seed, params,
                                    workers=os.cpu_count() or 1))
    return out


def evaluate(params_path, set_path, samples, seed):
    import jax

    from wta_jax.env import make_env_data
    from wta_jax.evaluate import gap_to_exact
    from wta_jax.io import load_set, set_params
    from wta_jax.model import scenarios_from_set
    from wta_jax.plan import load_policy, plan_set
    from wta_jax.solvers import solve

    d = load_set(set_path)
    p = set_params(d)
    data = make_env_data(scenarios_from_set(d), p)
    exact = solve("exact", p, data)
    policy = load_policy(params_path)
    out = {"set": os.path.basename(set_path), "scenarios": int(data.num_scenarios),
           "exact_seconds_per_scenario": exact.seconds_per_scenario, "exact_feasible": float(exact.found.mean())}
    for label, s, rep in (("greedy", 0, False), (f"samples{samples}", samples, False),
                          ("greedy+repair", 0, True), (f"samples{samples}+repair", samples, True)):
        plan_set(policy, p, data, s, jax.random.PRNGKey(seed), repair=rep)  # compile
        t0 = time.perf_counter()
        t, q = plan_set(policy, p, data, s, jax.random.PRNGKey(seed), repair=rep)
        sec = time.perf_counter() - t0
        out[label] = {**gap_to_exact(data, p, t, q, exact), "ms_per_scenario": 1000 * sec / data.num_scenarios}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default=os.path.join(ROOT, "checkpoints", "default", "params.msgpack"))
    ap.add_argument("--family", default="s1")
    ap.add_argument("--count", type=int, default=256)
    ap.add_argument("--seed", type=int, default=999, help="seed of the held-out sets (training used 0)")
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--name", default="default")
    args = ap.parse_args(argv)
    res_dir = os.path.join(HERE, "results")
    os.makedirs(res_dir, exist_ok=True)
    sets = {"helsinki_kluuvi (training map)": make_set(None, args.family, args.count, args.seed,
                                                       os.path.join(res_dir, f"heldout_{args.family}_{args.seed}.npz")),
            "zug_bahnhof (never trained on)": make_set(SECOND_MAP, args.family, args.count, args.seed,
                                                      os.path.join(res_dir, f"zug_{args.family}_{args.seed}.npz"))}
    results = {}
    for name, path in sets.items():
        r = evaluate(args.params, path, args.samples, args.seed)
        results[name] = r
        for label in ("greedy", f"samples{args.samples}", "greedy+repair", f"samples{args.samples}+repair"):
            x = r[label]
            print(f"{name:32s} {label:10s} feasible {x['feasible']:6.1%}  mean gap {100 * x['mean_gap']:6.2f} %  "
                  f"median {100 * x['median_gap']:6.2f} %  p90 {100 * x['p90_gap']:6.2f} %  "
                  f"{x['ms_per_scenario']:.3f} ms/scenario")
    with open(os.path.join(res_dir, f"eval_{args.name}.json"), "w") as fh:
        json.dump({"params": args.params, "args": vars(args), "results": results}, fh, indent=2)
    return results


if __name__ == "__main__":
    main()
