"""The RL baselines beside GSPPO at equal environment steps: train (skipped where a run exists), then greedy
plans on held-out s1 sets of the training map (Helsinki, seed 999) and of a map never trained on (Zug).

    python experiments/baselines.py                                  # the issue's budget: 4,300,800 steps, 3 seeds
    python experiments/baselines.py --env-steps 1792000 --seeds 1    # what one session's CPU allowed

Each run is a `wta train` subprocess (a fresh process per run); its folder is
``checkpoints/baselines/<algo>_<env_steps>_<seeds>``. Writes ``experiments/results/baselines.json`` and
``baselines.md``: per policy and set, greedy plans with and without the cover guard (feasible share, mean gap
to the exact optimum), beside the shipped GSPPO policy and the myopic greedy heuristic.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)

from evaluate_policy import SECOND_MAP, load, make_set  # noqa: E402

TRAIN_SET = os.path.join(HERE, "results", "sets", "train_s1_1000_0.npz")


def train(algo: str, env_steps: int, seeds: int, extra: list[str]) -> str:
    out = os.path.join(ROOT, "checkpoints", "baselines", f"{algo}_{env_steps}_{seeds}")
    if os.path.exists(os.path.join(out, "params.msgpack")):
        print(f"{algo}: run exists in {out}", flush=True)
        return out
    resume = ["--resume"] if os.path.exists(os.path.join(out, "ckpt")) else []
    cmd = [os.path.join(os.path.dirname(sys.executable), "wta"), "train", "--algo", algo, "--set", TRAIN_SET,
           "--env-steps", str(env_steps), "--seeds", str(seeds), "--out", out, *resume, *extra]
    print(" ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algos", nargs="+", default=["rainbow", "sac", "crossq"])
    ap.add_argument("--env-steps", type=int, default=4_300_800, help="per seed (GSPPO's default run: 4,300,800)")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--count", type=int, default=256)
    args = ap.parse_args(argv)
    if not os.path.exists(TRAIN_SET):
        make_set(None, "s1", 1000, 0, TRAIN_SET)
    sets = {"helsinki": make_set(None, "s1", args.count, 999, os.path.join(HERE, "results", "sets",
                                                                          f"heldout_s1_{args.count}_999.npz")),
            "zug": make_set(SECOND_MAP, "s1", args.count, 999, os.path.join(HERE, "results", "sets",
                                                                           f"zug_s1_{args.count}_999.npz"))}
    runs = {a: train(a, args.env_steps, args.seeds, []) for a in args.algos}
    from wta_jax.evaluate import gap_to_exact
    from wta_jax.plan import load_policy, plan_set
    from wta_jax.solvers import solve

    results = {"env_steps_per_seed": args.env_steps, "seeds": args.seeds, "sets": {}, "runs": {}}
    for algo, out in runs.items():
        with open(os.path.join(out, "config.json"), encoding="utf-8") as fh:
            summary = json.load(fh)["summary"]
        results["runs"][algo] = {"folder": os.path.relpath(out, ROOT), "seconds": summary["seconds"],
                                 "env_steps": summary["env_steps"], "updates": summary["updates"]}
    policies = {"gsppo (shipped)": os.path.join(ROOT, "checkpoints", "default", "params.msgpack")}
    for algo, out in runs.items():
        for s in range(args.seeds):
            policies[f"{algo} seed {s}"] = os.path.join(out, f"params_seed{s}.msgpack")
    for name, path in sets.items():
        p, data, exact = load(path)
        rows = {}
        g = solve("greedy", p, data)
        rows["myopic greedy heuristic"] = gap_to_exact(data, p, g.target, g.path, exact)
        for label, file in policies.items():
            pol = load_policy(file)
            for guard in (True, False):
                t0 = time.perf_counter()
                t, q = plan_set(pol, p, data, 0, guard=guard)
                rows[f"{label}{'' if guard else ' unguarded'}"] = {
                    **gap_to_exact(data, p, t, q, exact), "seconds": time.perf_counter() - t0}
        results["sets"][name] = rows
        for label, r in rows.items():
            print(f"{name:9s} {label:32s} feasible {r['feasible']:6.1%}  mean gap {100 * r['mean_gap']:6.2f} %",
                  flush=True)
    with open(os.path.join(HERE, "results", "baselines.json"), "w") as fh:
        json.dump(results, fh, indent=2)
    lines = [f"Greedy plans, {args.count} held-out s1 scenarios per map; baselines trained {args.env_steps:,} env "
             f"steps per seed on the 1,000-scenario Helsinki training set (`python experiments/baselines.py "
             f"--env-steps {args.env_steps} --seeds {args.seeds}`).", "",
             "| policy | Helsinki feasible | Helsinki mean gap | Zug feasible | Zug mean gap |",
             "| --- | --- | --- | --- | --- |"]
    for label in results["sets"]["helsinki"]:
        h, z = results["sets"]["helsinki"][label], results["sets"]["zug"][label]
        lines.append(f"| {label} | {h['feasible']:.1%} | {100 * h['mean_gap']:.2f} % | {z['feasible']:.1%} | "
                     f"{100 * z['mean_gap']:.2f} % |")
    lines += ["", "| run | updates | env steps per seed | wall time |", "| --- | --- | --- | --- |"]
    for algo, r in results["runs"].items():
        lines.append(f"| {algo} | {r['updates']} | {r['env_steps']:,} | {r['seconds'] / 60:.1f} min |")
    with open(os.path.join(HERE, "results", "baselines.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    return results


if __name__ == "__main__":
    main()
