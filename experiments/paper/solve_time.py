"""Tables 4 and 5 of the paper: solve time and CPU utilisation against the number of paths per unit-target pair
(1, 5, 7, 10, 20, 30), 10 repetitions each, for the trained policy (greedy, and best of 64), AGA, local search
and the exact solver; beside them, the preprocessing time of one scenario at that path count.

At each path count, 10 s1-sized scenarios (7 v 4 units, bundled map, seed 999) are drawn with that many paths
per pair, in a child process that times ``generate_set`` per scenario (one worker; the map's loading apart).
Then each method plans them one scenario per call, as a user plans one situation: a first call on scenario 0
compiles (reported apart), then the 10 timed calls. CPU utilisation is the process CPU time over the wall time
of the solve calls alone, over the machine's cores (``os.cpu_count()``). The policy is the shipped GSPPO policy
(trained on 20 paths per pair; the network does not depend on the path count). Each method's mean gap to the
exact optimum is listed too.

    python -m experiments timing --budget full
"""
from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from experiments import common
from experiments.paper import suite

NAME = "table4_5"
# The paper's Tables 4 (seconds) and 5 (CPU utilisation), GSPPO and AGA, by paths per pair. The PDF's text runs
# the columns together ("1026254" for 10 paths); read as 10 -> 2 s / 6,254 s, the only split that keeps both
# columns increasing. 30 paths are not in the paper's tables.
PAPER_SECONDS = {1: (1, 5), 5: (1, 16), 7: (1, 378), 10: (2, 6254), 20: (6, ">>22,734")}
PAPER_CPU = {1: (21.2, 30.1), 5: (25.6, 41.7), 7: (25.3, 54.0), 10: (28.2, 72.2), 20: (28.8, 86.5)}


def prepared(paths: int, count: int, folder: str) -> tuple[str, dict]:
    """The timing set at ``paths`` paths per pair, and its preprocessing times (made once by one worker in a child
    process, :func:`experiments.common.make_set` with ``timed``; then read back)."""
    out = common.make_set("s1", count, 999, folder, prefix="timing", paths=paths, timed=True)
    with open(common.prep_record(out), encoding="utf-8") as fh:
        return out, json.load(fh)


def timed_calls(fn, count: int) -> dict:
    """``fn(i)`` for i = 0 (compiling) then 0 .. count - 1: wall and process CPU seconds per call."""
    import jax

    t0 = time.perf_counter()
    jax.block_until_ready(fn(0))
    first = time.perf_counter() - t0
    wall, cpu, plans = [], [], []
    for i in range(count):
        w0, c0 = time.perf_counter(), time.process_time()
        plans.append(jax.block_until_ready(fn(i)))
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    cores = os.cpu_count() or 1
    return {"first_call_s": first, "wall_s": wall, "cpu_s": cpu,
            "cpu_utilisation": float(np.sum(cpu) / np.sum(wall) / cores), "cores": cores,
            "plans": [(np.asarray(t)[0], np.asarray(q)[0]) for t, q in plans]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default=None, help="exported policy (default: the shipped one)")
    suite.add_budget_args(ap)
    args = ap.parse_args(argv)
    budget = suite.budget_of(args)
    started = time.perf_counter()
    folder = os.path.join(suite.sets_folder(budget), "timing")
    preps = {L: prepared(L, budget.timing_repeats, folder) for L in budget.timing_paths}
    import jax

    from wta_jax.evaluate import gap_to_exact
    from wta_jax.io import file_sha256
    from wta_jax.plan import plan_set
    from wta_jax.policy import DEFAULT_POLICY, load_policy
    from wta_jax.solvers import solve

    policy = load_policy(args.params)
    doc = {**budget.record(), "repeats": budget.timing_repeats, "samples": budget.timing_samples,
           "policy": args.params or "shipped", "policy_sha256": file_sha256(args.params or DEFAULT_POLICY),
           "cores": os.cpu_count(), "by_paths": {}}
    for L, (set_path, prep) in preps.items():
        p, data, exact = common.load(set_path)
        one = lambda i: jax.tree_util.tree_map(lambda x: x[i:i + 1], data)  # noqa: E731
        methods = {
            "policy greedy": lambda i: plan_set(policy, p, one(i), 0),
            f"policy best of {budget.timing_samples}": lambda i: plan_set(policy, p, one(i), budget.timing_samples,
                                                                          jax.random.PRNGKey(i)),
            "aga": lambda i: _plans(solve("ga", p, one(i), seed=i)),
            "local search": lambda i: _plans(solve("local", p, one(i), seed=i)),
            "exact": lambda i: _plans(solve("exact", p, one(i))),
        }
        row = {"preprocessing_s": prep["per_scenario"], "load_map_s": prep["load_map"], "methods": {}}
        for name, fn in methods.items():
            r = timed_calls(fn, budget.timing_repeats)
            plans = r.pop("plans")
            t, q = np.stack([a for a, _ in plans]), np.stack([b for _, b in plans])
            r["gap"] = gap_to_exact(data, p, t, q, exact)["mean_gap"]
            row["methods"][name] = r
            print(f"paths {L:2d} {name:22s} {np.mean(r['wall_s']) * 1e3:9.2f} ms  CPU {r['cpu_utilisation']:.0%}  "
                  f"(first call {r['first_call_s']:.2f} s)", flush=True)
        doc["by_paths"][str(L)] = row
    common.write_result(budget.results, NAME, doc, markdown(doc), started)
    return doc


def _plans(res):
    return res.target, res.path


def _rows(doc: dict, cell, paper: dict, unit: str, lead=lambda row: []) -> list[str]:
    """One table row per path count: ``lead(row)`` cells, ``cell(method record)`` per method, the paper's."""
    out = []
    for L, row in doc["by_paths"].items():
        ref = paper.get(int(L))
        cells = [*lead(row), *(cell(m) for m in row["methods"].values())]
        out.append(f"| {L} | " + " | ".join(cells)
                   + f" | {f'{ref[0]}{unit} / {ref[1]}{unit}' if ref else 'not in the paper'} |")
    return out


def markdown(doc: dict) -> str:
    rows = doc["by_paths"]
    names = list(next(iter(rows.values()))["methods"])
    is_path = doc["policy"] != "shipped" and " " not in doc["policy"]  # else a description of the policy timed
    params = f" --params {doc['policy']}" if is_path else ""
    head = ("| paths per pair | preprocessing s per scenario (map loading apart) | " + " | ".join(f"{n} ms" for n in names)
            + " | paper GSPPO / AGA s |")
    lines = ["### Table 4: solve time against paths per pair", "",
             f"s1 sizes (7 v 4), {doc['repeats']} scenarios per path count, one scenario per call, mean +- sample std "
             f"of the wall time after a compiling first call (in brackets: that first call, s). Policy: "
             f"{doc['policy']} (SHA-256 {doc['policy_sha256'][:12]}). `python -m experiments timing --budget "
             f"{doc['budget']}{params}`; {doc['cores']} cores.", "",
             head, "| " + " | ".join(["---"] * (len(names) + 3)) + " |"]
    lines += _rows(doc, lambda m: f"{suite.pm(m['wall_s'], 1e3)} ({m['first_call_s']:.1f})", PAPER_SECONDS, "",
                   lambda row: [f"{row['preprocessing_s']:.2f}"])
    lines += ["", "### Table 5: CPU utilisation against paths per pair", "",
              "Process CPU time over wall time of the solve calls, over the cores. Mean gap to the exact optimum "
              "in brackets.", "",
              "| paths per pair | " + " | ".join(names) + " | paper GSPPO / AGA |",
              "| " + " | ".join(["---"] * (len(names) + 2)) + " |"]
    lines += _rows(doc, lambda m: f"{m['cpu_utilisation']:.1%} ({suite.pct(m['gap'])} %)", PAPER_CPU, " %")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
