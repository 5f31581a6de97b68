"""Which policy serves every size: policies side by side on the held-out sets of several families.

For each policy file and each family's held-out set (the sets of ``experiments/anytime.py``: the bundled map,
seed 999), plans greedily (cover guard) and with multi-start over 64 unit orders, and reports the feasible share
and the mean gap to the exact optimum. Writes ``experiments/results/policy_sizes.json`` and prints a table.

    python experiments/policy_sizes.py --policy shipped=wta_jax/data/policy/params.msgpack \\
        --policy mixed=checkpoints/mixed/params.msgpack --families s1 s2 s3
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from experiments.anytime import RESULTS, make_set  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", action="append", required=True, metavar="NAME=FILE")
    ap.add_argument("--families", nargs="+", default=["s1", "s2", "s3"])
    ap.add_argument("--count", type=int, default=256)
    ap.add_argument("--seed", type=int, default=999)
    ap.add_argument("--starts", type=int, default=64)
    ap.add_argument("--out", default=os.path.join(RESULTS, "policy_sizes.json"))
    args = ap.parse_args(argv)
    import jax

    from wta_jax.env import make_env_data
    from wta_jax.evaluate import gap_to_exact
    from wta_jax.io import atomic_write_text, load_set, set_params
    from wta_jax.model import scenarios_from_set
    from wta_jax.plan import load_policy, plan_set
    from wta_jax.solvers import solve

    policies = dict(item.split("=", 1) for item in args.policy)
    rows = []
    for fam in args.families:
        d = load_set(make_set(fam, args.count, args.seed, os.path.join(RESULTS, "sets")))
        p = set_params(d)
        data = make_env_data(scenarios_from_set(d), p)
        exact = solve("exact", p, data)
        for name, path in policies.items():
            pol = load_policy(path)
            for label, kw in (("greedy", {}), (f"multi-start {args.starts}", {"starts": args.starts})):
                plan_set(pol, p, data, key=jax.random.PRNGKey(0), **kw)  # compile
                t0 = time.perf_counter()
                t, q = plan_set(pol, p, data, key=jax.random.PRNGKey(0), **kw)
                ms = 1000 * (time.perf_counter() - t0) / data.num_scenarios
                g = gap_to_exact(data, p, t, q, exact)
                rows.append({"family": fam, "policy": name, "file": path, "decoding": label, "ms_per_scenario": ms,
                             **g})
                print(f"{fam} {name:10s} {label:16s} feasible {g['feasible']:6.1%} mean gap "
                      f"{100 * g['mean_gap']:6.2f} % ({ms:.2f} ms per scenario)", flush=True)
    atomic_write_text(args.out, json.dumps({"count": args.count, "seed": args.seed, "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
