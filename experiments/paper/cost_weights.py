"""Figs 11-14 of the paper: the cost weights. Four settings, 0.7 on one of ``beta1..beta4`` (time, threat,
remaining force, dynamic environment) and 0.1 on the others.

A setting is the same scenarios with other weights: the sets' ``params_json`` rewritten (the scenario tensors
do not depend on ``beta``). For each setting:

- one fixed held-out s1 scenario (index 0 of the held-out set) planned by the exact optimum, by the
  default-weight policy (the Fig. 5 GSPPO run, trained at ``beta = 0.25`` each) and by a GSPPO policy trained at
  that setting (same budget, 2 seeds); each plan drawn on the map and its groups listed the way the paper
  does ("units 0, 1, 4 and 5 form one group against target 2 ...");
- over the held-out scenarios: the mean of each unweighted cost part (``T / T0``, ``M / M0``, ``1 - S / S0``,
  ``De / De0``), the units left in reserve, ``J``, the gap to the setting's exact optimum and the feasible
  share, for the same three planners (greedy, cover guard).

Writes ``<results>/fig11_14_weights.json``, ``.md``, ``fig11_14_weights_parts.png`` and, per setting ``b``,
``fig<11 + b>_beta<b + 1>_<planner>.png``.

    python -m experiments weights --budget full
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

import numpy as np

from experiments import common
from experiments.paper import suite

NAME = "fig11_14_weights"
SETTINGS = tuple(tuple(0.7 if i == b else 0.1 for i in range(4)) for b in range(4))
PARTS = ("time T/T0", "threat M/M0", "force 1-S/S0", "dynamic De/De0")
# The paper's groups of its Figs 11-14 (its own scenario, not ours), quoted for the report.
PAPER_GROUPS = {
    0: "units 0, 1, 4 and 5 against target 2; unit 2 against 1; unit 3 against 3; unit 6 against 0",
    1: "units 0, 3, 4 and 5 against target 1; unit 1 against 2; unit 2 against 3; unit 6 against 0",
    2: "unit 0 against target 3; unit 1 against 2; unit 3 against 0; unit 5 against 1; units 2, 4, 6 in reserve",
    3: "units 0, 3 and 5 against target 1; unit 1 against 3; units 2 and 6 against 2; unit 4 against 0",
}


def reweighted(set_path: str, beta: tuple[float, ...]) -> str:
    """A copy of the set with ``beta`` in its model constants, beside it (made once)."""
    from wta_jax.io import load_set
    from wta_jax.preprocessing.scenarios import write_set

    tag = "_".join(f"{b:g}" for b in beta).replace(".", "")
    out = set_path[:-4] + f"_beta{tag}.npz"
    if not os.path.exists(out):
        d = dict(load_set(set_path))
        params = json.loads(str(d["params_json"]))
        params["beta"] = list(beta)
        d["params_json"] = np.asarray(json.dumps(params, sort_keys=True))
        write_set(out, d)
    return out


def _units(units: list[int]) -> str:
    if len(units) == 1:
        return f"unit {units[0]}"
    return "units " + ", ".join(map(str, units[:-1])) + f" and {units[-1]}"


def groups_text(target: np.ndarray) -> str:
    """The paper's way of listing a plan: who attacks what together, and who stays in reserve."""
    parts = []
    for j in sorted({int(t) for t in target if t >= 0}):
        units = [i for i, t in enumerate(target) if t == j]
        parts.append(f"{_units(units)} {'form a group' if len(units) > 1 else 'alone'} against target {j}")
    reserve = [i for i, t in enumerate(target) if t < 0]
    if reserve:
        parts.append(f"{_units(reserve)} in reserve")
    return "; ".join(parts)


def cost_parts(p, data, target, path) -> dict:
    import jax.numpy as jnp

    from wta_jax.model import cost_set

    f = cost_set(data.scen, data.der, p, jnp.asarray(target), jnp.asarray(path))
    der = data.der
    parts = np.stack([np.asarray(f.T / der.T0), np.asarray(f.M / der.M0), np.asarray(1.0 - f.S / der.S0),
                      np.asarray(f.De / der.De0)], -1)
    return {"parts": parts.mean(0).tolist(), "reserve": float((np.asarray(target) < 0).sum(1).mean()),
            "J": np.asarray(f.J), "feasible": np.asarray(f.feasible)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--index", type=int, default=0, help="the held-out scenario drawn for Figs 11-14")
    ap.add_argument("--settings", nargs="+", type=int, default=[1, 2, 3, 4], choices=[1, 2, 3, 4],
                    help="which settings (b: 0.7 on beta_b)")
    suite.add_budget_args(ap)
    args = ap.parse_args(argv)
    budget = suite.budget_of(args)
    started = time.perf_counter()
    weights_budget = dataclasses.replace(budget, seeds=min(budget.seeds, 2))
    train_set = suite.training_set("s1", budget)
    held = suite.heldout_set("s1", budget)
    default_run = suite.train("gsppo", train_set, suite.run_folder(budget, "s1", "gsppo"), budget)
    trained = {}
    chosen = [(b - 1, SETTINGS[b - 1]) for b in sorted(set(args.settings))]
    for b, beta in chosen:
        trained[b] = suite.train("gsppo", reweighted(train_set, beta),
                                 suite.run_folder(weights_budget, "s1", "gsppo", tag=f"_beta{b + 1}"), weights_budget)
    from wta_jax.io import load_set
    from wta_jax.plan import plan_set
    from wta_jax.policy import load_policy
    from wta_jax.render import render_scenario

    default_policy = load_policy(os.path.join(default_run, "params.msgpack"))
    doc = {**budget.record(), "weights_seeds": weights_budget.seeds, "heldout_set": common.rel(held),
           "index": args.index, "default_run": common.run_record(default_run), "settings": []}
    for b, beta in chosen:
        set_b = reweighted(held, beta)
        p, data, exact = common.load(set_b)
        planners = {"exact": (exact.target, exact.path),
                    "default-weight policy": plan_set(default_policy, p, data, 0),
                    "policy trained at this setting": plan_set(load_policy(os.path.join(trained[b],
                                                                                        "params.msgpack")), p, data, 0)}
        row = {"setting": b + 1, "beta": list(beta), "run": common.run_record(trained[b]), "planners": {}}
        raw = load_set(set_b)
        for name, (t, q) in planners.items():
            t, q = np.asarray(t), np.asarray(q)
            c = cost_parts(p, data, t, q)
            ok = c["feasible"] & np.asarray(exact.found)
            gap = c["J"][ok] / np.asarray(exact.optimum)[ok] - 1.0
            short = "exact" if name == "exact" else ("default" if name.startswith("default") else "trained")
            png = None
            if short != "default":  # drawn: the optimum and the setting's own policy (the paper's figures)
                png = f"fig{11 + b}_beta{b + 1}_{short}.png"
                render_scenario(raw, args.index, os.path.join(budget.results, png),
                                plan={"target": t[args.index].tolist(), "path": q[args.index].tolist()},
                                candidates=False, title=f"beta = {beta}: {name}, held-out scenario {args.index}")
            row["planners"][name] = {"parts": c["parts"], "reserve": c["reserve"],
                                     "mean_J": float(c["J"][ok].mean()) if ok.any() else None,
                                     "mean_gap": float(gap.mean()) if gap.size else None,
                                     "feasible": float(c["feasible"].mean()), "png": png,
                                     "groups": groups_text(t[args.index]),
                                     "plan": {"target": t[args.index].tolist(), "path": q[args.index].tolist()}}
        doc["settings"].append(row)
    draw_parts(doc, os.path.join(budget.results, f"{NAME}_parts.png"))
    common.write_result(budget.results, NAME, doc, markdown(doc), started)
    return doc


def draw_parts(doc: dict, out: str) -> None:
    from wta_jax.render import plt, save_figure

    planners = list(doc["settings"][0]["planners"])
    fig, axes = plt.subplots(1, len(doc["settings"]), figsize=(3 * len(doc["settings"]), 3.2), sharey=True,
                             squeeze=False)
    axes = axes[0]
    width = 0.8 / len(planners)
    for ax, row in zip(axes, doc["settings"]):
        b = row["setting"] - 1
        for k, name in enumerate(planners):
            ax.bar(np.arange(4) + k * width, row["planners"][name]["parts"], width, label=name)
        ax.set_xticks(np.arange(4) + width * (len(planners) - 1) / 2, ["T/T0", "M/M0", "1-S/S0", "De/De0"],
                      fontsize=8)
        ax.set_title(f"Fig. {11 + b}: beta{b + 1} = 0.7", fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    axes[0].set_ylabel(f"mean over {doc['heldout_scenarios']} held-out s1")
    axes[-1].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, out, dpi=110)


def markdown(doc: dict) -> str:
    lines = ["### Figs 11-14: cost weights", "",
             f"Held-out s1 set `{doc['heldout_set']}` with the weights rewritten; the default-weight policy is "
             f"the Fig. 5 GSPPO run ({doc['seeds']} seeds, best exported); each setting's own GSPPO policy trained "
             f"{doc['env_steps_per_seed']:,} env steps per seed, {doc['weights_seeds']} seeds, on the training set "
             f"with that setting's weights. Greedy plans with the cover guard. `python -m experiments weights "
             f"--budget {doc['budget']}`.", "",
             f"![cost parts]({NAME}_parts.png)", "",
             "| setting | planner | T/T0 | M/M0 | 1-S/S0 | De/De0 | units in reserve | mean J | gap % | feasible |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for row in doc["settings"]:
        b = row["setting"] - 1
        for name, r in row["planners"].items():
            gap = suite.pct(r["mean_gap"])
            mj = "n/a" if r["mean_J"] is None else f"{r['mean_J']:.4f}"
            lines.append(f"| beta{b + 1} = 0.7 | {name} | " + " | ".join(f"{x:.4f}" for x in r["parts"])
                         + f" | {r['reserve']:.2f} | {mj} | {gap} | {r['feasible']:.1%} |")
    lines += ["", f"Held-out scenario {doc['index']}, the groups of each plan (the paper's, of its own scenario, "
              "last):", ""]
    for row in doc["settings"]:
        b = row["setting"] - 1
        lines.append(f"- **Fig. {11 + b}, beta = {tuple(row['beta'])}**")
        for name, r in row["planners"].items():
            drawn = f" ([map]({r['png']}))" if r["png"] else ""
            lines.append(f"  - {name}{drawn}: {r['groups']}")
        lines.append(f"  - paper: {PAPER_GROUPS[b]}")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
