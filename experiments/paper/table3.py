"""Table 3 of the paper: the plans of every method on 100 held-out s1 scenarios (the paper's 100 Monte-Carlo
simulations): path length, threat value and total time of the plan, normalised, beside ``J``, the gap to the
exact optimum and the feasible share.

The paper normalises without saying how; here each figure of a plan is divided by the same figure of the exact
optimum's plan of the same scenario, then averaged over the scenarios (so the exact optimum scores 1.0; lower is
not always better: a plan that leaves units in reserve travels less). The RL policies are the s1 runs of Fig. 5
(:mod:`experiments.paper.curves`, trained here where missing), each seed planned greedily with the cover guard, mean
+- sample std over seeds; GSPPO also with the best of 64 sampled rollouts. Beside them: AGA, local search, the myopic
greedy heuristic and the exact optimum. ``J`` and the gap count every scenario whose plan is feasible; the
normalised figures count every scenario.

    python -m experiments table3 --budget full
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from experiments import common
from experiments.paper import suite

NAME = "table3"
# The paper's Table 3 (path length, threat value, total time; normalised, the paper does not say how).
PAPER = {"gsppo": (3.8073, 2.3587, 3.3784), "crossq": (4.6881, 3.6088, 5.2842),
         "rainbow": (5.1942, 3.9406, 5.3791), "sac": (6.2637, 5.8793, 6.0164), "aga": (3.7096, 2.8541, 3.6333)}
FIGURES = ("path_length", "M", "T")  # the paper's path length, threat value, total time


def score(p, data, exact_fig, target, path) -> dict:
    """Per scenario: the plan's figures, and path length, threat and time over the exact optimum's."""
    import jax.numpy as jnp

    from wta_jax.model import cost_set

    f = cost_set(data.scen, data.der, p, jnp.asarray(target), jnp.asarray(path))
    out = {"J": np.asarray(f.J), "feasible": np.asarray(f.feasible)}
    for k in FIGURES:
        ref = np.asarray(getattr(exact_fig, k))
        out[f"{k}_norm"] = np.asarray(getattr(f, k)) / np.where(ref > 0, ref, np.nan)
    return out


def summarise(s: dict, exact) -> dict:
    ok = s["feasible"] & np.asarray(exact.found)
    gap = s["J"][ok] / np.asarray(exact.optimum)[ok] - 1.0
    row = {"feasible": float(s["feasible"].mean()), "mean_J": float(s["J"][ok].mean()) if ok.any() else np.nan,
           "mean_gap": float(gap.mean()) if gap.size else np.nan}
    for k in FIGURES:
        row[k] = float(np.nanmean(s[f"{k}_norm"]))
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algos", nargs="+", default=list(suite.ALGORITHMS), help="the RL algorithms' rows")
    suite.add_budget_args(ap)
    args = ap.parse_args(argv)
    budget = suite.budget_of(args)
    started = time.perf_counter()
    import jax

    from wta_jax.model import cost_set
    from wta_jax.plan import plan_set
    from wta_jax.policy import load_policy
    from wta_jax.solvers import solve

    set_path = suite.training_set("s1", budget)
    runs = {a: suite.train(a, set_path, suite.run_folder(budget, "s1", a), budget) for a in args.algos}
    held = suite.heldout_set("s1", budget)
    p, data, exact = common.load(held)
    import jax.numpy as jnp

    exact_fig = cost_set(data.scen, data.der, p, jnp.asarray(exact.target), jnp.asarray(exact.path))
    rows, seconds = {}, {}

    def add(label, fn):
        (target, path), sec = common.timed(fn)  # the second of two calls: compiling excluded
        seconds[label] = sec / data.num_scenarios
        rows[label] = summarise(score(p, data, exact_fig, target, path), exact)

    rows["exact"] = summarise(score(p, data, exact_fig, exact.target, exact.path), exact)
    seconds["exact"] = exact.seconds_per_scenario
    for method, label in (("ga", "aga"), ("local", "local search"), ("greedy", "myopic greedy")):
        solve(method, p, data)  # compile
        res = solve(method, p, data)
        rows[label] = summarise(score(p, data, exact_fig, res.target, res.path), exact)
        seconds[label] = res.seconds_per_scenario
    per_seed = {}
    for algo, out in runs.items():
        per_seed[algo] = []
        for s in range(budget.seeds):
            pol = load_policy(os.path.join(out, f"params_seed{s}.msgpack"))
            label = f"{algo} seed {s}"
            add(label, lambda pol=pol: plan_set(pol, p, data, 0))
            per_seed[algo].append(label)
        if algo == "gsppo":
            for s in range(budget.seeds):
                pol = load_policy(os.path.join(out, f"params_seed{s}.msgpack"))
                label = f"gsppo best of 64 seed {s}"
                add(label, lambda pol=pol: plan_set(pol, p, data, 64, jax.random.PRNGKey(0)))
                per_seed.setdefault("gsppo best of 64", []).append(label)
    doc = {**budget.record(), "heldout_set": common.rel(held), "rows": rows,
           "seconds_per_scenario": seconds, "per_seed": per_seed,
           "runs": {a: common.run_record(out) for a, out in runs.items()}, "paper": PAPER}
    common.write_result(budget.results, NAME, doc, markdown(doc), started)
    return doc


def markdown(doc: dict) -> str:
    rows, sec = doc["rows"], doc["seconds_per_scenario"]
    lines = ["### Table 3: held-out s1 plans of every method", "",
             f"{doc['heldout_scenarios']} held-out s1 scenarios (`{doc['heldout_set']}`); path length, threat "
             f"value M and total time T of each plan divided by those of the exact optimum's plan of the same "
             f"scenario, averaged over scenarios (exact = 1); J and gap over the feasible plans. RL policies: the "
             f"Fig. 5 runs ({doc['seeds']} seeds, {doc['env_steps_per_seed']:,} env steps each), greedy with the "
             f"cover guard, mean +- sample std over seeds. `python -m experiments table3 --budget "
             f"{doc['budget']}`.", "",
             "| method | path length | threat value | total time | mean J | gap to optimum % | feasible | "
             "ms per scenario (the set in one call) | paper: path length / threat / time |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]

    def paper(key):
        v = doc["paper"].get(key)
        return " / ".join(f"{x:.4f}" for x in v) if v else ""

    for label in ("exact", "local search", "aga", "myopic greedy"):
        r = rows[label]
        lines.append(f"| {label} | {r['path_length']:.4f} | {r['M']:.4f} | {r['T']:.4f} | {r['mean_J']:.4f} | "
                     f"{suite.pct(r['mean_gap'])} | {r['feasible']:.1%} | {1e3 * sec[label]:.2f} | {paper(label)} |")
    for algo, labels in doc["per_seed"].items():
        col = lambda k, scale=1.0, d=4: suite.pm([rows[x][k] for x in labels], scale, d)  # noqa: E731
        ms = np.mean([sec[x] for x in labels]) * 1e3
        lines.append(f"| {algo} | {col('path_length')} | {col('M')} | {col('T')} | {col('mean_J')} | "
                     f"{col('mean_gap', 100, 2)} | {col('feasible', 100, 1)} % | {ms:.2f} | {paper(algo)} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
