"""The runner of the experiments: ``python -m experiments NAME [ARGS]`` runs one (``NAME --help``: its options);
``python -m experiments`` lists them. Each also runs as its module, ``python -m experiments.paper.curves ARGS``
or ``python -m experiments.studies.baselines ARGS``.

The paper's (section 6) take ``--budget quick|full`` (see :mod:`experiments.paper.suite`) and skip the training
runs they find; ``all`` runs them in the table's order, then ``report`` (not at ``--budget quick``).
``experiments/REPORT.md`` sets their results beside the paper's.
"""
from __future__ import annotations

import importlib
import sys

# name -> (module, arguments put first, what it makes). Fixed: a new experiment is one line here.
PAPER = {
    "curves": ("experiments.paper.curves", (), "Figs 5-7: the RL algorithms' learning curves"),
    "ablation": ("experiments.paper.curves", ("--figure", "ablation"), "Figs 8-10: the ablation's learning curves "
                 "(EHR, NPE; = curves --figure ablation)"),
    "table3": ("experiments.paper.table3", (), "Table 3: every method's plans of held-out s1 scenarios"),
    "timing": ("experiments.paper.solve_time", (), "Tables 4-5: solve time and CPU utilisation against paths per "
                                                   "pair"),
    "weights": ("experiments.paper.cost_weights", (), "Figs 11-14: the cost weights"),
    "plasticity": ("experiments.studies.plasticity", (), "the task-switch study of NPE's plasticity claim"),
    "rescore": ("experiments.paper.rescore", (), "Figs 5-10 and Table 3 re-scored from the committed runs, no "
                                                 "training; then report"),
    "report": ("experiments.paper.report", (), "experiments/REPORT.md from the results on disk"),
}
STUDIES = {
    "baselines": ("experiments.studies.baselines", (), "the RL baselines beside GSPPO at equal env steps"),
    "tune-baselines": ("experiments.studies.tune_baselines", (), "the baselines' hyperparameter grids, on a "
                                                                 "validation set"),
    "anytime": ("experiments.studies.anytime", (), "mean gap against time per scenario, every planner, s1-s5"),
    "certify": ("experiments.studies.certify", (), "s4 / s5 plans with proven bounds: share optimal, certified "
                                                   "gaps"),
    "imitation": ("experiments.studies.imitation", (), "cloning exact plans, and DAgger (how the shipped policy "
                                                       "was made)"),
    "policy-sizes": ("experiments.studies.policy_sizes", (), "policies side by side on every size and map"),
    "best-of-64": ("experiments.studies.best_of_64", (), "64 rollouts split between unit orders and samples"),
    "evaluate-policy": ("experiments.studies.evaluate_policy", (), "one policy's held-out evaluation"),
    "gym-speed": ("experiments.studies.gym_speed", (), "the gymnasium doors' env steps/s, raw and under "
                                                       "MaskablePPO"),
    "train-speed": ("experiments.studies.train_speed", (), "training throughput of two commits, alternating"),
    "train-profile": ("experiments.studies.train_profile", (), "where one GSPPO update spends its time"),
    "city-maps": ("experiments.studies.city_maps", (), "load_map and wta assign on every map, all-pairs paths "
                                                       "cached or recomputed"),
    "stalled-seed": ("experiments.studies.stalled_seed", (), "GSPPO's stalled 4.3 M-step seed: its curve, plans, "
                                                            "diagnostics, and whether it can still learn"),
    "gpu-check": ("experiments.studies.gpu_check", (), "the GPU figures in one call (experiments/gpu_check.sh)"),
}
COMMANDS = {**PAPER, **STUDIES}
ALL = ("curves", "ablation", "table3", "timing", "weights", "plasticity")  # what `all` runs, then `report`


def table() -> str:
    """The names, what each makes and the module that makes it."""
    width = max(map(len, (*COMMANDS, "all")))
    lines = ["python -m experiments NAME [ARGS]   (NAME --help: its options; each also runs as python -m MODULE)", "",
             "the paper:"]
    lines += [f"  {name:{width}}  {what} ({module})" for name, (module, _, what) in PAPER.items()]
    lines.append(f"  {'all':{width}}  {', '.join(ALL)}, then report")
    lines += ["", "studies:"]
    lines += [f"  {name:{width}}  {what} ({module})" for name, (module, _, what) in STUDIES.items()]
    return "\n".join(lines)


def run(name: str, args: list[str]) -> int:
    """Run one experiment's ``main`` with ``args`` (after the table's own arguments for it)."""
    module, first, _ = COMMANDS[name]
    sys.argv[0] = f"python -m experiments {name}"  # what its --help calls it
    out = importlib.import_module(module).main([*first, *args])
    return out if isinstance(out, int) else 0


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(table())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in (*COMMANDS, "all"):
        print(table(), file=sys.stderr)
        print(f"\nunknown experiment {name!r}", file=sys.stderr)
        return 2
    if name != "all":
        return run(name, rest)
    for step in ALL:
        print(f"== python -m experiments {step} {' '.join(rest)}", flush=True)
        run(step, rest)
    if "quick" not in rest:
        run("report", [])
    return 0


if __name__ == "__main__":
    sys.exit(main())
