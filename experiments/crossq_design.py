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
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)

import screen  # noqa: E402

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
    chosen = {name: VARIANTS[name] for name in args.variants}
    # A variant that names no --policy-delay runs with the screens' own 3 (the default until the third screen).
    screen.train_variants(args.runs, args.updates, {
        name: ("crossq", opts + ([] if "--policy-delay" in opts else ["--policy-delay", "3"]))
        for name, (opts, _) in chosen.items()})
    rows, _ = screen.evaluate_variants(args.runs, chosen)
    command = screen.command("crossq_design.py", args, 150, FIRST_SCREEN, "crossq_design")
    print(screen.write_results(
        args.name, args.updates, rows,
        f"CrossQ critic designs, {args.updates} updates each (`{command}`): mean training final J of the "
        "stochastic episodes (all-reserve plans cost 40), and the greedy plans on the validation set (256 Helsinki "
        "s1 scenarios, seed 555); the critic loss of the last 10 updates and its largest after the first tenth of "
        "the run."))


if __name__ == "__main__":
    main()
