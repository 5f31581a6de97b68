"""The anytime picture: mean gap against time per scenario, for every way this project plans, on every size.

For each family, a held-out set (the bundled Helsinki map, seed 999: scenarios the policy never trained on) is
planned by: the policy greedy (cover guard), best of k sampled rollouts, multi-start over k unit orders, the
policy followed by local-search polishing, local search alone at several budgets, AGA, and (s1-s3) the exact
solver. The gap is ``J / J* - 1`` over scenarios whose plan is feasible, with ``J*`` the exact optimum for s1-s3
and, for s4-s5 (too large for the exact solver), the best plan any method found, local search with 100 times
the largest budget included. Time per scenario is the wall time of a batched call over the whole set divided by
its size, measured on a second call (compilation excluded), on this machine, alone.

Writes ``experiments/results/anytime_<family>.json`` (one row per method and budget; a rerun skips the rows it
has), ``anytime_<family>.png`` and ``anytime.md``.

    python -m experiments anytime --families s1 s2 s3 --count 256
    python -m experiments anytime --families s4 s5 --count 64 --budget large [--reference-factor 10]
    python -m experiments anytime --budget quick            # a minute: 16 s1 scenarios, few budgets
    python -m experiments anytime --families s1 --params checkpoints/imitation_v3_bc02/params.msgpack \
        --tag imitation_v3_bc02                              # another policy's rows, in anytime_s1_<tag>.json
    python -m experiments anytime --families s1 s2 s3 s4 s5 --compare shipped imitation_v3_bc02  # side by side
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

from experiments import common
from experiments.common import timed

RESULTS = common.RESULTS

# polish: (starts, chains, kicks) of multi-start then iterated descent; sample_polish: (samples, chains, kicks) of
# best of k sampled rollouts then iterated descent; local: (chains, steps) of annealing;
# ils: (chains, kicks) of iterated descent from the myopic plan; ga: generations.
FULL = {"samples": (4, 16, 64, 256), "starts": (4, 16, 64, 256),
        "polish": ((4, 8, 4), (16, 8, 8), (64, 8, 8), (64, 16, 32)),
        "sample_polish": ((16, 8, 8), (64, 8, 8)),
        "local": ((8, 100), (8, 400), (32, 2000)), "ils": ((8, 8), (8, 32), (32, 64)), "ga": (50, 200)}
QUICK = {"samples": (4, 16), "starts": (4, 16), "polish": ((4, 4, 4),), "sample_polish": ((4, 4, 4),),
         "local": ((8, 100),), "ils": ((4, 4),), "ga": (20,)}
# s4 and s5: fewer budgets, so that the reference (local search at 100 x the largest budget) fits a few hours.
LARGE = {"samples": (16,), "starts": (16, 64), "polish": ((16, 8, 8), (64, 8, 32)), "sample_polish": ((16, 8, 8),),
         "local": ((8, 100), (8, 400)),
         "ils": ((8, 8), (8, 32)), "ga": (50,)}


def methods(budget: dict, exact_ok: bool):
    """``(name, budget label, x for ordering, runner(policy, p, data) -> (target, path))`` for every method."""
    import jax
    import jax.numpy as jnp

    from wta_jax.plan import plan_set
    from wta_jax.solvers import solve
    from wta_jax.solvers.ga import ga_set
    from wta_jax.solvers.search import greedy_set, iterated_set, local_set

    key = jax.random.PRNGKey(0)
    out = [("policy greedy", "-", 0, lambda pol, p, d: plan_set(pol, p, d))]
    for k in budget["samples"]:
        out.append(("policy best of k", f"k={k}", k, lambda pol, p, d, k=k: plan_set(pol, p, d, k, key)))
    for k in budget["starts"]:
        out.append(("policy multi-start", f"k={k}", k, lambda pol, p, d, k=k: plan_set(pol, p, d, starts=k, key=key)))
    for k, chains, kicks in budget["polish"]:
        out.append(("policy multi-start + polish", f"k={k}, {chains}x{kicks} kicks", k * chains * kicks,
                    lambda pol, p, d, k=k, c=chains, n=kicks: plan_set(pol, p, d, starts=k, key=key, polish_kicks=n,
                                                                       polish_chains=c)))
    for k, chains, kicks in budget.get("sample_polish", ()):
        out.append(("policy best of k + polish", f"k={k}, {chains}x{kicks} kicks", k * chains * kicks,
                    lambda pol, p, d, k=k, c=chains, n=kicks: plan_set(pol, p, d, k, key, polish_kicks=n,
                                                                       polish_chains=c)))

    def from_myopic(search):
        """A runner of ``search(p, data, idx, target, path)`` from the myopic greedy plans (repaired)."""
        def run(pol, p, d):
            idx = jnp.arange(d.num_scenarios)
            return search(p, d, idx, *greedy_set(p, d, idx, True))
        return run

    for chains, steps in budget["local"]:
        out.append(("local search", f"{chains}x{steps}", chains * steps, from_myopic(
            lambda p, d, i, t, q, c=chains, s=steps: local_set(p, d, i, t, q, key, c, s))))
    for chains, kicks in budget["ils"]:
        out.append(("iterated descent", f"{chains}x{kicks} kicks", chains * kicks, from_myopic(
            lambda p, d, i, t, q, c=chains, n=kicks: iterated_set(p, d, i, t, q, key, c, n))))
    for g in budget["ga"]:
        out.append(("AGA", f"128x{g}", g, from_myopic(
            lambda p, d, i, t, q, g=g: ga_set(p, d, i, t, q, key, 128, g))))
    out.append(("myopic greedy", "-", 0, lambda pol, p, d: greedy_set(p, d, jnp.arange(d.num_scenarios), True)))
    if exact_ok:
        out.append(("exact", "-", 0, lambda pol, p, d: (lambda r: (r.target, r.path))(solve("exact", p, d))))
    return out


def run_family(family: str, count: int, seed: int, budget: dict, folder: str, tag: str = "",
               reference_factor: int = 100, params: str | None = None, replan: tuple = ()) -> dict:
    import jax.numpy as jnp
    import numpy as np

    from wta_jax.env import make_env_data
    from wta_jax.io import file_sha256, load_set, set_params
    from wta_jax.model import cost_set, scenarios_from_set
    from wta_jax.policy import DEFAULT_POLICY, load_policy
    from wta_jax.solvers.exact import MAX_UNITS

    path = os.path.join(RESULTS, f"anytime_{family}{tag}.json")
    base = os.path.join(RESULTS, f"anytime_{family}.json")
    if os.path.exists(path):
        doc = json.load(open(path))
    elif tag and tag != "_quick" and os.path.exists(base):  # another policy's file: the methods without a policy
        doc = json.load(open(base))                         # are the same plans, so their rows are reused
        doc["rows"] = [r for r in doc["rows"] if not r["method"].startswith("policy")]
    else:
        doc = {"family": family, "count": count, "rows": []}
    if doc.get("count") != count:
        doc = {"family": family, "count": count, "rows": []}
    policy_file = params or DEFAULT_POLICY
    digest = file_sha256(policy_file)
    if doc.get("policy_sha256") != digest:  # rows of another policy are not this one's: planned anew
        doc["rows"] = [r for r in doc["rows"] if not r["method"].startswith("policy")]
    doc["policy"], doc["policy_sha256"] = common.rel(policy_file), digest
    doc["rows"] = [r for r in doc["rows"] if r["method"] not in replan]  # planned (and timed) anew
    d = load_set(common.held_out_set(family, "helsinki", count, seed, folder))
    p = set_params(d)
    data = make_env_data(scenarios_from_set(d), p)
    policy = load_policy(policy_file)
    exact_ok = d["unit_type"].shape[1] <= MAX_UNITS
    plans = {}
    listed = methods(budget, exact_ok)
    current = {(name, label) for name, label, _, _ in listed}
    # Rows of budgets (or methods) no longer listed are dropped: the table shows what this code plans.
    doc["rows"] = [r for r in doc["rows"] if r["method"] == "reference" or (r["method"], r["budget"]) in current]
    for name, label, x, fn in listed:
        done = next((r for r in doc["rows"] if r["method"] == name and r["budget"] == label), None)
        if done is not None and "J" in done:
            plans[(name, label)] = (np.asarray(done["J"]), np.asarray(done["feasible"]))
            continue
        (t, q), sec = timed(lambda: fn(policy, p, data))
        f = cost_set(data.scen, data.der, p, jnp.asarray(t), jnp.asarray(q))
        J, feas = np.asarray(f.J, float), np.asarray(f.feasible)
        row = {"method": name, "budget": label, "x": x, "ms_per_scenario": 1000 * sec / data.num_scenarios,
               "J": J.tolist(), "feasible": feas.tolist()}
        doc["rows"] = [r for r in doc["rows"] if not (r["method"] == name and r["budget"] == label)] + [row]
        common.write_json(path, doc, indent=None)
        plans[(name, label)] = (J, feas)
        print(f"{family} {name:30s} {label:14s} {row['ms_per_scenario']:9.2f} ms/scen, feasible {feas.mean():6.1%}",
              flush=True)
    if not exact_ok and not any(r["method"] == "reference" for r in doc["rows"]):
        # The reference for families too large for the exact solver: local search at reference_factor x the
        # largest budget (rounds of 10 x its steps), from the myopic greedy plan.
        chains, steps = max(budget["local"], key=lambda cs: cs[0] * cs[1])
        import jax

        from wta_jax.solvers.search import greedy_set, local_set

        idx = jnp.arange(data.num_scenarios)
        t, q = jax.block_until_ready(greedy_set(p, data, idx, True))
        t0 = time.perf_counter()
        for r in range(max(1, reference_factor // 10)):  # rounds of 10 x the steps
            t, q = local_set(p, data, idx, t, q, jax.random.PRNGKey(100 + r), chains, 10 * steps)
        jax.block_until_ready((t, q))  # the time of the search, not of its dispatch (compilation included)
        f = cost_set(data.scen, data.der, p, jnp.asarray(t), jnp.asarray(q))
        doc["rows"].append({"method": "reference", "budget": f"local {chains}x{steps} x{reference_factor}", "x": 0,
                            "ms_per_scenario": 1000 * (time.perf_counter() - t0) / data.num_scenarios,
                            "J": np.asarray(f.J, float).tolist(), "feasible": np.asarray(f.feasible).tolist()})
        common.write_json(path, doc, indent=None)
    ordered = in_listed_order(doc["rows"], [(name, label) for name, label, _, _ in listed])
    if ordered != doc["rows"]:  # re-planned rows were appended: back in the methods' order
        doc["rows"] = ordered
        common.write_json(path, doc, indent=None)
    return summarise(doc, exact_ok)


def in_listed_order(rows: list[dict], listed: list[tuple]) -> list[dict]:
    """``rows`` in the order of their ``(method, budget)`` in ``listed``; rows not in it (the reference) last, in
    their own order.

    Example:
        >>> rows = [{"method": "b", "budget": "-"}, {"method": "reference", "budget": "x"},
        ...         {"method": "a", "budget": "-"}]
        >>> [r["method"] for r in in_listed_order(rows, [("a", "-"), ("b", "-")])]
        ['a', 'b', 'reference']
    """
    rank = {key: i for i, key in enumerate(listed)}
    return sorted(rows, key=lambda r: rank.get((r["method"], r["budget"]), len(rank)))


def summarise(doc: dict, exact_ok: bool, best_known=None) -> dict:
    """Mean gap (over feasible plans) and feasible share per row, against exact or the best plan found (in this
    doc, and in ``best_known``, a per-scenario ``J`` found elsewhere, where given)."""
    import numpy as np

    rows = doc["rows"]
    Js = np.array([np.where(r["feasible"], r["J"], np.inf) for r in rows])
    if exact_ok:
        ref = Js[[r["method"] == "exact" for r in rows]][0]
    else:
        ref = Js.min(axis=0) if best_known is None else np.minimum(Js.min(axis=0), best_known)
    ok = np.isfinite(ref)
    table = []
    for r, J in zip(rows, Js):
        feas = np.isfinite(J) & ok
        gap = J[feas] / ref[feas] - 1
        table.append({"method": r["method"], "budget": r["budget"], "ms_per_scenario": r["ms_per_scenario"],
                      "feasible": float(np.mean(r["feasible"])), "mean_gap": float(np.mean(gap)) if gap.size else None,
                      "reference": "exact" if exact_ok else "best found"})
    return {"family": doc["family"], "count": doc["count"], "table": table}


def draw(summary: dict, out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from wta_jax.render import save_figure

    fig, ax = plt.subplots(figsize=(7, 4.5))
    by = {}
    for r in summary["table"]:
        if r["mean_gap"] is None or r["method"] in ("exact", "reference"):
            continue
        by.setdefault(r["method"], []).append(r)
    for name, rows in by.items():
        rows = sorted(rows, key=lambda r: r["ms_per_scenario"])
        ax.plot([r["ms_per_scenario"] for r in rows], [100 * max(r["mean_gap"], 1e-4) for r in rows], "o-",
                label=name, ms=4)
    for r in summary["table"]:
        if r["method"] == "exact":
            ax.axvline(r["ms_per_scenario"], color="k", ls="--", lw=1, label=f"exact ({r['ms_per_scenario']:.0f} ms)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("time per scenario (ms, batched, this 2-core CPU)")
    ax.set_ylabel(f"mean gap to {summary['table'][0]['reference']} (%)")
    ax.set_title(f"{summary['family']}: {summary['count']} held-out Helsinki scenarios")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    save_figure(fig, out)


def markdown(summaries: list[dict]) -> str:
    lines = ["# Anytime planning: mean gap against time per scenario", "",
             "`python -m experiments anytime` (see its docstring); gap over feasible plans, time per scenario of a "
             "batched call after compilation, this 2-core CPU.", ""]
    for s in summaries:
        lines += [f"## {s['family']} ({s['count']} scenarios, against {s['table'][0]['reference']})", "",
                  "| method | budget | ms per scenario | feasible | mean gap |", "| --- | --- | --- | --- | --- |"]
        for r in s["table"]:
            gap = "-" if r["mean_gap"] is None else f"{100 * r['mean_gap']:.3f} %"
            lines.append(f"| {r['method']} | {r['budget']} | {r['ms_per_scenario']:.2f} | {r['feasible']:.1%} "
                         f"| {gap} |")
        lines += ["", f"![{s['family']}](results/anytime_{s['family']}.png)", ""]
    return "\n".join(lines)


def compare(families: list[str], tags: list[str]) -> str:
    """Markdown of the policy rows of several policies' runs (``--tag``; ``shipped``: the untagged run) side by
    side, per family: time per scenario, feasible share and mean gap, against exact (s1-s3) or the best plan any
    run found (s4, s5)."""
    import numpy as np

    lines = ["# Anytime planning: policies side by side", "",
             f"`python -m experiments anytime --families {' '.join(families)} --compare {' '.join(tags)}`: the "
             f"policy rows of each policy's "
             "`--tag` run (`anytime_<family>_<tag>.json`), time per scenario of a batched call after compilation "
             "(this 2-core CPU) / feasible share / mean gap over feasible plans. s4, s5: against the best plan "
             "any method of any of these runs found.", ""]
    for fam in families:
        docs = {}
        for tag in tags:  # "shipped": the untagged run, the shipped policy's
            path = os.path.join(RESULTS, f"anytime_{fam}.json" if tag == "shipped" else f"anytime_{fam}_{tag}.json")
            if os.path.exists(path):
                docs[tag] = json.load(open(path))
        if not docs:
            continue
        exact_ok = fam in ("s1", "s2", "s3")
        best = np.min([np.where(r["feasible"], r["J"], np.inf) for d in docs.values() for r in d["rows"]], axis=0)
        tables = {tag: {(r["method"], r["budget"]): r for r in summarise(d, exact_ok, best)["table"]}
                  for tag, d in docs.items()}
        keys = [k for k in next(iter(tables.values())) if k[0].startswith("policy")]
        count = next(iter(docs.values()))["count"]
        lines += [f"## {fam} ({count} held-out Helsinki scenarios, against "
                  f"{'exact' if exact_ok else 'the best found'})", "",
                  "| method | budget | " + " | ".join(f"{t}: ms / feasible / gap" for t in docs) + " |",
                  "| --- | --- | " + " | ".join("---" for _ in docs) + " |"]
        for k in keys:
            cells = []
            for tag in docs:
                r = tables[tag].get(k)
                cells.append("-" if r is None or r["mean_gap"] is None else
                             f"{r['ms_per_scenario']:.2f} / {r['feasible']:.1%} / {100 * r['mean_gap']:.3f} %")
            lines.append(f"| {k[0]} | {k[1]} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--families", nargs="+", default=["s1", "s2", "s3"])
    ap.add_argument("--count", type=int, default=256)
    ap.add_argument("--seed", type=int, default=999)
    ap.add_argument("--budget", choices=["quick", "full", "large"], default="full",
                    help="full: every budget; large: fewer, for s4 and s5; quick: 16 s1 scenarios, a minute")
    ap.add_argument("--sets", default=common.SETS, help="folder for the held-out sets")
    ap.add_argument("--params", default=None, help="the policy (default: the shipped one); its rows are kept "
                                                   "with its SHA-256 and planned anew for another")
    ap.add_argument("--reference-factor", type=int, default=100,
                    help="s4, s5: the reference is local search at this many times the largest budget (a multiple "
                         "of 10)")
    ap.add_argument("--tag", default="", help="keep this run's rows in anytime_<family>_<tag>.json (the rows of "
                                                "methods without a policy copied from anytime_<family>.json), to "
                                                "compare policies with --compare")
    ap.add_argument("--compare", nargs="+", default=None, metavar="TAG",
                    help="write anytime_compare.md: the policy rows of these --tag runs side by side (plans nothing)")
    ap.add_argument("--replan", nargs="+", default=(), metavar="METHOD",
                    help="plan (and time) these methods' rows anew, e.g. --replan 'local search' AGA")
    args = ap.parse_args(argv)
    from wta_jax.io import atomic_write_text

    if args.compare:
        text = compare(args.families, args.compare)
        atomic_write_text(os.path.join(common.HERE, "anytime_compare.md"), text)
        print(text)
        return 0
    if args.tag and not args.tag.replace("_", "").isalnum() or args.tag in ("shipped", "quick"):
        raise SystemExit(f"--tag must be letters, digits and _, and neither shipped (the untagged run's name in "
                         f"--compare) nor quick, not {args.tag!r}")

    budget = {"full": FULL, "large": LARGE, "quick": QUICK}[args.budget]
    count = 16 if args.budget == "quick" else args.count
    families = ["s1"] if args.budget == "quick" else args.families
    os.makedirs(args.sets, exist_ok=True)
    summaries = []
    for fam in families:
        tag = "_quick" if args.budget == "quick" else f"_{args.tag}" if args.tag else ""
        s = run_family(fam, count, args.seed, budget, args.sets, tag, args.reference_factor, args.params,
                       tuple(args.replan))
        draw(s, os.path.join(RESULTS, f"anytime_{fam}{tag}.png"))
        summaries.append(s)
    if args.budget != "quick" and not args.tag:  # the report holds every family with results, not only this run's
        done = [f for f in ("s1", "s2", "s3", "s4", "s5") if os.path.exists(os.path.join(RESULTS, f"anytime_{f}.json"))]
        every = [summarise(json.load(open(os.path.join(RESULTS, f"anytime_{f}.json"))), f in ("s1", "s2", "s3"))
                 for f in done]
        atomic_write_text(os.path.join(common.HERE, "anytime.md"), markdown(every))
    print(markdown(summaries))
    return 0


if __name__ == "__main__":
    sys.exit(main())
