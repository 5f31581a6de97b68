"""The paper's ablation (section 6.2): ppo, ppo-ehr, ppo-npe and gsppo at equal env steps, several seeds each.

Each variant trains ``--seeds`` seeds vmapped in one program on the same training set; every seed's exported
parameters are then planned greedily on the held-out set and scored against the exact optimum: the policy's
own choices (no cover guard: the variants' learning is what is compared), and with the guard. Writes
``experiments/results/ablation.json`` and ``ablation_curves.png`` (mean final J of the sampled training
episodes, averaged over seeds).

    python experiments/ablation.py --updates 60 --num-envs 256 --seeds 3
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

ALGOS = ("ppo", "ppo-ehr", "ppo-npe", "gsppo")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", default=os.path.join(ROOT, "checkpoints", "default", "train_s1_1000_0.npz"))
    ap.add_argument("--heldout", default=os.path.join(HERE, "results", "heldout_s1_999.npz"))
    ap.add_argument("--updates", type=int, default=60)
    ap.add_argument("--num-envs", type=int, default=256)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--out", default=os.path.join(ROOT, "checkpoints", "ablation"))
    args = ap.parse_args(argv)
    import numpy as np

    from wta_jax.env import make_env_data
    from wta_jax.evaluate import gap_to_exact
    from wta_jax.io import load_set, set_params
    from wta_jax.model import scenarios_from_set
    from wta_jax.plan import load_policy, plan_set
    from wta_jax.render import plt
    from wta_jax.solvers import solve

    d = load_set(args.heldout)
    p = set_params(d)
    data = make_env_data(scenarios_from_set(d), p)
    exact = solve("exact", p, data)
    results, curves = {}, {}
    for algo in ALGOS:
        out = os.path.join(args.out, algo)
        if not os.path.exists(os.path.join(out, "params.msgpack")):
            subprocess.run([sys.executable, "-m", "wta_jax.cli", "train", "--set", args.set, "--algo", algo,
                            "--seeds", str(args.seeds), "--updates", str(args.updates),
                            "--num-envs", str(args.num_envs), "--out", out], check=True, cwd=ROOT)
        gaps, feas, g_gaps, g_feas = [], [], [], []
        for s in range(args.seeds):
            pol = load_policy(os.path.join(out, f"params_seed{s}.msgpack"))
            for guard, gap_list, feas_list in ((False, gaps, feas), (True, g_gaps, g_feas)):
                g = gap_to_exact(data, p, *plan_set(pol, p, data, 0, guard=guard), exact)
                gap_list.append(g["mean_gap"])
                feas_list.append(g["feasible"])
        with open(os.path.join(out, "metrics.csv")) as fh:
            rows = list(csv.DictReader(fh))
        ups = sorted({int(r["update"]) for r in rows})
        curves[algo] = (ups, [np.mean([float(r["mean_final_J"]) for r in rows if int(r["update"]) == u]) for u in ups],
                        [int(r["env_steps"]) for r in rows if r["seed"] == "0"])
        results[algo] = {"gap_mean": float(np.mean(gaps)), "gap_std": float(np.std(gaps)), "gaps": gaps,
                         "feasible_mean": float(np.mean(feas)), "feasible": feas,
                         "guarded_gap_mean": float(np.mean(g_gaps)), "guarded_gap_std": float(np.std(g_gaps)),
                         "guarded_feasible_mean": float(np.mean(g_feas)),
                         "env_steps_per_seed": curves[algo][2][-1]}
        print(f"{algo:8s} greedy gap to exact {100 * np.mean(gaps):6.2f} % +- {100 * np.std(gaps):5.2f} "
              f"(seeds {', '.join(f'{100 * g:.2f}' for g in gaps)}), feasible {np.mean(feas):.1%}; guarded "
              f"{100 * np.mean(g_gaps):6.2f} % +- {100 * np.std(g_gaps):5.2f}, feasible {np.mean(g_feas):.1%}")
    fig, ax = plt.subplots(figsize=(7, 4))
    for algo, (ups, js, steps) in curves.items():
        ax.plot(steps, js, label=algo)
    ax.set_xlabel("env steps per seed")
    ax.set_ylabel(f"mean final J of training episodes (mean of {args.seeds} seeds)")
    ax.legend()
    ax.grid(alpha=0.3)
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    fig.savefig(os.path.join(HERE, "results", "ablation_curves.png"), dpi=120, bbox_inches="tight")
    with open(os.path.join(HERE, "results", "ablation.json"), "w") as fh:
        json.dump({"args": vars(args), "results": results}, fh, indent=2)


if __name__ == "__main__":
    main()
