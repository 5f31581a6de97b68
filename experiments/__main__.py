"""The paper's experiments (section 6), one subcommand per artefact; each skips the training runs it finds.

    python -m experiments all --budget full      # the whole suite (resumable: rerun after an interruption)
    python -m experiments curves --families s1   # Figs 5-7 (comparison); --figure ablation: Figs 8-10
    python -m experiments table3                 # Table 3 (held-out s1 plans of every method)
    python -m experiments timing                 # Tables 4-5 (solve time and CPU utilisation vs paths per pair)
    python -m experiments weights                # Figs 11-14 (cost weights)
    python -m experiments plasticity             # the task-switch study of NPE's plasticity claim
    python -m experiments report                 # experiments/REPORT.md from the results on disk

Every subcommand takes ``--budget quick|full`` (see :mod:`experiments.suite`); ``all`` runs them in the order
above. ``experiments/REPORT.md`` sets the results beside the paper's.
"""
from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main(argv=None) -> int:
    import importlib

    def script(module: str, *first: str):
        return lambda rest: importlib.import_module(f"experiments.{module}").main([*first, *rest])

    argv = list(sys.argv[1:] if argv is None else argv)
    commands = {"curves": script("curves"), "ablation": script("curves", "--figure", "ablation"),
                "table3": script("table3"), "timing": script("solve_time"), "weights": script("cost_weights"),
                "plasticity": script("plasticity"), "report": script("report")}
    if not argv or argv[0] not in (*commands, "all"):
        print(__doc__)
        return 2
    name, rest = argv[0], argv[1:]
    if name != "all":
        commands[name](rest)
        return 0
    for step in ("curves", "ablation", "table3", "timing", "weights", "plasticity"):
        print(f"== python -m experiments {step} {' '.join(rest)}", flush=True)
        commands[step](rest)
    if "quick" not in rest:
        commands["report"]([])
    return 0


if __name__ == "__main__":
    sys.exit(main())
