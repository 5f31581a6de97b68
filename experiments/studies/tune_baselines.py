"""The same small search for every RL baseline: learning rate x one key hyperparameter, each run scored by its
greedy plans on a validation set (Helsinki s1, seed 555: neither the training set nor a held-out set).

    python -m experiments tune-baselines                                     # 150 updates a run (268,800 env steps)
    python -m experiments tune-baselines --grid replay --updates 1000 --name tuning_replay_1000  # 1.79 M steps

Grids (``--grid``): ``lr`` in {3e-4, 1e-3} x, in the ``first``, Rainbow's ``noisy_sigma`` in {0.1, 0.5} / SAC's
and CrossQ's ``init_alpha`` in {0.001, 0.01}; in ``replay``, every baseline's ``grad_steps`` per update in
{4, 16} (the replay ratio). Runs go to ``checkpoints/tuning/<algo>_<lr>_<key><value>_<updates>`` (a rerun
resumes an interrupted one from its checkpoint). Each run's score is written as soon as it is known to
``experiments/results/tuning_runs/<name>/<run>.json`` (committed, so a grid can be finished on another machine
after ``checkpoints/`` is gone, and a run with a score file is never trained again); the table of every scored run
goes to ``experiments/results/<name>.json`` and ``.md`` (default ``tuning``). ``--lrs`` / ``--values`` train part
of a grid, ``--actor-loss forward-kl`` SAC's or CrossQ's runs with the forward-KL policy step.
"""
from __future__ import annotations

import argparse
import json
import os

from experiments import common

# The first grid's key hyperparameters: SAC's and CrossQ's initial temperature (in runs this short the
# automatic temperature hardly moves, 1.79M-step CrossQ: 0.010 -> 0.0072, so it sets how sharp the policy
# gets) and Rainbow's noise. The second grid's, the same for all three: gradient steps per update, the replay
# ratio. An update stores 256 x 7 = 1,792 transitions and takes 4 steps of 256 by default, so each transition
# is replayed 0.57 times on average (PPO's epochs use each 4 times), far below the one gradient step per
# environment step of the papers' settings. The gradient steps are not free on this CPU: 16 instead of 4
# made SAC's updates about 2.3 times slower (a 1,000-update run 736 -> 1,711 s, both beside other jobs).
GRIDS = {"first": {"rainbow": ("noisy_sigma", (0.1, 0.5)), "sac": ("init_alpha", (0.001, 0.01)),
                   "crossq": ("init_alpha", (0.001, 0.01))},
         "replay": {algo: ("grad_steps", (4, 16)) for algo in ("rainbow", "sac", "crossq")}}
LRS = (3e-4, 1e-3)


def run_key(algo: str, lr: float, name: str, value: float, updates: int, actor_loss: str | None) -> str:
    """A run's folder name under ``checkpoints/tuning/`` and its score file's name."""
    return f"{algo}_{lr:g}_{name}{value:g}_{updates}" + ("_fkl" if actor_loss == "forward-kl" else "")


def grid_runs(grid: str, algos, updates: int, losses=("reverse-kl", "forward-kl")):
    """Every run of ``grid`` for ``algos``: ``(algo, lr, name, value, actor_loss, key)``, the soft baselines'
    once per actor loss in ``losses``, Rainbow's once (``actor_loss`` None)."""
    for algo in algos:
        name, values = GRIDS[grid][algo]
        for lr in LRS:
            for v in values:
                for loss in (None,) if algo == "rainbow" else losses:
                    yield algo, lr, name, v, loss, run_key(algo, lr, name, v, updates, loss)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", choices=list(GRIDS), default="first")
    ap.add_argument("--algos", nargs="+", default=["rainbow", "sac", "crossq"])
    ap.add_argument("--updates", type=int, default=150)
    ap.add_argument("--name", default="tuning", help="results file stem in experiments/results/")
    ap.add_argument("--lrs", type=float, nargs="+", default=list(LRS), help="train only these learning rates")
    ap.add_argument("--values", type=float, nargs="+", help="train only these values of the key hyperparameter")
    ap.add_argument("--actor-loss", choices=["reverse-kl", "forward-kl"], default="reverse-kl",
                    help="SAC's and CrossQ's policy step, passed to every run (the grids were defined with the "
                         "reverse KL, the default before the replay tuning); forward-kl runs end in _fkl and "
                         "leave Rainbow out")
    ap.add_argument("--table-only", action="store_true", help="write the table from the scores on disk, train nothing")
    args = ap.parse_args(argv)
    scores_dir = os.path.join(common.RESULTS, "tuning_runs", args.name)
    if not args.table_only:
        train_runs(args, scores_dir)
    write_table(args, scores_dir, os.path.join(common.RESULTS, args.name))


def train_runs(args, scores_dir: str) -> None:
    """Train and score every selected run of the grid that has no score file yet.

    Each score is written to ``experiments/results/tuning_runs/<name>/<run>.json`` as soon as it is known, so
    a grid trained in several parts (``checkpoints/`` need not outlive a part) keeps every finished run."""
    todo = []
    for algo, lr, name, v, loss, key in grid_runs(args.grid, args.algos, args.updates, (args.actor_loss,)):
        if loss is None and args.actor_loss == "forward-kl":
            continue  # Rainbow has no forward-KL runs
        if lr in args.lrs and (not args.values or v in args.values) \
                and not os.path.exists(os.path.join(scores_dir, key + ".json")):
            todo.append((algo, lr, name, v, loss, key))
    if not todo:
        return
    train_set = common.training_set("s1", 1000, 0)
    valid = common.validation_set("s1", 256, 555)
    from wta_jax.evaluate import gap_to_exact
    from wta_jax.plan import plan_set
    from wta_jax.policy import load_policy

    p, data, exact = common.load(valid)
    for algo, lr, name, v, loss, key in todo:
        out = common.train_run(os.path.join(common.ROOT, "checkpoints", "tuning", key), algo, train_set,
                               ["--updates", str(args.updates), "--lr", str(lr), f"--{name.replace('_', '-')}", str(v),
                                *(["--actor-loss", loss] if loss else [])], label=key)
        t, q = plan_set(load_policy(os.path.join(out, "params.msgpack")), p, data, 0)
        g = gap_to_exact(data, p, t, q, exact)
        with open(os.path.join(out, "config.json"), encoding="utf-8") as fh:
            recorded = json.load(fh)
        row = {"algo": algo, "lr": lr, name: v, "actor_loss": recorded["train_config"].get("actor_loss", "-"),
               "feasible": g["feasible"], "mean_gap": g["mean_gap"], "seconds": recorded["summary"]["seconds"],
               "validation_set": os.path.basename(valid), "run": key}
        common.write_json(os.path.join(scores_dir, key + ".json"), row, indent=1)
        print(f"{key}: feasible {g['feasible']:6.1%}, mean gap {100 * g['mean_gap']:6.2f} %", flush=True)


def write_table(args, scores_dir: str, stem: str) -> None:
    """``<stem>.json`` and ``.md``: the table of every scored run in ``scores_dir`` of this grid and number of
    updates (however many parts trained them), the best of each algorithm marked and the grid's runs not yet
    scored named."""
    rows, missing = [], []
    for *_, loss, key in grid_runs(args.grid, args.algos, args.updates):
        path = os.path.join(scores_dir, key + ".json")
        if os.path.exists(path):
            with open(path, encoding="utf-8") as fh:
                rows.append(json.load(fh))
        elif loss != "forward-kl":  # the forward-KL runs are extras, not cells of the grid
            missing.append(key)
    if not rows:
        print(f"no scored runs in {scores_dir}: nothing written")
        return
    best = {}
    for algo in args.algos:
        mine = [r for r in rows if r["algo"] == algo]
        if mine:
            best[algo] = min(mine, key=lambda r: (-r["feasible"], r["mean_gap"]))
    command = "python -m experiments tune-baselines" + (f" --grid {args.grid}" if args.grid != "first" else "") \
        + (f" --updates {args.updates}" if args.updates != 150 else "") \
        + (f" --name {args.name}" if args.name != "tuning" else "")
    lines = [f"Validation (256 Helsinki s1 scenarios, seed 555), greedy plans with the guard, after {args.updates} "
             f"updates per run (`{command}`; forward-KL rows: `--actor-loss forward-kl`); the best of each algorithm "
             "(most feasible, then least gap) in bold; wall times with other jobs beside, not comparable.", "",
             "| algo | lr | key hyperparameter | actor loss | feasible | mean gap | wall time |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        name = GRIDS[args.grid][r["algo"]][0]
        mark = "**" if r is best[r["algo"]] else ""
        lines.append(f"| {r['algo']} | {r['lr']:g} | {name} {r[name]:g} | {r.get('actor_loss', '-')} | "
                     f"{r['feasible']:.1%} | {mark}{100 * r['mean_gap']:.2f} %{mark} | {r['seconds']:.0f} s |")
    if missing:
        lines += ["", "Not yet run: " + ", ".join(f"`{m}`" for m in missing) + "."]
    common.write_result(os.path.dirname(stem), os.path.basename(stem), {
        "grid": args.grid, "updates": args.updates, "rows": rows, "best": best, "missing": missing},
        "\n".join(lines), indent=1)


if __name__ == "__main__":
    main()
