"""Tuning the polish (iterated descent after multi-start) on validation sets, not the held-out ones.

For each family, a validation set of the bundled map (seed 555) is planned by the shipped policy with ``--starts``
unit orders, then polished by :func:`wta_jax.solvers.search.iterated_set` for every ``chains x kicks x kick``
of the grid; the mean gap to the exact optimum and the polish's time per scenario (batched, the second call)
are written to ``experiments/results/polish_tuning.json`` and ``.md``.

    python experiments/polish_tuning.py --family s1 --count 256 --starts 16 64 --grid 8x8x2 8x8x3 8x8x4 8x8x6
    python experiments/polish_tuning.py --family s2 --count 128 --starts 16 64 --grid 8x8x3 8x8x4 8x8x6 8x16x4
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
RESULTS = os.path.join(HERE, "results")


def timed(fn):
    import jax

    jax.block_until_ready(fn())
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    return out, time.perf_counter() - t0


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", default="s1")
    ap.add_argument("--count", type=int, default=256)
    ap.add_argument("--seed", type=int, default=555, help="validation seed (held-out sets use 999)")
    ap.add_argument("--starts", type=int, nargs="+", default=[16, 64])
    ap.add_argument("--grid", nargs="+", default=["8x8x2", "8x8x3", "8x8x4", "8x8x6"], help="chains x kicks x kick")
    args = ap.parse_args(argv)
    import jax
    import jax.numpy as jnp
    import numpy as np

    from experiments.evaluate_policy import make_set
    from wta_jax.env import make_env_data
    from wta_jax.io import atomic_write_text, load_set, set_params
    from wta_jax.model import cost_set, scenarios_from_set
    from wta_jax.plan import load_policy, plan_set
    from wta_jax.solvers import set_optima
    from wta_jax.solvers.search import iterated_set

    path = os.path.join(RESULTS, "sets", f"valid_{args.family}_{args.count}_{args.seed}.npz")
    if not os.path.exists(path):
        make_set(None, args.family, args.count, args.seed, path)
    d = load_set(path)
    p = set_params(d)
    J_opt = np.asarray(set_optima(path, progress=False))
    data = make_env_data(scenarios_from_set(d), p)
    idx = jnp.arange(data.num_scenarios)
    policy = load_policy()
    key = jax.random.PRNGKey(0)

    def gap(t, q):
        f = cost_set(data.scen, data.der, p, jnp.asarray(t), jnp.asarray(q))
        ok = np.asarray(f.feasible)
        return float(np.mean(np.asarray(f.J)[ok] / J_opt[ok] - 1)), float(ok.mean())

    out_path = os.path.join(RESULTS, "polish_tuning.json")
    doc = json.load(open(out_path)) if os.path.exists(out_path) else {"rows": []}
    rows = [r for r in doc["rows"] if r["set"] != os.path.basename(path)]
    for k in args.starts:
        (t, q), sec = timed(lambda: plan_set(policy, p, data, starts=k, key=key))
        g, feas = gap(t, q)
        rows.append({"set": os.path.basename(path), "starts": k, "polish": "-", "ms_per_scenario":
                     1000 * sec / data.num_scenarios, "mean_gap": g, "feasible": feas})
        print(f"{args.family} starts {k}: {rows[-1]['ms_per_scenario']:.2f} ms, gap {100 * g:.3f} %", flush=True)
        for spec in args.grid:
            chains, kicks, kick = map(int, spec.split("x"))
            (t2, q2), sec2 = timed(lambda: iterated_set(p, data, idx, jnp.asarray(t), jnp.asarray(q), key, chains,
                                                        kicks, kick))
            g2, feas2 = gap(t2, q2)
            rows.append({"set": os.path.basename(path), "starts": k, "polish": spec,
                         "ms_per_scenario": 1000 * sec2 / data.num_scenarios, "mean_gap": g2, "feasible": feas2})
            print(f"{args.family} starts {k} + {spec}: +{rows[-1]['ms_per_scenario']:.2f} ms, gap {100 * g2:.3f} %",
                  flush=True)
    doc = {"command": "python experiments/polish_tuning.py " + " ".join(argv if argv is not None else sys.argv[1:]),
           "rows": rows, "versions": {"jax": jax.__version__}}
    atomic_write_text(out_path, json.dumps(doc, indent=1) + "\n")
    lines = ["# Polish tuning (validation sets; shipped policy's multi-start, then iterated descent)", "",
             "`python experiments/polish_tuning.py` (see its docstring); chains x kicks x units per kick; time of "
             "the polish alone (after the starts), per scenario, batched, this 2-core CPU.", "",
             "| set | starts | polish | ms per scenario | feasible | mean gap |", "| --- | --- | --- | --- | --- | --- |"]
    lines += [f"| {r['set']} | {r['starts']} | {r['polish']} | {r['ms_per_scenario']:.2f} | {r['feasible']:.1%} | "
              f"{100 * r['mean_gap']:.3f} % |" for r in rows]
    atomic_write_text(os.path.join(RESULTS, "polish_tuning.md"), "\n".join(lines) + "\n")
    return doc


if __name__ == "__main__":
    main()
