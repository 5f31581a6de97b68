"""Figs 5-10 of the paper: learning curves on s1, s2, s3 of the RL algorithms (``--figure comparison``: GSPPO,
PPO, Rainbow DQN, SAC, CrossQ; Figs 5-7) and of the ablation (``--figure ablation``: gsppo, ppo-ehr, ppo-npe,
ppo; Figs 8-10).

Every algorithm trains the budget's seeds (vmapped in one program) for the same environment steps per seed on
the family's 1,000-scenario training set. The y axis is the paper's normalised reward ``-(J / J* - 1)`` of the
episodes finished in each update (``normalised_reward`` of ``metrics.csv``, ``J*`` the exact optimum of each
training scenario; 0 is the best possible; an infeasible plan's ``J`` carries its violation penalty), the mean
over seeds with a 95 % bootstrap band over seeds. Beside the curve: each seed's exported policy planned greedily
on the family's held-out scenarios (bundled map, seed 999), gap to the exact optimum.

Writes ``<results>/fig<N>_<figure>_<family>.json``, ``.md`` and ``.png``; runs already trained are reused (the
two figures share their gsppo and ppo runs).

    python -m experiments curves --budget full --families s1 s2 s3
    python -m experiments ablation --families s1 --budget quick    # = curves --figure ablation
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from experiments import common
from experiments.paper import suite

TAIL = 0.1  # the share of the last updates whose normalised reward is the run's final figure
HELDOUT = {"heldout": False, "heldout_zug": True}  # result key: Zug (a map never trained on) or the bundled map


def artefact_name(figure: str, family: str) -> str:
    return f"fig{suite.FIGURE_OF[figure, family]}_{figure}_{family}"


def run_family(figure: str, family: str, budget: suite.Budget, algos: tuple[str, ...]) -> dict:
    budget = budget.for_family(family)
    set_path = suite.training_set(family, budget)
    reused = [a for a in algos if common.finished(suite.run_folder(budget, family, a))]
    runs = {a: suite.train(a, set_path, suite.run_folder(budget, family, a), budget) for a in algos}
    scored = {key: common.load(suite.heldout_set(family, budget, zug=zug)) for key, zug in HELDOUT.items()}
    doc = {"figure": suite.FIGURE_OF[figure, family], "kind": figure, "family": family, **budget.record(),
           "train_set": common.rel(set_path), "reused_runs": reused, "runs": {}, "curves": {},
           "final": {},
           **{key: {} for key in HELDOUT}}
    doc["myopic"] = {key: suite.myopic_scores(p, data, exact) for key, (p, data, exact) in scored.items()}
    for algo, out in runs.items():
        rows = suite.read_metrics(out)
        c = suite.curve(rows, "normalised_reward", budget.seeds)
        per_seed = np.asarray(c["per_seed"])  # [seeds, updates]
        tail = max(1, int(round(TAIL * per_seed.shape[1])))
        final = np.nanmean(per_seed[:, -tail:], axis=1)
        feas = suite.curve(rows, "feasible_share", budget.seeds)
        doc["runs"][algo] = common.run_record(out)
        doc["curves"][algo] = {"env_steps": c["env_steps"], "mean": c["mean"], "lo": c["lo"], "hi": c["hi"],
                               "feasible_share": feas["mean"]}
        doc["final"][algo] = {"normalised_reward": final.tolist(), "updates_averaged": tail,
                              "feasible_share": np.nanmean(np.asarray(feas["per_seed"])[:, -tail:], 1).tolist()}
        for key, (p, data, exact) in scored.items():
            doc[key][algo] = [suite.greedy_scores(os.path.join(out, f"params_seed{s}.msgpack"), p, data, exact)
                              for s in range(budget.seeds)]
    return doc


def markdown(doc: dict, name: str, cmd: str) -> str:
    fam, kind = doc["family"], doc["kind"]
    lines = [f"### Fig. {doc['figure']}: {kind} on {fam}", "",
             f"{doc['seeds']} seeds per algorithm, {doc['env_steps_per_seed']:,} environment steps per seed "
             f"(budget {doc['budget']}), training set `{doc['train_set']}` ({doc['train_scenarios']} scenarios); "
             f"`{cmd}`. Final: the mean of the last {100 * TAIL:.0f} % of the updates; held out: greedy plans of "
             f"{doc['heldout_scenarios']} {fam} scenarios with the cover guard, gap to the exact optimum, on the "
             f"bundled map (seed 999: scenarios never trained on) and on Zug (a map never trained on); the "
             f"feasible share with the guard, and without it in brackets. Mean +- sample std over seeds.", "",
             f"![{name}]({name}.png)", "",
             "| algorithm | final normalised reward | final feasible share | held-out gap % | feasible (unguarded) "
             "| Zug gap % | Zug feasible (unguarded) | wall time (all seeds) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]

    def held_out(seeds):  # gap, then feasible shares, of each seed's greedy plans
        if not seeds:
            return "n/a | n/a"
        fg = np.mean([h["guarded"]["feasible"] for h in seeds])
        fu = np.mean([h["unguarded"]["feasible"] for h in seeds])
        return f"{suite.pm([h['guarded']['mean_gap'] for h in seeds], 100)} | {fg:.1%} ({fu:.1%})"

    for algo, fin in doc["final"].items():
        lines.append(f"| {algo} | {suite.pm(fin['normalised_reward'], digits=4)} | "
                     f"{suite.pm(fin['feasible_share'], 100, 1)} % | {held_out(doc['heldout'][algo])} | "
                     f"{held_out(doc.get('heldout_zug', {}).get(algo))} | "
                     f"{doc['runs'][algo]['seconds'] / 60:.1f} min |")
    if "myopic" in doc:  # the yardstick of no learning, on the same held-out scenarios
        gap = lambda m: f"{100 * m['mean_gap']:.2f} | {m['feasible']:.1%}"  # noqa: E731
        lines.append(f"| myopic greedy heuristic (no learning) | | | {gap(doc['myopic']['heldout'])} | "
                     f"{gap(doc['myopic']['heldout_zug'])} | |")
    return "\n".join(lines)


def draw(doc: dict, out: str) -> None:
    series = {algo: (algo, np.asarray(c["env_steps"]), c["mean"], c["lo"], c["hi"])
              for algo, c in doc["curves"].items()}
    # The last stretch on a linear scale: down to -0.5, or to the best algorithm's final level if lower.
    best_final = max(float(np.nanmean(f["normalised_reward"])) for f in doc["final"].values())
    suite.draw_reward_curves(
        series, out, f"Fig. {doc['figure']}: {doc['kind']}, {doc['family']} ({doc['seeds']} seeds, mean and 95 % "
        f"bootstrap band)", (min(-0.5, 1.5 * best_final), 0.02), "the same, linear, the last stretch")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--figure", choices=("comparison", "ablation"), default="comparison")
    ap.add_argument("--families", nargs="+", default=["s1", "s2", "s3"], choices=["s1", "s2", "s3"])
    ap.add_argument("--algos", nargs="+", default=None, help="a subset of the figure's algorithms")
    suite.add_budget_args(ap)
    args = ap.parse_args(argv)
    budget = suite.budget_of(args)
    algos = tuple(args.algos or (suite.ALGORITHMS if args.figure == "comparison" else suite.ABLATION))
    docs = {}
    for family in args.families:
        started = time.perf_counter()
        name = artefact_name(args.figure, family)
        doc = run_family(args.figure, family, budget, algos)
        cmd = f"python -m experiments curves --figure {args.figure} --families {family} --budget {budget.name}"
        draw(doc, os.path.join(budget.results, f"{name}.png"))
        common.write_result(budget.results, name, doc, markdown(doc, name, cmd), started)
        docs[family] = doc
    return docs


if __name__ == "__main__":
    main()
