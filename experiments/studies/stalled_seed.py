"""Why one GSPPO seed of the 4.3 M-step baselines study stalls: seed 1 plans the held-out s1 set at 7.70 %
above the optimum where seeds 0 and 2 reach 3.41 and 3.42 % (``experiments/results/baselines_4300k.md``).

Three looks, each seed's final network (``checkpoints/baselines/gsppo_4300800_seed<k>``) side by side:

1. **Its learning curve** (the run's ``curve.csv``): when the seeds part.
2. **Its plans**: greedy plans of the held-out s1 scenarios beside the exact optimum's: how often the plan
   assigns every unit as the optimum does, keeps the same units in reserve, and how many units it keeps back.
3. **Can it still learn?** Each final network trains on, warm-started (``wta train --init``, fresh optimiser and
   schedules, GSPPO's defaults, plasticity diagnostics on), for ``--updates`` updates on the same training set.
   A network that has lost its plasticity learns less than a healthy one from the same start of the schedule;
   its diagnostics at the first update (dormant units, effective rank, weight norms) are those of the final
   network. Held-out gaps after the continuation say whether the stall was a place the network could leave.

    python -m experiments stalled-seed             # ~3 continuation runs of 573,440 steps (a few minutes each)

Writes ``experiments/results/stalled_seed.{json,md,png}``; the continuation runs go to
``checkpoints/stalled_seed/`` (reused where they exist).
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from experiments import common
from experiments.paper import suite

RUNS = os.path.join(common.ROOT, "checkpoints", "baselines")
OUT = os.path.join(common.ROOT, "checkpoints", "stalled_seed")
NAME = "stalled_seed"
DIAGNOSTICS = ("entropy", "dormant_context", "dormant_summary", "dormant_scorer", "dormant_value", "saturated_gru",
               "srank_context", "srank_summary", "norm_encoder", "norm_policy", "norm_value")


def plan_structure(target: np.ndarray, path: np.ndarray, exact) -> dict:
    """How greedy plans ``[S, N]`` differ from the optimum's: share of scenarios with the optimum's targets for
    every unit, with its reserve (the same units kept back), with its targets and paths, and the mean units kept
    back by each."""
    et, ep = np.asarray(exact.target), np.asarray(exact.path)
    same_target = (target == et).all(1)
    return {"same_targets": float(same_target.mean()),
            "same_reserve": float(((target < 0) == (et < 0)).all(1).mean()),
            "same_plan": float((same_target & ((path == ep) | (et < 0)).all(1)).mean()),
            "reserve": float((target < 0).sum(1).mean()), "reserve_optimum": float((et < 0).sum(1).mean())}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--updates", type=int, default=40, help="updates of each warm-started continuation")
    ap.add_argument("--count", type=int, default=256, help="held-out s1 scenarios (bundled map, seed 999)")
    args = ap.parse_args(argv)
    started = time.perf_counter()
    from wta_jax.evaluate import gap_to_exact
    from wta_jax.plan import plan_set
    from wta_jax.policy import load_policy

    train_set = common.training_set("s1")
    p, data, exact = common.load(common.held_out_set("s1", "helsinki", args.count))
    doc = {"study": NAME, "updates": args.updates, "heldout_scenarios": args.count, "train_set": common.rel(train_set),
           "seeds": {}}
    curves, continued = {}, {}
    for s in args.seeds:
        run = os.path.join(RUNS, f"gsppo_4300800_seed{s}")
        curves[s] = suite.read_metrics(run, "curve.csv")
        pol = load_policy(os.path.join(run, "params.msgpack"))
        t, q = plan_set(pol, p, data, 0)
        out = common.train_run(os.path.join(OUT, f"seed{s}_plus{args.updates}"), "gsppo", train_set,
                               ["--init", os.path.join(run, "params.msgpack"), "--updates", str(args.updates),
                                "--seed", str(s)], label=f"seed {s} continued")
        rows = suite.read_metrics(out)
        continued[s] = rows
        t2, q2 = plan_set(load_policy(os.path.join(out, "params.msgpack")), p, data, 0)
        doc["seeds"][s] = {
            "final_training_reward": float(np.mean([r["normalised_reward"] for r in curves[s][-30:]])),
            "heldout": gap_to_exact(data, p, t, q, exact), "plans": plan_structure(t, q, exact),
            "continued": {"run": common.run_record(out), "heldout": gap_to_exact(data, p, t2, q2, exact),
                          "plans": plan_structure(t2, q2, exact),
                          "first_update": {k: rows[0].get(k) for k in DIAGNOSTICS},
                          "last_update": {k: rows[-1].get(k) for k in DIAGNOSTICS},
                          "training_reward": [r["normalised_reward"] for r in rows]}}
    # Where the stalled seed (the worst held-out gap) parts from the others: the update from which its training
    # reward, a mean over the last 10 updates, stays below every other seed's.
    window = 10
    smooth = {s: np.convolve([r["normalised_reward"] for r in c], np.ones(window) / window, mode="valid")
              for s, c in curves.items()}  # entry i: updates i + 1 .. i + window
    worst = max(doc["seeds"], key=lambda s: doc["seeds"][s]["heldout"]["mean_gap"])
    below = np.all([smooth[worst] < smooth[o] for o in smooth if o != worst], axis=0)
    above = np.flatnonzero(~below)
    doc["stalled_seed"] = worst
    doc["parted_at_update"] = int(above[-1] + 1 + window) if above.size else window
    draw(curves, continued, doc, os.path.join(common.RESULTS, f"{NAME}.png"))
    common.write_result(common.RESULTS, NAME, doc, markdown(doc), started)
    return doc


def draw(curves: dict, continued: dict, doc: dict, out: str) -> None:
    from wta_jax.render import plt, save_figure

    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    for s, rows in curves.items():
        x = [r["env_steps"] for r in rows]
        axes[0].plot(x, [r["normalised_reward"] for r in rows], lw=1, label=f"seed {s}")
        c = continued[s]
        axes[1].plot(range(1, len(c) + 1), [r["normalised_reward"] for r in c], lw=1, label=f"seed {s} continued")
        axes[2].plot(range(1, len(c) + 1), [r.get("dormant_summary", np.nan) for r in c], lw=1, label=f"seed {s}")
    axes[0].set_yscale("symlog", linthresh=0.1)
    axes[0].set_ylim(-1, 0.01)
    axes[0].set_title("4.3 M-step runs: training reward", fontsize=9)
    axes[0].set_xlabel("environment steps")
    axes[1].set_title(f"warm-started continuation ({doc['updates']} updates): training reward", fontsize=9)
    axes[1].set_xlabel("update")
    axes[2].set_title("continuation: dormant share of the summary layer", fontsize=9)
    axes[2].set_xlabel("update")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, out, dpi=120)


def markdown(doc: dict) -> str:
    cmd = "`python -m experiments stalled-seed`"
    lines = ["### GSPPO's stalled seed (the 4.3 M-step baselines study)", "",
             f"Seed {doc['stalled_seed']} parts from the others from about update {doc['parted_at_update']} on "
             f"(its 10-update mean training reward below both others' from then). Greedy plans of "
             f"{doc['heldout_scenarios']} held-out s1 scenarios (cover guard on), before and after a warm-started "
             f"continuation of {doc['updates']} updates (GSPPO's defaults, fresh optimiser and schedules). {cmd}.",
             "", f"![{NAME}]({NAME}.png)", "",
             "| seed | final training reward | held-out gap % | same targets as the optimum | same reserve | "
             "units kept back (optimum) | after continuing: gap % | same targets |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for s, r in doc["seeds"].items():
        c = r["continued"]
        lines.append(f"| {s} | {r['final_training_reward']:.4f} | {suite.pct(r['heldout']['mean_gap'])} | "
                     f"{r['plans']['same_targets']:.1%} | {r['plans']['same_reserve']:.1%} | "
                     f"{r['plans']['reserve']:.2f} ({r['plans']['reserve_optimum']:.2f}) | "
                     f"{suite.pct(c['heldout']['mean_gap'])} | {c['plans']['same_targets']:.1%} |")
    lines += ["", "Plasticity diagnostics of each final network (the continuation's first update) and after the "
              "continuation:", "", "| seed | " + " | ".join(DIAGNOSTICS) + " |",
              "| --- |" + " --- |" * len(DIAGNOSTICS)]
    for s, r in doc["seeds"].items():
        for when in ("first_update", "last_update"):
            vals = r["continued"][when]
            lines.append(f"| {s} {'final' if when == 'first_update' else 'continued'} | " + " | ".join(
                "n/a" if vals.get(k) is None else f"{vals[k]:.3g}" for k in DIAGNOSTICS) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
