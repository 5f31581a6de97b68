"""The GPU figures in one call (``experiments/gpu_check.sh`` runs it on a machine with one GPU): env steps/s of
every algorithm at 1k, 4k, 16k and 64k environments with the share of the device's matmul rate and the peak
device memory, greedy plans per second, and the wall time of the default ``wta train`` run.

Everything runs inside a time budget (``--seconds``, 7 minutes by default, so that the whole call fits 8): GSPPO's
sizes, the default run (at most 45 % of the budget; unfinished, its last progress line says how far it got),
planning, then the other algorithms; a measurement that would not fit the time
left is not started and is listed as skipped, and one that fails (out of device memory, say) is recorded with
its error, so the call always ends with its files written. Writes ``<out>/gpu_check.json`` and ``.md``.

    bash experiments/gpu_check.sh                        # on the GPU machine (see the script)
    python -m experiments gpu-check --env-counts 64 --algos gsppo --seconds 120 --default-run-args "--updates 2"
                                                          # a smoke run on a CPU
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time

from experiments import common

ORDER = ("gsppo", "ppo", "rainbow", "sac", "crossq", "ppo-ehr", "ppo-npe")


def device_memory() -> dict:
    """The device's memory figures (bytes) where it reports them (GPUs do; a CPU reports none)."""
    import jax

    stats = jax.devices()[0].memory_stats() or {}
    return {k: int(stats[k]) for k in ("peak_bytes_in_use", "bytes_limit") if k in stats}


def measure(algo: str, num_envs: int, p, data, seed: int, rate: float, updates: int = 2, repeats: int = 2) -> dict:
    """One algorithm at one batch size: env steps/s (the best of ``repeats`` timed chunks after a compiled one),
    the network's share of the matmul rate (on-policy algorithms), the device's peak memory so far."""
    from wta_jax.agents.registry import config_class
    from wta_jax.agents.replay import ReplayConfig
    from wta_jax.bench import network_flops_per_env_step, time_training

    cfg = config_class(algo)(algo=algo, num_envs=num_envs, updates=updates)
    if isinstance(cfg, ReplayConfig):
        cfg = dataclasses.replace(cfg, learning_starts=0)  # timed past the warm-up
    runner, first, times = time_training(cfg, p, data, seed, updates, repeats)
    steps = cfg.env_steps_per_update(int(data.scen.unit_type.shape[1])) * updates
    row = {"algo": algo, "num_envs": num_envs, "env_steps_per_second": steps / min(times),
           "first_chunk_seconds": first, "timed_seconds": times, **device_memory()}
    if not isinstance(cfg, ReplayConfig):
        row["matmul_share"] = network_flops_per_env_step(cfg, runner, num_envs) * steps / min(times) / rate
    return row


def default_run(seconds: float, extra: list[str]) -> dict:
    """``wta train`` with its defaults (the bundled map, s1, 1,000 scenarios, 4.3 M env steps) in a child
    process, stopped after ``seconds``: its wall time, or how far it got."""
    out = tempfile.mkdtemp(prefix="wta-default-run-")
    cmd = [sys.executable, "-m", "wta_jax.cli", "train", "--out", out, "--no-calibrate", *extra]
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=max(1.0, seconds))
    except subprocess.TimeoutExpired as exc:
        tail = (exc.stderr or b"")[-400:]
        return {"finished": False, "seconds": time.perf_counter() - t0, "command": shlex.join(cmd[2:]),
                "last_lines": tail.decode() if isinstance(tail, bytes) else tail}
    wall = time.perf_counter() - t0
    row = {"finished": proc.returncode == 0, "seconds": wall, "command": shlex.join(cmd[2:]),
           "last_lines": (proc.stderr + proc.stdout)[-400:]}
    if proc.returncode == 0:
        with open(os.path.join(out, "config.json"), encoding="utf-8") as fh:
            summary = json.load(fh)["summary"]
        row.update({"training_seconds": summary["seconds"], "env_steps": summary["env_steps"],
                    "first_chunk_seconds": summary["first_chunk_seconds"]})
    return row


def markdown(doc: dict) -> str:
    lines = [f"# GPU check: {doc['device']}", "",
             f"`bash experiments/gpu_check.sh` ({doc['seconds']:.0f} s of a {doc['budget_seconds']:.0f} s budget; "
             f"jax {doc['versions']['jax']}); float32 matmul rate {doc['matmul_flops'] / 1e12:.1f} TFLOP/s.", ""]
    d = doc["default_run"]
    if d:
        lines += [f"**Default training run** (`{d['command']}`): " + (
            f"{d['seconds']:.0f} s wall ({d['training_seconds']:.0f} s training, first chunk "
            f"{d['first_chunk_seconds']:.0f} s, {d['env_steps']:,} env steps)" if d["finished"]
            else f"not finished in {d['seconds']:.0f} s"), ""]
    if doc.get("plan"):
        lines += [f"**Greedy planning**: {doc['plan']['plan_scenarios_per_second']:,.0f} s1 scenarios/s without "
                  f"the cover guard, {doc['plan']['plan_shipped_scenarios_per_second']:,.0f} with the shipped "
                  f"policy and the default guard.", ""]
    lines += ["| algorithm | environments | env steps/s | matmul share | peak device memory | first chunk |",
              "| --- | --- | --- | --- | --- | --- |"]
    for r in doc["runs"]:
        if "error" in r or "skipped" in r:
            lines.append(f"| {r['algo']} | {r['num_envs']:,} | {r.get('error') or r['skipped']} | | | |")
            continue
        share = f"{100 * r['matmul_share']:.2f} %" if "matmul_share" in r else "n/a"
        mem = f"{r['peak_bytes_in_use'] / 2**30:.1f} GiB" if "peak_bytes_in_use" in r else "n/a"
        lines.append(f"| {r['algo']} | {r['num_envs']:,} | {r['env_steps_per_second']:,.0f} | {share} | {mem} | "
                     f"{r['first_chunk_seconds']:.1f} s |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=420.0, help="time budget of the whole check")
    ap.add_argument("--env-counts", type=int, nargs="+", default=[1024, 4096, 16384, 65536])
    ap.add_argument("--algos", nargs="+", default=list(ORDER), choices=ORDER)
    ap.add_argument("--default-run-args", default="", help="extra `wta train` options of the default run "
                    "(a smoke run on a CPU shortens it)")
    ap.add_argument("--out", default=common.RESULTS, help="folder of gpu_check.json and .md")
    ap.add_argument("--seed", type=int, default=12345)
    args = ap.parse_args(argv)
    started = time.perf_counter()
    left = lambda: args.seconds - (time.perf_counter() - started)  # noqa: E731

    from wta_jax.bench import _bench_env_data, bench_plan, matmul_rate

    p, data = _bench_env_data(args.seed)  # drawn before JAX starts (forked workers)
    import jax

    from wta_jax.training.driver import versions

    rate = matmul_rate()
    doc = {"device": str(jax.devices()[0]), "matmul_flops": rate, "budget_seconds": args.seconds,
           "versions": versions(), "runs": [], "default_run": None, "plan": None}
    print(f"{doc['device']}: float32 matmul {rate / 1e12:.2f} TFLOP/s", flush=True)
    last: dict[str, float] = {}  # the seconds an algorithm's last size took: the next one needs as long

    def sizes(algo: str) -> None:
        for e in args.env_counts:
            if left() < last.get(algo, 20.0):
                doc["runs"].append({"algo": algo, "num_envs": e, "skipped": f"not started: {left():.0f} s left"})
                continue
            t0 = time.perf_counter()
            try:
                row = measure(algo, e, p, data, args.seed, rate)
            except Exception as exc:  # noqa: BLE001 - out of device memory, mostly: recorded
                row = {"algo": algo, "num_envs": e, "error": f"{type(exc).__name__}: {str(exc)[:160]}"}
            last[algo] = time.perf_counter() - t0
            doc["runs"].append(row)
            print(json.dumps(row), flush=True)

    # GSPPO's sizes, the default run, planning, then the other algorithms, as far as the budget goes.
    sizes(args.algos[0])
    doc["default_run"] = default_run(min(0.45 * args.seconds, left() - 60), shlex.split(args.default_run_args))
    print(f"default run: {doc['default_run']['seconds']:.0f} s, finished {doc['default_run']['finished']}",
          flush=True)
    if left() > 45:
        try:
            doc["plan"] = bench_plan(args.seed, data=data, p=p)
        except Exception as exc:  # noqa: BLE001 - recorded, the check goes on
            print(f"planning: {type(exc).__name__}: {str(exc)[:200]}", flush=True)
    for algo in args.algos[1:]:
        sizes(algo)
    doc["seconds"] = time.perf_counter() - started
    os.makedirs(args.out, exist_ok=True)
    common.write_result(args.out, "gpu_check", doc, markdown(doc), started)
    return doc


if __name__ == "__main__":
    main()
