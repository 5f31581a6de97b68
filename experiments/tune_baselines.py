"""The same small search for every RL baseline: learning rate x one key hyperparameter, each run scored by its
greedy plans on a validation set (Helsinki s1, seed 555: neither the training set nor a held-out set).

    python experiments/tune_baselines.py                                     # 150 updates a run (268,800 env steps)
    python experiments/tune_baselines.py --grid replay --updates 1000 --name tuning_replay_1000  # 1.79 M steps

Grids (``--grid``): ``lr`` in {3e-4, 1e-3} x, in the ``first``, Rainbow's ``noisy_sigma`` in {0.1, 0.5} / SAC's
and CrossQ's ``init_alpha`` in {0.001, 0.01}; in ``replay``, every baseline's ``grad_steps`` per update in
{4, 16} (the replay ratio). Runs go to ``checkpoints/tuning/<algo>_<lr>_<key><value>_<updates>`` (a rerun
skips finished ones and resumes an interrupted one from its checkpoint); the table goes to
``experiments/results/<name>.json`` and ``.md`` (default ``tuning``).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)

from evaluate_policy import load, make_set, write_report  # noqa: E402

# The first grid's key hyperparameters: SAC's and CrossQ's initial temperature (in runs this short the
# automatic temperature hardly moves, 1.79M-step CrossQ: 0.010 -> 0.0072, so it sets how sharp the policy
# gets) and Rainbow's noise. The second grid's, the same for all three: gradient steps per update, the replay
# ratio. An update stores 256 x 7 = 1,792 transitions and takes 4 steps of 256 by default, so each transition
# is replayed 0.57 times on average (PPO's epochs use each 4 times), far below the one gradient step per
# environment step of the papers' settings. The gradient steps are not free on this CPU: 16 instead of 4
# made SAC's updates about 2.3 times slower (a 1,000-update run 736 -> 1,711 s, both beside other jobs).
GRIDS = {"first": {"rainbow": ("noisy_sigma", (0.1, 0.5)), "sac": ("init_alpha", (0.001, 0.01)),
                   "crossq": ("init_alpha", (0.001, 0.01))},
         "replay": {algo: ("grad_steps", (4, 16)) for algo in ("rainbow", "sac", "crossq")}}
LRS = (3e-4, 1e-3)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", choices=list(GRIDS), default="first")
    ap.add_argument("--algos", nargs="+", default=["rainbow", "sac", "crossq"])
    ap.add_argument("--updates", type=int, default=150)
    ap.add_argument("--name", default="tuning", help="results file stem in experiments/results/")
    args = ap.parse_args(argv)
    train_set = make_set(None, "s1", 1000, 0, os.path.join(HERE, "results", "sets", "train_s1_1000_0.npz"))
    valid = make_set(None, "s1", 256, 555, os.path.join(HERE, "results", "sets", "valid_s1_256_555.npz"))
    wta = os.path.join(os.path.dirname(sys.executable), "wta")
    runs = []
    for algo in args.algos:
        name, values = GRIDS[args.grid][algo]
        for lr in LRS:
            for v in values:
                out = os.path.join(ROOT, "checkpoints", "tuning", f"{algo}_{lr:g}_{name}{v:g}_{args.updates}")
                if not os.path.exists(os.path.join(out, "params.msgpack")):
                    resume = ["--resume"] if os.path.exists(os.path.join(out, "ckpt")) else []
                    subprocess.run([wta, "train", "--algo", algo, "--set", train_set, "--updates", str(args.updates),
                                    "--lr", str(lr), f"--{name.replace('_', '-')}", str(v), "--out", out, *resume],
                                   check=True)
                runs.append((algo, lr, name, v, out))
    from wta_jax.evaluate import gap_to_exact
    from wta_jax.plan import load_policy, plan_set

    p, data, exact = load(valid)
    rows = []
    for algo, lr, name, v, out in runs:
        t, q = plan_set(load_policy(os.path.join(out, "params.msgpack")), p, data, 0)
        g = gap_to_exact(data, p, t, q, exact)
        with open(os.path.join(out, "config.json"), encoding="utf-8") as fh:
            seconds = json.load(fh)["summary"]["seconds"]
        rows.append({"algo": algo, "lr": lr, name: v, "feasible": g["feasible"], "mean_gap": g["mean_gap"],
                     "seconds": seconds})
        print(f"{algo:8s} lr {lr:g} {name} {v:g}: feasible {g['feasible']:6.1%}, mean gap "
              f"{100 * g['mean_gap']:6.2f} %", flush=True)
    best = {}
    for algo in args.algos:
        mine = [r for r in rows if r["algo"] == algo]
        best[algo] = min(mine, key=lambda r: (-r["feasible"], r["mean_gap"]))
    command = "python experiments/tune_baselines.py" + (f" --grid {args.grid}" if args.grid != "first" else "") \
        + (f" --updates {args.updates}" if args.updates != 150 else "") \
        + (f" --name {args.name}" if args.name != "tuning" else "")
    lines = [f"Validation (256 Helsinki s1 scenarios, seed 555), greedy plans with the guard, after {args.updates} "
             f"updates per run (`{command}`); the best of each algorithm (most feasible, then least gap) in bold.", "",
             "| algo | lr | key hyperparameter | feasible | mean gap | wall time |",
             "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        name = GRIDS[args.grid][r["algo"]][0]
        mark = "**" if r is best[r["algo"]] else ""
        lines.append(f"| {r['algo']} | {r['lr']:g} | {name} {r[name]:g} | {r['feasible']:.1%} | "
                     f"{mark}{100 * r['mean_gap']:.2f} %{mark} | {r['seconds']:.0f} s |")
    write_report(os.path.join(HERE, "results", args.name),
                 {"grid": args.grid, "updates": args.updates, "validation_set": os.path.basename(valid), "rows": rows,
                  "best": best},
                 "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
