"""Where one GSPPO update spends its time: a ``jax.profiler`` trace of one update on the s1 bench set, every
operation's time attributed to the part of the program it came from (XLA's operation metadata names the JAX
function that emitted it).

    python -m experiments train-profile                       # 1,024 environments, slices by device
    python -m experiments train-profile --num-envs 512 --micro-batch 0
    python -m experiments train-profile --commit 3281de4 --name train_profile_3281de4   # another commit's code

Prints and writes ``experiments/results/train_profile.json`` and ``.md``: milliseconds per part, the operations
counted, and the longest operations. Operations of two threads overlap, so the parts add up to more than the
update's wall time, which is printed beside them.
"""
from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import os
import re
import subprocess
import sys
import tempfile
import time

from experiments import common

def part_of(op_name: str) -> str:
    """The part of the update an operation belongs to, from its op_name: the loops it sits in (rollout and GAE
    one deep; epochs, minibatches and slices deeper) and the function that emitted it."""
    if not op_name:
        return "operations XLA left unnamed"
    depth = op_name.count("while/body")
    if "jvp(" in op_name:
        if re.search(r"jvp\(\)\)?/while", op_name):
            return "gradient: GRU, forward and backward"
        side = "backward" if "transpose(jvp(" in op_name else "forward"
        for layer in ("embed", "head"):
            if f"ActorCritic.{layer}" in op_name:
                return f"gradient: {'embeddings' if layer == 'embed' else 'heads'}, {side}"
        return f"gradient: loss terms, {side}"
    if "ActorCritic" in op_name:
        return "rollout: network" if depth else "outside the loops: sequences' layout, NPE, diagnostics"
    if depth >= 2:
        return "minibatches: gather, optimizer, sums"
    if depth == 1:
        if re.search(r"_take|permutation|/transpose$", op_name):
            return "epochs: shuffling the stored sequences"
        return "rollout: environment, sampling, storing; GAE"
    return "outside the loops: sequences' layout, NPE, diagnostics"


def without(args, *flags: str) -> list[str]:
    """``args`` less each of ``flags`` and the value after it."""
    out = list(args)
    for flag in flags:
        if flag in out:
            i = out.index(flag)
            del out[i:i + 2]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments train-profile", description=__doc__.splitlines()[0])
    ap.add_argument("--num-envs", type=int, default=1024, help="environments stepped in parallel")
    ap.add_argument("--micro-batch", type=int, default=None, help="sequences per gradient slice (default: by "
                                                                  "device; 0: one pass)")
    ap.add_argument("--seed", type=int, default=12345, help="seed of the bench set")
    ap.add_argument("--commit", default=None, help="profile this commit's code (its tracked files exported to a "
                                                   "temporary folder, this script run there)")
    ap.add_argument("--name", default="train_profile", help="results file stem in experiments/results/")
    ap.add_argument("--results", default=common.RESULTS, help=argparse.SUPPRESS)
    ap.add_argument("--code", default="the working tree", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    started = time.perf_counter()
    if args.commit:
        from experiments.studies.train_speed import export_tree

        rest = without(argv if argv is not None else sys.argv[1:], "--commit")
        with tempfile.TemporaryDirectory(prefix="wta-profile-") as tmp:
            tree = export_tree(args.commit, os.path.join(tmp, "tree"))
            env = dict(os.environ, PYTHONPATH=tree)
            return subprocess.run([sys.executable, os.path.abspath(__file__), *rest, "--results",
                                   os.path.abspath(args.results), "--code", f"commit {args.commit}"],
                                  cwd=tree, env=env).returncode
    from wta_jax.bench import _bench_env_data

    p, data = _bench_env_data(args.seed)
    import jax

    from wta_jax.agents.gsppo import GsppoConfig, make_parts

    try:
        from wta_jax.agents.microbatch import per_slice
    except ImportError:  # code from before the slicing: one pass
        def per_slice(_):
            return 0
    slicing = {} if args.micro_batch is None else {"micro_batch": args.micro_batch}
    cfg = GsppoConfig(num_envs=args.num_envs, updates=2, **slicing)
    init, update = make_parts(cfg, p)
    runner = jax.jit(init)(jax.random.PRNGKey(0), data)
    step = jax.jit(update)
    runner, m = step(runner, data)  # compiled
    jax.block_until_ready(m)
    times = []
    for _ in range(3):  # warm, untraced: the update's own time (tracing slows it several times over)
        t0 = time.perf_counter()
        runner, m = step(runner, data)
        jax.block_until_ready(m)
        times.append(time.perf_counter() - t0)
    wall = min(times)
    hlo = step.lower(runner, data).compile().as_text()
    meta = {}
    for line in hlo.splitlines():
        found = re.match(r"\s*(?:ROOT )?%(\S+) = (.*)", line)
        if found and found.group(1) not in meta:
            body = found.group(2)
            op = re.search(r'op_name="([^"]*)"', body)
            meta[found.group(1)] = (op.group(1) if op else "", re.search(r"\swhile\(", body) is not None)
    with tempfile.TemporaryDirectory(prefix="wta-trace-") as tmp:
        jax.profiler.start_trace(tmp, create_perfetto_trace=True)
        runner, m = step(runner, data)
        jax.block_until_ready(m)
        jax.profiler.stop_trace()
        trace = json.load(gzip.open(glob.glob(os.path.join(tmp, "**", "*.trace.json.gz"), recursive=True)[0]))
    per_part, count, per_op = collections.Counter(), collections.Counter(), collections.Counter()
    for ev in trace["traceEvents"]:
        name = ev.get("name")
        if ev.get("ph") != "X" or name not in meta or meta[name][1]:  # loops hold their bodies' operations
            continue
        part = part_of(meta[name][0])
        per_part[part] += ev["dur"] / 1e3
        count[part] += 1
        per_op[(name, meta[name][0][-90:])] += ev["dur"] / 1e3
    total = sum(per_part.values())
    rows = [{"part": k, "ms": v, "share": v / total, "operations": count[k]} for k, v in per_part.most_common()]
    top = [{"operation": k[0], "op_name": k[1], "ms": v} for k, v in per_op.most_common(15)]
    per = per_slice(getattr(cfg, "micro_batch", 0))
    slices = f"slices of {per} sequences" if per else "one pass"
    shown = without(argv if argv is not None else sys.argv[1:], "--results", "--code")  # the child's own
    if args.code != "the working tree":
        shown = ["--commit", args.code.split()[-1], *shown]
    command = common.command("train-profile", shown)
    lines = [f"# Where one GSPPO update spends its time\n\n`{command}`: the code of {args.code}, "
             f"{args.num_envs:,} environments, each minibatch's gradient "
             f"in {slices}; an update takes "
             f"{wall * 1e3:,.0f} ms untraced (the best of 3); in the traced one its operations took {total:,.0f} "
             f"ms on two threads (each operation's time includes the tracer's cost, which weighs most on the "
             f"smallest).\n",
             "| part | ms | share | operations |", "| --- | --- | --- | --- |"]
    lines += [f"| {r['part']} | {r['ms']:,.0f} | {100 * r['share']:.1f} % | {r['operations']:,} |" for r in rows]
    lines += ["", "The longest operations:", "", "| ms | operation | from |", "| --- | --- | --- |"]
    lines += [f"| {t['ms']:,.1f} | `{t['operation']}` | `{t['op_name']}` |" for t in top]
    common.write_result(args.results, args.name, {"command": command, "code": args.code,
                                                    "num_envs": args.num_envs, "micro_batch": per,
                                                    "wall_ms": wall * 1e3, "parts": rows, "longest": top},
                        "\n".join(lines), started)
    return 0


if __name__ == "__main__":
    sys.exit(main())
