"""How to put batch renormalisation into a discrete, option-scoring CrossQ critic: short runs of each design,
their training curves and their greedy plans on the validation set.

    python experiments/crossq_design.py                  # 150 updates a run (268,800 env steps), ~3 min each
    python experiments/crossq_design.py --runs DIR       # where the runs live (a rerun skips finished ones)

Every run is ``wta train --algo crossq`` on the 1,000-scenario Helsinki training set at the defaults (lr 3e-4,
initial temperature 0.01) with the options below; the table gives the mean training final ``J`` (stochastic
episodes) over updates 41-50, 91-100 and the last 10, the critic loss, and the greedy plans' gap on the
validation set (Helsinki s1, seed 555), with and without the cover guard. Writes
``experiments/results/crossq_design.json`` and ``.md`` (``--name``).

The first screen (150 updates, the first ten variants) counted the terminal next states in the statistics
(``--norm-terminal``), as every CrossQ run did then; the second (``--updates 300 --name crossq_design_300``
with the variants it names) found that this is what made the normalised critics diverge. The third
(``--updates 1000 --name crossq_design_1000``, the full default budget) asks how many gradient steps the actor
and the critics need: a short run's 4 critic steps per 1,792 env steps leave the authors' policy delay of 3
only 1,333 policy steps in all. A variant that names no ``--policy-delay`` runs with 3, the default of every
screen until the third chose 1.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)

from evaluate_policy import load, make_set  # noqa: E402

# name -> (wta train options, what it is)
VARIANTS = {
    "separate": (["--critic-norm", "separate", "--norm-terminal", "--no-norm-weights"],
                 "reserve and option layers normalised apart (the first design)"),
    "separate, actor joint": (["--critic-norm", "separate", "--norm-terminal", "--no-norm-weights",
                               "--actor-stats", "joint"],
                              "... the policy reads the critics with the joint batch's statistics"),
    "separate, actor running": (["--critic-norm", "separate", "--norm-terminal", "--no-norm-weights",
                                 "--actor-stats", "running"],
                                "... the policy reads the critics in inference mode"),
    "separate, plain BN": (["--critic-norm", "separate", "--norm-terminal", "--no-norm-weights",
                            "--brn-warmup", "1.0"],
                           "... batch normalisation for the whole run (no renormalisation)"),
    "separate, plain BN, actor joint": (["--critic-norm", "separate", "--norm-terminal", "--no-norm-weights",
                                         "--brn-warmup", "1.0",
                                         "--actor-stats", "joint"], ""),
    "shared": (["--critic-norm", "shared", "--norm-terminal", "--no-norm-weights"],
               "the reserve is one more option of the normalised layer, one output layer (the default)"),
    "shared, weighted": (["--critic-norm", "shared", "--norm-terminal", "--norm-weights"],
                         "... statistics over (s, a) and (s', a' ~ pi), as CrossQ's batches"),
    "shared, weighted, actor joint": (["--critic-norm", "shared", "--norm-terminal", "--norm-weights",
                                       "--actor-stats", "joint"], ""),
    "shared, weighted, actor running": (["--critic-norm", "shared", "--norm-terminal", "--norm-weights",
                                         "--actor-stats", "running"], ""),
    "none": (["--critic-norm", "none"], "no normalisation: SAC without target networks"),
    "shared, no terminal": (["--critic-norm", "shared", "--no-norm-weights", "--no-norm-terminal"],
                            "... terminal next states (never bootstrapped from) left out of the statistics"),
    "shared, weighted, no terminal": (["--critic-norm", "shared", "--norm-weights", "--no-norm-terminal"], ""),
    "shared, plain BN": (["--critic-norm", "shared", "--norm-terminal", "--no-norm-weights", "--brn-warmup", "1.0"],
                         "... batch normalisation for the whole run"),
    "shared, no terminal, momentum 0.9": (["--critic-norm", "shared", "--no-norm-weights", "--no-norm-terminal",
                                           "--brn-momentum", "0.9"], ""),
    "shared, no terminal, delay 1": (["--critic-norm", "shared", "--no-norm-weights", "--no-norm-terminal",
                                      "--policy-delay", "1"],
                                     "... a policy and temperature step after every critic step (the authors' "
                                     "delay of 3 leaves the actor a third of a short run's few gradient steps)"),
    "shared, no terminal, delay 1, 8 steps": (["--critic-norm", "shared", "--no-norm-weights", "--no-norm-terminal",
                                               "--policy-delay", "1", "--grad-steps", "8"],
                                              "... and 8 gradient steps an update instead of 4"),
}
FIRST_SCREEN = list(VARIANTS)[:10]  # the 150-update screen of crossq_design.md


def folder(name: str) -> str:
    return name.replace(", ", "_").replace(" ", "-")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=150)
    ap.add_argument("--runs", default=None, help="where the runs live (default checkpoints/crossq_design, with "
                                                 "_UPDATES appended unless 150)")
    ap.add_argument("--variants", nargs="+", default=FIRST_SCREEN, choices=list(VARIANTS))
    ap.add_argument("--name", default="crossq_design", help="results file name in experiments/results/")
    args = ap.parse_args(argv)
    if args.runs is None:
        args.runs = os.path.join(ROOT, "checkpoints", "crossq_design" + ("" if args.updates == 150 else
                                                                         f"_{args.updates}"))
    train_set = make_set(None, "s1", 1000, 0, os.path.join(HERE, "results", "sets", "train_s1_1000_0.npz"))
    valid = make_set(None, "s1", 256, 555, os.path.join(HERE, "results", "sets", "valid_s1_256_555.npz"))
    wta = os.path.join(os.path.dirname(sys.executable), "wta")
    for name in args.variants:
        out = os.path.join(args.runs, folder(name))
        if not os.path.exists(os.path.join(out, "params.msgpack")):
            delay = [] if "--policy-delay" in VARIANTS[name][0] else ["--policy-delay", "3"]  # the screens' own
            subprocess.run([wta, "train", "--algo", "crossq", "--set", train_set, "--updates", str(args.updates),
                            "--out", out, *VARIANTS[name][0], *delay], check=True)
    from wta_jax.evaluate import gap_to_exact
    from wta_jax.plan import load_policy, plan_set

    p, data, exact = load(valid)
    rows = []
    for name in args.variants:
        out = os.path.join(args.runs, folder(name))
        with open(os.path.join(out, "metrics.csv"), encoding="utf-8") as fh:
            log = list(csv.DictReader(fh))
        J = np.array([float(r["mean_final_J"]) for r in log])
        loss = np.array([float(r["critic_loss"]) for r in log])
        pol = load_policy(os.path.join(out, "params.msgpack"))
        row = {"variant": name, "options": " ".join(VARIANTS[name][0]), "what": VARIANTS[name][1],
               "J_41_50": float(J[40:50].mean()), "J_91_100": float(J[90:100].mean()),
               "J_last10": float(J[-10:].mean()), "critic_loss_last10": float(loss[-10:].mean()),
               "critic_loss_max": float(loss[len(loss) // 10:].max())}
        for guard in (True, False):
            t, q = plan_set(pol, p, data, 0, guard=guard)
            g = gap_to_exact(data, p, t, q, exact)
            key = "guarded" if guard else "unguarded"
            row[f"{key}_feasible"], row[f"{key}_gap"] = g["feasible"], g["mean_gap"]
            if guard:
                row["reserve_per_scenario"] = float((t < 0).sum(1).mean())
        rows.append(row)
        print(row, flush=True)
    with open(os.path.join(HERE, "results", args.name + ".json"), "w") as fh:
        json.dump({"updates": args.updates, "rows": rows}, fh, indent=2)
    command = "python experiments/crossq_design.py" + (f" --updates {args.updates}" if args.updates != 150 else "")
    if args.variants != FIRST_SCREEN:
        command += " --variants " + " ".join(f"'{v}'" for v in args.variants)
    if args.name != "crossq_design":
        command += f" --name {args.name}"
    lines = [f"CrossQ critic designs, {args.updates} updates each (`{command}`): mean "
             "training final J of the stochastic episodes (all-reserve plans cost 40), and the greedy plans on "
             "the validation set (256 Helsinki s1 scenarios, seed 555); the critic loss of the last 10 updates and its "
             "largest after the first tenth of the run.", "",
             "| variant | options | J, updates 41-50 | 91-100 | last 10 | critic loss, last 10 | max | greedy gap "
             "(guard) | reserve per plan | feasible without guard | gap without guard |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['variant']} | `{r['options']}` | {r['J_41_50']:.2f} | {r['J_91_100']:.2f} | "
                     f"{r['J_last10']:.2f} | {r['critic_loss_last10']:.3g} | {r['critic_loss_max']:.3g} | "
                     f"{100 * r['guarded_gap']:.2f} % | {r['reserve_per_scenario']:.2f} | "
                     f"{r['unguarded_feasible']:.1%} | {100 * r['unguarded_gap']:.2f} % |")
    with open(os.path.join(HERE, "results", args.name + ".md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
