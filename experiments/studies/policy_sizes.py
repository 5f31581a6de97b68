"""Which policy serves every size: policies side by side on the held-out sets of several families and maps.

For each policy file, each family and each held-out map (the bundled Helsinki map at seed 999, scenarios never
trained on, and Zug, a map never trained on), plans greedily (with the cover guard, and without it: the policy's
own feasibility) and with multi-start over 64 unit orders, and reports the feasible share and the quality: for
s1-s3 the mean gap to the exact optimum; for s4 and s5 (beyond the exact solver) the mean ``J`` beside the myopic greedy heuristic's on the same scenarios and the
share of scenarios where the policy's plan is better. 256 scenarios per set for s1-s3, 64 for s4-s5 (the
held-out sets of :mod:`experiments.studies.anytime`). Writes ``experiments/results/policy_sizes.json`` and
``policy_sizes.md``.

    python -m experiments policy-sizes --policy shipped=wta_jax/data/policy/params.msgpack \\
        --policy mixed=checkpoints/mixed/params.msgpack --families s1 s2 s3 s4 s5 --maps helsinki zug
"""
from __future__ import annotations

import argparse
import os
import sys
import time

from experiments import common

LARGE = ("s4", "s5")  # beyond the exact solver: compared with the myopic heuristic


def markdown(doc: dict) -> str:
    lines = ["| family | map | policy | decoding | feasible | quality | ms per scenario |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in doc["rows"]:
        if "mean_gap" in r:
            quality = f"gap {100 * r['mean_gap']:.2f} %"
        else:
            quality = (f"J {r['mean_J']:.4f} vs myopic {r['myopic_mean_J']:.4f} (better on "
                       f"{r['better_than_myopic']:.0%})")
        lines.append(f"| {r['family']} | {r['map']} | {r['policy']} | {r['decoding']} | {r['feasible']:.1%} | "
                     f"{quality} | {r['ms_per_scenario']:.2f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", action="append", required=True, metavar="NAME=FILE")
    ap.add_argument("--families", nargs="+", default=["s1", "s2", "s3"])
    ap.add_argument("--maps", nargs="+", default=["helsinki"], choices=["helsinki", "zug"])
    ap.add_argument("--count", type=int, default=256, help="scenarios per s1-s3 set")
    ap.add_argument("--large-count", type=int, default=64, help="scenarios per s4-s5 set")
    ap.add_argument("--seed", type=int, default=999)
    ap.add_argument("--starts", type=int, default=64)
    ap.add_argument("--out", default=os.path.join(common.RESULTS, "policy_sizes.json"))
    args = ap.parse_args(argv)
    import jax
    import jax.numpy as jnp
    import numpy as np

    from wta_jax.env import make_env_data
    from wta_jax.evaluate import gap_to_exact
    from wta_jax.io import load_set, set_params
    from wta_jax.model import cost_set, scenarios_from_set
    from wta_jax.plan import plan_set
    from wta_jax.policy import load_policy
    from wta_jax.solvers import solve

    policies = dict(item.split("=", 1) for item in args.policy)
    rows = []
    for fam in args.families:
        for where in args.maps:
            d = load_set(common.held_out_set(fam, where, args.large_count if fam in LARGE else args.count, args.seed))
            p = set_params(d)
            data = make_env_data(scenarios_from_set(d), p)
            if fam in LARGE:
                myopic = solve("greedy", p, data)
                myopic_J = np.asarray(cost_set(data.scen, data.der, p, jnp.asarray(myopic.target),
                                               jnp.asarray(myopic.path)).J)
            else:
                exact = solve("exact", p, data)
            for name, path in policies.items():
                pol = load_policy(path)
                for label, kw in (("greedy", {}), ("greedy, no guard", {"guard": False}),
                                  (f"multi-start {args.starts}", {"starts": args.starts})):
                    plan_set(pol, p, data, key=jax.random.PRNGKey(0), **kw)  # compile
                    t0 = time.perf_counter()
                    t, q = plan_set(pol, p, data, key=jax.random.PRNGKey(0), **kw)
                    ms = 1000 * (time.perf_counter() - t0) / data.num_scenarios
                    row = {"family": fam, "map": where, "scenarios": data.num_scenarios, "policy": name,
                           "file": path, "decoding": label, "ms_per_scenario": ms}
                    if fam in LARGE:
                        f = cost_set(data.scen, data.der, p, jnp.asarray(t), jnp.asarray(q))
                        J, feas = np.asarray(f.J), np.asarray(f.feasible)
                        row.update(feasible=float(feas.mean()), mean_J=float(J.mean()),
                                   myopic_mean_J=float(myopic_J.mean()),
                                   myopic_feasible=float(np.mean(myopic.found)),
                                   better_than_myopic=float(np.mean(J < myopic_J)))
                    else:
                        row.update(gap_to_exact(data, p, t, q, exact))
                    rows.append(row)
                    print(markdown({"rows": [row]}).splitlines()[-1], flush=True)
    doc = {"count": args.count, "large_count": args.large_count, "seed": args.seed, "rows": rows}
    stem = os.path.splitext(args.out)[0]
    common.write_result(os.path.dirname(stem), os.path.basename(stem), doc, markdown(doc), indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
