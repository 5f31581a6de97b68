"""Every table of ``experiments/REPORT.md`` recomputed from the committed runs, without training.

The paper's runs at the full budget are kept in git (``checkpoints/paper/<family>_<algo>_<steps>/``: each seed's
exported policy, ``config.json`` and ``metrics.csv``); the held-out sets are drawn again from their seeds where
they are missing (:func:`experiments.common.make_set`: the same scenarios every time) and solved exactly. This
reruns the scoring of Figs 5-10 and Table 3 with training turned off, each artefact with the algorithms whose
runs are on disk (the others are named, never trained; an artefact with none has its table written again from its
JSON), then writes the report. Tables 4-5 time the planners and the plasticity study trains in its own program:
neither is a re-scoring, and their committed results stay as they are.

    python -m experiments rescore                  # every family whose runs are on disk
    python -m experiments rescore --families s1    # one family
"""
from __future__ import annotations

import argparse
import os
import time

from experiments import common
from experiments.paper import curves, report, suite, table3


def present_runs(budget: suite.Budget, family: str, algos: tuple[str, ...]) -> tuple[list[str], list[str]]:
    """``(algorithms with a finished run, algorithms without)`` of a family at ``budget``."""
    have = [a for a in algos if common.finished(suite.run_folder(budget, family, a))]
    return have, [a for a in algos if a not in have]


def redraw(results: str, name: str) -> bool:
    """An artefact whose runs are not on disk: its Markdown table written again from its JSON, so that every
    table has the current layout (sample standard deviations). False where it has no JSON."""
    import json

    path = os.path.join(results, name + ".json")
    if not os.path.exists(path):
        return False
    with open(path, encoding="utf-8") as fh:
        doc = json.load(fh)
    from wta_jax.io import atomic_write_text

    if name == table3.NAME:
        text = table3.markdown(doc)
    else:
        cmd = (f"python -m experiments curves --figure {doc['kind']} --families {doc['family']} "
               f"--budget {doc['budget']}")
        text = curves.markdown(doc, name, cmd)
    atomic_write_text(os.path.join(results, name + ".md"), text.rstrip() + "\n")
    return True


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--families", nargs="+", default=["s1", "s2", "s3"], choices=["s1", "s2", "s3"])
    ap.add_argument("--no-report", action="store_true", help="leave experiments/REPORT.md as it is")
    suite.add_budget_args(ap)
    args = ap.parse_args(argv)
    budget = suite.budget_of(args)
    budget_args = ["--budget", args.budget, "--runs", budget.runs, "--results", budget.results]
    jobs = []  # (artefact, script, its arguments, the algorithms it lacks)
    for family in args.families:
        for figure, algos in (("comparison", suite.ALGORITHMS), ("ablation", suite.ABLATION)):
            present, lacking = present_runs(budget.for_family(family), family, algos)
            jobs.append((curves.artefact_name(figure, family), curves.main, present, lacking,
                         ["--figure", figure, "--families", family, "--algos", *present, *budget_args]))
    if "s1" in args.families:
        present, lacking = present_runs(budget, "s1", suite.ALGORITHMS)
        jobs.append((table3.NAME, table3.main, present, lacking, ["--algos", *present, *budget_args]))
    common.TRAINING["allowed"] = False
    started = time.perf_counter()
    done, skipped = [], []
    try:
        for name, fn, present, lacking, fn_args in jobs:
            if not present:
                how = "its tables redrawn from its JSON" if redraw(budget.results, name) else "not run"
                skipped.append(f"{name}: no run of {', '.join(lacking)} in {common.rel(budget.runs)} ({how})")
                continue
            print(f"== {name}: {', '.join(present)}" + (f" (no run of {', '.join(lacking)})" if lacking else ""),
                  flush=True)
            fn(fn_args)
            done.append(name + (f" (without {', '.join(lacking)})" if lacking else ""))
    finally:
        common.TRAINING["allowed"] = True
    if not args.no_report:  # the full budget's report is experiments/REPORT.md; another budget's lies in its results
        report.main([] if args.budget == "full" else
                    ["--results", budget.results, "--out", os.path.join(budget.results, "REPORT.md")])
    print(f"rescored {len(done)} artefact(s) in {(time.perf_counter() - started) / 60:.1f} min: "
          f"{', '.join(done) or 'none'}")
    for line in skipped:
        print(f"  skipped {line}")
    return 0 if done else 1


if __name__ == "__main__":
    raise SystemExit(main())
