"""Imitation of exact plans as a polish of the RL policy: behaviour cloning of the exact solver's plans on the
training sets of s1-s3, from the default run's GSPPO policy, with the validation greedy gap tracked along the way.

    python -m experiments imitation                          # s1 s2 s3 training sets, 600 steps
    python -m experiments imitation --families s1 --steps 300

Trains :mod:`wta_jax.agents.imitation` on the exact plans of the 1,000-scenario Helsinki training sets
(``experiments/results/sets/train_<family>_1000_0.npz``, the sets the RL policies trained on; the plans are
solved once and cached beside each set, ``<set>.optima.npz``), evaluating greedy plans on validation sets
(Helsinki, seed 555, 256 scenarios per family; never the held-out sets) every ``--eval-every`` steps, and exports
the parameters of the step with the lowest mean validation gap as ``<out>/params.msgpack`` (the initial policy's
config, so ``wta plan --params`` reads it). Writes ``<out>/metrics.csv``, ``experiments/results/<name>.json`` and
``<name>.png``.
Score the export on the held-out sets with ``python -m experiments policy-sizes``.

``--dagger-rounds R`` (DAgger, Ross et al. 2011): ``R`` rounds of ``--steps`` steps each; every round first
plans the training sets with the current policy (greedy, guarded, as ``wta plan`` decodes), labels every state
its plans reach with the first decision of the best completion of the plan so far (the exact solver with the
plan's prefix fixed: :func:`wta_jax.agents.imitation.completion_labels`), and adds those trajectories to the
ones it trains on (the exact plans' and every earlier round's), so the policy learns from the states its own
mistakes lead to, not only from those on optimal plans:

    python -m experiments imitation --init checkpoints/imitation_v3_bc02/params.msgpack --families s1 s2 s3 \
        --dagger-families s1 s3 --dagger-rounds 3 --steps 200 --eval-every 50 --lr 3e-4 --lr-end 3e-5 \
        --out checkpoints/dagger --name dagger   # how the shipped policy was made (shipped_policy.sh's last stage)
"""
from __future__ import annotations

import argparse
import csv
import os
import sys
import time

from experiments import common


def expert_plans(set_path: str):
    """``(p, data, target, path, found, J_opt)``: a set and its exact plans (:func:`wta_jax.solvers.set_plans`,
    solved once and cached beside the set)."""
    from wta_jax.solvers import set_plans

    plans = set_plans(set_path)
    if plans is None:
        raise SystemExit(f"{set_path} is beyond the exact solver: no plans to imitate")
    return (*common.load_data(set_path), plans["target"], plans["path"], plans["found"], plans["J_opt"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--families", nargs="+", default=["s1", "s2", "s3"])
    ap.add_argument("--sets", nargs="+", default=None, metavar="FAMILY=SET.npz",
                    help="more training sets, each added to its family's (within 12 units)")
    ap.add_argument("--init", default=common.DEFAULT_RUN, help="initial policy (default: the default run's GSPPO policy, "
                                                        "checkpoints/default)")
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--eval-every", type=int, default=100)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--lr-end", type=float, default=None,
                    help="learning rate at the last step, cosine decay from --lr (default: constant --lr)")
    ap.add_argument("--value-coef", type=float, default=0.5)
    ap.add_argument("--dagger-rounds", type=int, default=0,
                    help="rounds of DAgger, each labelling the current policy's own plans, then --steps steps "
                         "(0: plain cloning)")
    ap.add_argument("--dagger-families", nargs="+", default=None,
                    help="the families whose own plans DAgger labels (default: all; the others keep their exact "
                         "plans only -- labelling costs one exact solve per step off the best completion)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=os.path.join(common.ROOT, "checkpoints", "imitation"))
    ap.add_argument("--name", default="imitation", help="results file stem in experiments/results/")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)

    import jax
    import jax.numpy as jnp
    import numpy as np
    import optax

    from wta_jax.agents.imitation import METRICS, expert_actions, expert_trajectories, make_imitation
    from wta_jax.evaluate import gap_to_exact
    from wta_jax.plan import plan_set
    from wta_jax.policy import Policy, export_policy, load_policy

    init = load_policy(args.init)
    cfg, net = init.config, init.network
    extra_sets = [item.split("=", 1) for item in args.sets or []]
    unknown = sorted({fam for fam, _ in extra_sets} - set(args.families))
    if unknown:
        raise SystemExit(f"--sets names families not in --families: {', '.join(unknown)}")
    if args.dagger_rounds < 0:
        raise SystemExit(f"--dagger-rounds must be >= 0, not {args.dagger_rounds}")
    dagger_families = args.families if args.dagger_families is None else args.dagger_families
    if set(dagger_families) - set(args.families):
        raise SystemExit(f"--dagger-families names families not in --families: "
                         f"{', '.join(sorted(set(dagger_families) - set(args.families)))}")
    trajectories, sizes, sets = [], {}, {}
    for fam in args.families:
        paths = [common.training_set(fam, 1000, 0)]
        paths += [path for f, path in extra_sets if f == fam]
        parts, sets[fam] = [], []
        for path in paths:  # a family's sets share its sizes; their trajectories are concatenated
            p, data, target, plan_path, found, j_opt = expert_plans(path)
            env = cfg.policy_env(p, data)
            index = np.flatnonzero(found)
            actions = expert_actions(target[index], plan_path[index], env.L)
            parts.append(expert_trajectories(env, jnp.asarray(index), jnp.asarray(actions)))
            sets[fam].append((os.path.basename(path), p, data, target, plan_path, found, j_opt))
        trajectories.append(concat(parts))
        sizes[fam] = int(trajectories[-1].final_J.shape[0])
        print(f"{fam}: {sizes[fam]} exact plans from {len(paths)} set(s)", flush=True)
    valid = {fam: common.load(common.validation_set(fam, 256, 555)) for fam in args.families}

    def validation(params) -> dict:
        out = {}
        for fam, (p, data, exact) in valid.items():
            t, q = plan_set(Policy(cfg, params), p, data)
            g = gap_to_exact(data, p, t, q, exact)
            out[fam] = {"mean_gap": g["mean_gap"], "feasible": g["feasible"]}
        return out

    rounds = max(args.dagger_rounds, 1)
    total = rounds * args.steps
    lr = args.lr if args.lr_end is None else optax.cosine_decay_schedule(args.lr, total, args.lr_end / args.lr)
    tx = optax.chain(optax.clip_by_global_norm(1.0), optax.adam(lr))
    params, opt_state = init.params, tx.init(init.params)
    key = jax.random.PRNGKey(args.seed)
    curve = [{"step": 0, "seconds": 0.0, "validation": validation(params)}]
    rows, t0, own, labelled = [], time.perf_counter(), {fam: [] for fam in args.families}, []
    best = (np.mean([v["mean_gap"] for v in curve[0]["validation"].values()]), 0, params)
    print(f"step 0: validation {curve[-1]['validation']}", flush=True)
    schedule = [(r, done) for r in range(rounds) for done in range(args.eval_every, args.steps + 1, args.eval_every)]
    for r, done in schedule:
        if done == args.eval_every:  # a round begins: (DAgger) label the policy's own plans, then compile
            if args.dagger_rounds:
                for fam in dagger_families:
                    traj, stats = own_trajectories(cfg, params, sets[fam])
                    own[fam].append(traj)
                    labelled.append({"round": r + 1, "family": fam, **stats})
                    print(f"round {r + 1}: {fam} {stats}", flush=True)
            data = trajectories + [concat(own[fam]) for fam in args.families if own[fam]]
            train = jax.jit(make_imitation(net, tx, data, args.batch, args.value_coef), static_argnums=3)
        done += r * args.steps
        key, k = jax.random.split(key)
        params, opt_state, m = train(params, opt_state, k, args.eval_every)
        m = {name: np.asarray(v) for name, v in m.items()}
        rows += [{"step": done - args.eval_every + i + 1, **{n: float(m[n][i]) for n in METRICS}}
                 for i in range(args.eval_every)]
        v = validation(params)
        seconds = time.perf_counter() - t0
        curve.append({"step": done, "seconds": seconds, "validation": v})
        gap = float(np.mean([x["mean_gap"] for x in v.values()]))
        if gap < best[0]:
            best = (gap, done, params)
        rate = done / seconds
        print(f"step {done}/{total} | {rate:.1f} steps/s | cross-entropy {m['cross_entropy'][-1]:.4f} | "
              f"accuracy {m['accuracy'][-1]:.3f} | validation " + ", ".join(
                  f"{f} {100 * x['mean_gap']:.2f} %" for f, x in v.items()) +
              f" | ETA {(total - done) / rate / 60:.1f} min", flush=True)
    with open(os.path.join(args.out, "metrics.csv"), "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=["step", *METRICS])
        w.writeheader()
        w.writerows(rows)
    extra = {"imitation": {**vars(args), "best_step": best[1], "init": args.init,
                           "train_scenarios": sizes}}
    export_policy(os.path.join(args.out, "params.msgpack"), cfg, best[2], extra)
    doc = {"command": common.command("imitation", argv),
           "config": vars(args), "train_scenarios": sizes, "best_step": best[1], "curve": curve,
           "dagger": labelled,
           "seconds": time.perf_counter() - t0}
    common.write_result(common.RESULTS, args.name, doc)
    plot(doc, os.path.join(common.RESULTS, f"{args.name}.png"))
    print(f"best validation step {best[1]} (mean gap {100 * best[0]:.2f} %); wrote {args.out}/params.msgpack")
    return 0


def concat(parts):
    """One family's trajectories ``[N, S, ...]`` from several sets' (scenarios concatenated)."""
    import jax
    import jax.numpy as jnp

    return jax.tree_util.tree_map(lambda *x: jnp.concatenate(x, axis=-1 if x[0].ndim == 1 else 1), *parts)


def own_trajectories(cfg, params, family_sets):
    """DAgger's data for one family: the policy's guarded greedy plans of each of its training sets, replayed,
    every step labelled with the best completion's decision (:func:`wta_jax.agents.imitation.completion_labels`,
    the exact plans as the empty prefix's); scenarios with no exact plan, or whose plan reaches a state no
    completion covers, are left out. Returns ``(trajectories, stats)``."""
    import jax.numpy as jnp
    import numpy as np

    from wta_jax.agents.imitation import completion_labels, expert_actions, policy_trajectories
    from wta_jax.plan import plan_set
    from wta_jax.policy import Policy

    parts, steps = [], 0
    stats = {"scenarios": 0, "steps_off_best": 0.0, "solves": 0, "dropped": 0}
    for name, p, data, target, path, found, j_opt in family_sets:
        env = cfg.policy_env(p, data)
        t, q = plan_set(Policy(cfg, params), p, data)
        labels, ok, solves = completion_labels(data, p, t, q, env.L, optimum=(target, path, j_opt),
                                               progress=f"labelling {name}")
        keep = np.flatnonzero(ok & found)  # (rows with no exact plan: the optimum passed there is not one)
        actions = expert_actions(t, q, env.L)
        parts.append(policy_trajectories(env, jnp.asarray(keep), jnp.asarray(actions[keep]),
                                         jnp.asarray(labels[keep])))
        real = np.asarray(data.scen.unit_mask)[keep]
        stats["scenarios"] += int(keep.size)
        steps += int(real.sum())
        stats["steps_off_best"] += float(np.sum((labels[keep] != actions[keep]) & real))
        stats["solves"] += solves
        stats["dropped"] += int(len(t) - keep.size)
    stats["steps_off_best"] = round(stats["steps_off_best"] / max(steps, 1), 4)  # share of the plans' steps
    return concat(parts), stats


def plot(doc: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    steps = [c["step"] for c in doc["curve"]]
    for fam in doc["curve"][0]["validation"]:
        ax.plot(steps, [100 * c["validation"][fam]["mean_gap"] for c in doc["curve"]], marker="o", label=fam)
    rounds = doc["config"].get("dagger_rounds", 0)
    for r in range(rounds):  # a DAgger round begins: the policy's own plans labelled, added to the data
        ax.axvline(r * doc["config"]["steps"], color="grey", lw=0.8, ls=":")
    ax.set_xlabel("imitation steps (0: the initial policy)"
                  + ("; dotted: a DAgger round's labelling" if rounds else ""))
    ax.set_ylabel("validation greedy gap (%)")
    ax.set_title(f"DAgger, {rounds} rounds, from the initial policy" if rounds
                 else "Cloning exact plans from the RL policy")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path + ".tmp.png", dpi=120)
    plt.close(fig)
    os.replace(path + ".tmp.png", path)


if __name__ == "__main__":
    sys.exit(main())
