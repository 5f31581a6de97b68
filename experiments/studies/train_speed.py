"""Training throughput of two commits side by side: GSPPO's training program as ``wta bench --what train``
measures it (its default config, s1 bench set, the best of 3 timed chunks of 2 updates after a compiled one),
run from each commit's own tree in a fresh process, the two alternating (A B A B ...) so that this CPU's
wandering speed falls on both alike.

    python -m experiments train-speed --base 3281de4              # the working tree against that commit
    python -m experiments train-speed --base A --head B --rounds 4 --num-envs 1024

Writes ``experiments/results/train_speed.json`` and ``.md``: every run's env steps/s, each side's median and
best, and the ratio of medians with the ratios of the rounds (each round one run of each side).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

from experiments import common

# The measurement, the same text run in either tree (planning's figures left out: not what is compared).
MEASURE = """
import json, sys
from wta_jax import bench
bench.bench_plan = lambda *a, **k: {}
res = bench.bench_train(int(sys.argv[1]), env_counts=(int(sys.argv[2]),))
import wta_jax
print("RESULT", json.dumps({"file": wta_jax.__file__, **res["runs"][0], "matmul_flops": res["matmul_flops"]}))
"""


def export_tree(rev: str, folder: str) -> str:
    """Commit ``rev``'s tracked files under ``folder`` (git archive): the code as it was, nothing of the
    working tree."""
    os.makedirs(folder)
    archive = subprocess.run(["git", "-C", common.ROOT, "archive", rev], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", folder], input=archive, check=True)
    return folder


def describe(rev: str | None) -> str:
    args = ["git", "-C", common.ROOT, "describe", "--always", *([rev] if rev else ["--dirty"])]
    return subprocess.run(args, check=True, capture_output=True, text=True).stdout.strip()


def measure(tree: str, seed: int, num_envs: int) -> dict:
    env = dict(os.environ, PYTHONPATH=tree)
    out = subprocess.run([sys.executable, "-c", MEASURE, str(seed), str(num_envs)], cwd=tree, env=env,
                         capture_output=True, text=True)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")]
    if out.returncode or not lines:
        raise SystemExit(f"the measurement failed in {tree}:\n{out.stderr[-3000:]}")
    rec = json.loads(lines[-1][len("RESULT "):])
    if not rec.pop("file").startswith(tree):
        raise SystemExit(f"the measurement in {tree} imported another wta_jax")
    return rec


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments train-speed", description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="the commit measured against")
    ap.add_argument("--head", default=None, help="the commit measured (default: the working tree)")
    ap.add_argument("--rounds", type=int, default=3, help="runs of each side, alternating")
    ap.add_argument("--num-envs", type=int, default=1024, help="environments stepped in parallel")
    ap.add_argument("--seed", type=int, default=12345, help="seed of the bench set")
    ap.add_argument("--name", default="train_speed", help="results file stem in experiments/results/")
    args = ap.parse_args(argv)
    started = time.perf_counter()
    sides = {"base": describe(args.base), "head": describe(args.head)}
    runs = []
    with tempfile.TemporaryDirectory(prefix="wta-speed-") as tmp:
        trees = {"base": export_tree(args.base, os.path.join(tmp, "base")),
                 "head": export_tree(args.head, os.path.join(tmp, "head")) if args.head else common.ROOT}
        for r in range(args.rounds):
            for side in ("base", "head"):
                t0 = time.perf_counter()
                rec = measure(trees[side], args.seed, args.num_envs)
                runs.append({"round": r, "side": side, "commit": sides[side], **rec})
                print(f"round {r + 1}/{args.rounds} {side} ({sides[side]}): {rec['env_steps_per_second']:,.0f} env "
                      f"steps/s ({time.perf_counter() - t0:.0f} s, ETA "
                      f"{(time.perf_counter() - started) / len(runs) * (2 * args.rounds - len(runs)):.0f} s)",
                      flush=True)
    rate = {s: [x["env_steps_per_second"] for x in runs if x["side"] == s] for s in sides}
    paired = [h / b for b, h in zip(rate["base"], rate["head"])]
    summary = {s: {"median": statistics.median(v), "best": max(v)} for s, v in rate.items()}
    ratio = summary["head"]["median"] / summary["base"]["median"]
    lines = ["| side | commit | env steps/s, each run | median | best |", "| --- | --- | --- | --- | --- |"]
    for s in sides:
        lines.append(f"| {s} | `{sides[s]}` | {', '.join(f'{v:,.0f}' for v in rate[s])} | "
                     f"{summary[s]['median']:,.0f} | {summary[s]['best']:,.0f} |")
    md = (f"# Training throughput, two commits alternating\n\n`{common.command('train-speed', argv)}`: GSPPO's "
          f"default config at {args.num_envs:,} environments, s1 bench set, the best of 3 timed chunks of 2 updates "
          f"per run, each run a fresh process, base and head alternating.\n\n" + "\n".join(lines)
          + f"\n\nHead over base: {ratio:.2f}x (ratio of medians); per round "
          + ", ".join(f"{x:.2f}x" for x in paired) + ".\n")
    common.write_result(common.RESULTS, args.name, {"command": common.command("train-speed", argv), "sides": sides,
                                                    "num_envs": args.num_envs, "runs": runs, "summary": summary,
                                                    "ratio_of_medians": ratio, "ratios_by_round": paired},
                        md, started)
    return 0


if __name__ == "__main__":
    sys.exit(main())
