"""Certified plans on s4 and s5: share proven optimal and the mean certified gap ``J / bound - 1`` at several time
limits per scenario (``wta solve --method highs``), on held-out sets of two maps (the bundled Helsinki map and
Zug, seed 999); then the anytime picture's s4 / s5 rows and the shipped policy's greedy plans scored against
the certified optima and bounds.

Each scenario is certified alone, one solver thread, from the myopic greedy plan (as ``wta solve`` runs it);
the wall time counts building the programmes. Writes ``experiments/results/certify.json`` (one entry per map,
family, limit and scenario; a rerun skips the entries it has) and ``certify.md``.

    python -m experiments certify                                  # s4: 64 scenarios, s5: 16, at 5 and 30 s
    python -m experiments certify --families s5 --count 64 --limits 120
    python -m experiments certify --maps helsinki --families s1 s2 s3 --limits 30   # agreement with exact
    python -m experiments certify --solver mip --maps helsinki --families s4 --count 8 --limits 30  # the other encoding
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

from experiments import common

RESULTS = common.RESULTS
OUT = os.path.join(RESULTS, "certify.json")


def _load() -> dict:
    if os.path.exists(OUT):
        return json.load(open(OUT))
    return {"entries": {}}


def certify_set(map_name: str, family: str, count: int, limit: float, doc: dict, solver: str = "highs") -> None:
    import jax.numpy as jnp
    import numpy as np

    from wta_jax.env import make_env_data
    from wta_jax.io import load_set, set_params
    from wta_jax.model import cost_set, scenarios_from_set
    from wta_jax.solvers import _numpy_scenario, set_optima
    from wta_jax.solvers.certify import Certificate, certify
    from wta_jax.solvers.mip import solve_mip
    from wta_jax.solvers.search import greedy_set

    path = common.make_set(family, count, 999, common.SETS, common.HELD_OUT_MAPS[map_name])
    d = load_set(path)
    p = set_params(d)
    data = make_env_data(scenarios_from_set(d), p)
    gt, gq = (np.asarray(a) for a in greedy_set(p, data, jnp.arange(data.num_scenarios), True))
    optima = set_optima(path) if family in ("s1", "s2", "s3") else None  # the exact solver's, to agree with
    tag = "" if solver == "highs" else f"{solver}:"  # entries of the compact programme alone: "mip:<map>/..."
    todo = [s for s in range(count) if f"{tag}{map_name}/{family}/{limit:g}/{s}" not in doc["entries"]]
    t_start = time.perf_counter()
    for n, s in enumerate(todo):
        if solver == "highs":
            c = certify(_numpy_scenario(data, s), p, limit, [(gt[s], gq[s])])
        else:
            m = solve_mip(_numpy_scenario(data, s), p, limit, [(gt[s], gq[s])])
            c = Certificate(m.target, m.path, m.found, m.objective, m.bound, m.seconds, m.nodes, [])
        fig = cost_set(data.scen, data.der, p, jnp.asarray(np.tile(c.target, (data.num_scenarios, 1))),
                       jnp.asarray(np.tile(c.path, (data.num_scenarios, 1))))
        J, feasible = float(fig.J[s]), bool(fig.feasible[s])
        doc["entries"][f"{tag}{map_name}/{family}/{limit:g}/{s}"] = {
            "J": J, "feasible": feasible, "bound": c.bound, "gap": c.gap(J) if feasible else None,
            "optimal": bool(feasible and c.optimal(J)), "seconds": c.seconds,
            "target": c.target.tolist(), "path": c.path.tolist(),
            **({} if optima is None else {"J_exact": float(optima[s])})}
        common.write_json(OUT, doc, compact=True)
        done = time.perf_counter() - t_start
        print(f"{tag}{map_name} {family} {limit:g} s: scenario {s} ({n + 1}/{len(todo)}) gap {c.gap(J):.3%} "
              f"{c.seconds:.1f} s; {done / (n + 1):.1f} s each, ETA {(len(todo) - n - 1) * done / (n + 1):.0f} s",
              flush=True)


def policy_gaps(doc: dict, families, limit: float) -> dict:
    """The shipped policy's guarded greedy plans on the Helsinki sets, scored against the certified optima."""
    import jax
    import numpy as np

    from wta_jax.env import make_env_data
    from wta_jax.io import load_set, set_params
    from wta_jax.model import cost_set, scenarios_from_set
    from wta_jax.plan import plan_set
    from wta_jax.policy import DEFAULT_POLICY, load_policy

    out = {}
    policy = load_policy(DEFAULT_POLICY)
    for fam in families:
        keys = sorted((k for k in doc["entries"] if k.startswith(f"helsinki/{fam}/{limit:g}/")),
                      key=lambda k: int(k.rsplit("/", 1)[1]))
        if not keys:
            continue
        count = max(int(k.rsplit("/", 1)[1]) for k in keys) + 1
        d = load_set(common.make_set(fam, count, 999, common.SETS))
        p = set_params(d)
        data = make_env_data(scenarios_from_set(d), p)
        t, q = plan_set(policy, p, data, 0, jax.random.PRNGKey(0))
        fig = cost_set(data.scen, data.der, p, t, q)
        J, feas = np.asarray(fig.J), np.asarray(fig.feasible)
        best = np.array([doc["entries"][k]["J"] for k in keys])
        bound = np.array([doc["entries"][k]["bound"] for k in keys])
        idx = np.array([int(k.rsplit("/", 1)[1]) for k in keys])
        ok = feas[idx]
        out[fam] = {"scenarios": len(idx), "feasible": float(ok.mean()),
                    "gap_vs_certified_plan": float(np.mean(J[idx][ok] / best[ok] - 1)),
                    "certified_gap": float(np.mean(J[idx][ok] / bound[ok] - 1))}
    return out


def rescore_anytime(doc: dict, limit: float) -> dict:
    """The anytime picture's s4 / s5 rows (Helsinki, seed 999) against the certified plans and bounds, over the
    scenarios certified at ``limit`` (the first ones of its 64)."""
    import numpy as np

    out = {}
    for fam in ("s4", "s5"):
        f = os.path.join(RESULTS, f"anytime_{fam}.json")
        idx = [s for s in range(64) if f"helsinki/{fam}/{limit:g}/{s}" in doc["entries"]]
        if not os.path.exists(f) or not idx:
            continue
        es = [doc["entries"][f"helsinki/{fam}/{limit:g}/{s}"] for s in idx]
        best, bound = np.array([e["J"] for e in es]), np.array([e["bound"] for e in es])
        rows = json.load(open(f))["rows"]
        ref = np.nanmin(np.array([r["J"] for r in rows], float), axis=0)[idx]
        table = []
        for r in rows:
            J = np.asarray(r["J"], float)[idx]
            ok = np.asarray(r.get("feasible", np.isfinite(np.asarray(r["J"], float))), bool)[idx] & np.isfinite(J)
            table.append({"method": r["method"], "budget": r["budget"], "ms": r["ms_per_scenario"],
                          "scenarios": len(idx), "feasible": float(ok.mean()),
                          "gap_vs_best_found": float(np.mean(J[ok] / ref[ok] - 1)),
                          "gap_vs_certified": float(np.mean(J[ok] / np.minimum(best, ref)[ok] - 1)),
                          "gap_vs_bound": float(np.mean(J[ok] / bound[ok] - 1))})
        out[fam] = table
    return out


def summary(doc: dict) -> list[dict]:
    import numpy as np

    groups: dict = {}
    for k, e in doc["entries"].items():
        m, fam, lim, _ = k.split("/")
        groups.setdefault((m, fam, float(lim)), []).append(e)  # m: "mip:<map>" for the compact programme
    rows = []
    for (m, fam, lim), es in sorted(groups.items()):
        gaps = [e["gap"] for e in es if e["gap"] is not None]
        exact = [e for e in es if "J_exact" in e and np.isfinite(e["J_exact"])]
        rows.append({"map": m, "family": fam, "limit_s": lim, "scenarios": len(es),
                     "agrees_with_exact": (float(np.mean([abs(e["J"] / e["J_exact"] - 1) <= 1e-6 for e in exact]))
                                           if exact else None),
                     "bound_below_exact": (bool(all(e["bound"] <= e["J_exact"] for e in exact)) if exact else None),
                     "proven_optimal": float(np.mean([e["optimal"] for e in es])),
                     "mean_gap": float(np.mean(gaps)) if gaps else None,
                     "max_gap": float(np.max(gaps)) if gaps else None,
                     "mean_seconds": float(np.mean([e["seconds"] for e in es])),
                     "feasible": float(np.mean([e["feasible"] for e in es]))})
    return rows


def markdown(rows: list[dict], policy: dict, anytime: dict) -> str:
    lines = ["# Certified plans on s4 and s5", "",
             "Regenerate: `python -m experiments certify` (this 2-core CPU, one solver thread, each scenario alone "
             "from the myopic greedy plan). Gap: `J / bound - 1`, with `bound` a proven lower bound on `J*`; "
             "proven optimal: gap <= 1e-5.", "",
             "| map | family | limit (s) | scenarios | proven optimal | mean certified gap | largest gap | mean s | "
             "J = exact optimum (s1-s3) |",
             "|---|---|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        g = "-" if r["mean_gap"] is None else f"{r['mean_gap']:.3%}"
        mg = "-" if r["max_gap"] is None else f"{r['max_gap']:.3%}"
        agree = "-" if r.get("agrees_with_exact") is None else (
            f"{r['agrees_with_exact']:.0%} (bound <= J* {'always' if r['bound_below_exact'] else 'NOT always'})")
        lines.append(f"| {r['map']} | {r['family']} | {r['limit_s']:g} | {r['scenarios']} | "
                     f"{r['proven_optimal']:.0%} | {g} | {mg} | {r['mean_seconds']:.1f} | {agree} |")
    if policy:
        lines += ["", "Shipped policy, guarded greedy (Helsinki held-out): mean gap against the certified plans "
                      "and the certified gap (against the bounds).", "",
                  "| family | scenarios | feasible | gap vs certified plan | certified gap |", "|---|---:|---:|---:|---:|"]
        for fam, v in policy.items():
            lines.append(f"| {fam} | {v['scenarios']} | {v['feasible']:.0%} | {v['gap_vs_certified_plan']:.2%} | "
                         f"{v['certified_gap']:.2%} |")
    for fam, table in anytime.items():
        lines += ["", f"Anytime rows of {fam} (`anytime_{fam}.json`, Helsinki, its first {table[0]['scenarios']} "
                      f"scenarios) re-scored: mean gap "
                      f"against the best plan any earlier method found, against the best plan known now (the "
                      f"certified plans included), and against the bound.", "",
                  "| method | budget | ms/scenario | feasible | vs best found before | vs best known | vs bound |",
                  "|---|---|---:|---:|---:|---:|---:|"]
        for r in table:
            lines.append(f"| {r['method']} | {r['budget']} | {r['ms']:.1f} | {r['feasible']:.0%} | "
                         f"{r['gap_vs_best_found']:.2%} | {r['gap_vs_certified']:.2%} | {r['gap_vs_bound']:.2%} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", nargs="+", default=["helsinki", "zug"], choices=sorted(common.HELD_OUT_MAPS))
    ap.add_argument("--families", nargs="+", default=["s4", "s5"])
    ap.add_argument("--count", type=int, default=None, help="scenarios per set (default: s5 16, others 64)")
    ap.add_argument("--limits", nargs="+", type=float, default=[5.0, 30.0], help="seconds per scenario")
    ap.add_argument("--solver", choices=["highs", "mip"], default="highs",
                    help="mip: the compact programme alone (HiGHS branch and bound), for comparison")
    ap.add_argument("--report-only", action="store_true", help="write certify.md from the entries there are")
    args = ap.parse_args(argv)
    doc = _load()
    if not args.report_only:
        for limit in args.limits:
            for fam in args.families:
                for m in args.maps:
                    certify_set(m, fam, args.count or (16 if fam == "s5" else 64), limit, doc, args.solver)
    limit = 30.0
    pol = policy_gaps(doc, ("s4", "s5"), limit)
    anytime = rescore_anytime(doc, limit)
    doc["summary"], doc["policy"], doc["anytime"] = summary(doc), pol, anytime
    common.write_json(OUT, doc, compact=True)
    from wta_jax.io import atomic_write_text

    text = markdown(doc["summary"], pol, anytime)
    atomic_write_text(os.path.join(RESULTS, "certify.md"), text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
