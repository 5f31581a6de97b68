"""Held-out evaluation of a trained policy against the exact optimum.

First the sampling temperature of ``--samples`` is chosen on a validation set (the training map, another
seed: 500), never on the sets reported. Then for each evaluation set (drawn with a seed the training never
saw, on the training map and on a map the policy never trained on): solve exactly, plan greedily, with
``--samples`` (target sampling at the chosen temperature, and joint sampling at T = 1 for comparison), and
with repair -- greedy plans with the cover guard (the default) and, as ``greedy-unguarded``, without it --
and report the feasible share and the mean optimality gap ``J / J* - 1`` over scenarios where the plan is
feasible (an infeasible plan is a failure, not a gap). Writes
``experiments/results/eval_<name>.json`` and prints a table.

    python -m experiments evaluate-policy --params checkpoints/default/params.msgpack
"""
from __future__ import annotations

import argparse
import os
import time

from experiments import common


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
    p, data, exact = common.load(val_path)
    sweep = {}
    for temp in temperatures:
        sweep[temp] = decode(policy, p, data, exact, samples, seed, temperature=temp)
        print(f"validation: best of {samples} at T = {temp:g}: feasible {sweep[temp]['feasible']:6.1%}, mean gap "
              f"{100 * sweep[temp]['mean_gap']:.2f} %", flush=True)
    best = min(temperatures, key=lambda t: (-sweep[t]["feasible"], sweep[t]["mean_gap"]))
    return best, {str(t): v for t, v in sweep.items()}


def evaluate(policy, set_path, samples, seed, temperature):
    p, data, exact = common.load(set_path)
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
    ap.add_argument("--params", default=common.DEFAULT_RUN)
    ap.add_argument("--family", default="s1")
    ap.add_argument("--count", type=int, default=256)
    ap.add_argument("--seed", type=int, default=999, help="seed of the held-out sets (training used 0)")
    ap.add_argument("--val-seed", type=int, default=500, help="seed of the validation set that picks T")
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--temperatures", default="2,5,10,20",
                    help="sampling temperatures tried on the validation set (one value: no sweep)")
    ap.add_argument("--name", default="default")
    args = ap.parse_args(argv)
    from wta_jax.policy import load_policy

    policy = load_policy(args.params)
    temps = [float(t) for t in args.temperatures.split(",")]
    sweep = {}
    if len(temps) == 1:
        temperature = temps[0]
    else:
        val = common.validation_set(args.family, args.count, args.val_seed)
        temperature, sweep = choose_temperature(policy, val, args.samples, args.seed, temps)
        print(f"chosen on the validation set: T = {temperature:g}")
    sets = {"helsinki_kluuvi (training map)": common.held_out_set(args.family, "helsinki", args.count, args.seed),
            "zug_bahnhof (never trained on)": common.held_out_set(args.family, "zug", args.count, args.seed)}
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
    common.write_result(common.RESULTS, f"eval_{args.name}", {
        "params": args.params, "args": vars(args), "temperature": temperature, "validation_sweep": sweep,
        "results": results})
    return results


if __name__ == "__main__":
    main()
