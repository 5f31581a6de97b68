"""Best of 64: how to spend 64 rollouts per scenario between unit orders (multi-start) and sampled rollouts.

``wta plan --starts S --samples M`` runs ``S`` greedy episodes in ``S`` unit orders (the set's own order and
``S - 1`` random ones) and ``M`` rollouts drawn from the policy at temperature ``T``, each in a random order,
and keeps the best plan: ``S + M`` rollouts in all. The target is a best of 64 within 1 % of the optimum on s2
(multi-start alone: 1.39 % on held-out Helsinki). This script picks the split and the temperature on
the validation sets (Helsinki, seed 555; never the held-out ones), then plans the held-out sets (Helsinki,
seed 999, and Zug, 256 scenarios each) with the winner beside multi-start alone, sampling alone and
sampling at the library's default temperature (``wta_jax.plan.SAMPLE_TEMPERATURE``).

    python -m experiments best-of-64                      # the shipped policy
    python -m experiments best-of-64 --policy checkpoints/default/params.msgpack --name best_of_64_default

Writes ``experiments/results/<name>.json`` and ``.md``.
"""
from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import time

from experiments import common

VALIDATION = {"s1": 256, "s2": 128}  # scenarios of each family's validation set (Helsinki, seed 555)
BUDGET = 64
# (starts, samples, temperature): every split of the 64 rollouts, each sampling one at three temperatures, and
# sampling alone (the best split) at two more
GRID = ([(64, 0, None)] + [(s, BUDGET - s, t) for s in (48, 32, 16) for t in (2.0, 5.0, 10.0)]
        + [(1, BUDGET - 1, t) for t in (1.0, 2.0, 3.0, 5.0, 10.0)])


@functools.lru_cache(maxsize=None)
def loaded(set_path: str):
    """``(params, EnvData, exact solve)`` of a set, solved once per process."""
    return common.load(set_path)


def previous(path: str, policy: str, sha256: str) -> dict:
    """The rows of an earlier run of the same policy (a rerun with a larger grid plans only what is new):
    ``(where, family, starts, samples, temperature) -> row``, ``where`` ``"validation"`` or the map."""
    if not os.path.exists(path):
        return {}
    with open(path, encoding="utf-8") as fh:
        doc = json.load(fh)
    if doc.get("policy") != policy or doc.get("policy_sha256", sha256) != sha256:
        return {}
    rows = {("validation", fam, r["starts"], r["samples"], r["temperature"]): r
            for fam, rs in doc["validation"].items() for r in rs}
    rows.update({(r["map"], r["family"], r["starts"], r["samples"], r["temperature"]): r for r in doc["held_out"]})
    return rows


def label(starts: int, samples: int, temperature) -> str:
    if samples == 0:
        return f"multi-start {starts}"
    if starts == 1:
        return f"greedy + {samples} samples, T = {temperature:g}"
    return f"multi-start {starts} + {samples} samples, T = {temperature:g}"


def run(policy, set_path: str, starts: int, samples: int, temperature, seed: int = 0) -> dict:
    """Plan a set (a first call compiles, a second identical one is timed); figures against the exact optimum."""
    import jax

    from wta_jax.evaluate import gap_to_exact
    from wta_jax.plan import SAMPLE_TEMPERATURE, plan_set

    p, data, exact = loaded(set_path)
    call = lambda: plan_set(policy, p, data, samples, jax.random.PRNGKey(seed), starts=starts,  # noqa: E731
                            temperature=temperature or SAMPLE_TEMPERATURE)
    call()
    t0 = time.perf_counter()
    t, q = call()
    sec = time.perf_counter() - t0
    return {"starts": starts, "samples": samples, "temperature": temperature, "decoding": label(starts, samples,
                                                                                                temperature),
            **{k: float(v) for k, v in gap_to_exact(data, p, t, q, exact).items() if k in ("feasible", "mean_gap")},
            "ms_per_scenario": 1000 * sec / data.num_scenarios}


def markdown(doc: dict) -> str:
    out = [f"Best of {BUDGET} rollouts, split between unit orders and samples (`{doc['command']}`; policy "
           f"`{doc['policy']}`): mean gap to the exact optimum over feasible plans, ms per scenario of a batched "
           "call after compiling (this 2-core CPU, other jobs running).", "",
           "Validation (Helsinki, seed 555):", "", "| family | decoding | feasible | mean gap | ms |",
           "| --- | --- | --- | --- | --- |"]
    for fam, rows in doc["validation"].items():
        for r in rows:
            mark = " **(chosen)**" if r["decoding"] == doc["chosen"][fam] else ""
            out.append(f"| {fam} | {r['decoding']}{mark} | {r['feasible']:.1%} | {100 * r['mean_gap']:.2f} % | "
                       f"{r['ms_per_scenario']:.1f} |")
    out += ["", "Held out (256 scenarios a set):", "", "| family | map | decoding | feasible | mean gap | ms |",
            "| --- | --- | --- | --- | --- | --- |"]
    for r in doc["held_out"]:
        out.append(f"| {r['family']} | {r['map']} | {r['decoding']} | {r['feasible']:.1%} | "
                   f"{100 * r['mean_gap']:.2f} % | {r['ms_per_scenario']:.1f} |")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    from wta_jax.io import file_sha256
    from wta_jax.plan import SAMPLE_TEMPERATURE
    from wta_jax.policy import load_policy

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default=os.path.join(common.ROOT, "wta_jax", "data", "policy", "params.msgpack"))
    ap.add_argument("--families", nargs="+", default=["s1", "s2"], choices=list(VALIDATION))
    ap.add_argument("--count", type=int, default=256)
    ap.add_argument("--name", default="best_of_64")
    args = ap.parse_args(argv)
    policy = load_policy(args.policy)
    stem = os.path.join(common.RESULTS, args.name)
    sha = file_sha256(args.policy)
    done = previous(stem + ".json", common.rel(args.policy), sha)
    doc = {"command": common.command("best-of-64", argv), "policy": common.rel(args.policy), "policy_sha256": sha,
           "validation": {}, "chosen": {}, "held_out": []}
    for fam in args.families:
        valid = common.validation_set(fam, VALIDATION[fam])
        rows = []
        for starts, samples, temp in GRID:
            key = ("validation", fam, starts, samples, temp)
            rows.append(done[key] if key in done else run(policy, valid, starts, samples, temp))
            print(f"validation {fam}: {rows[-1]['decoding']}: feasible {rows[-1]['feasible']:.1%}, gap "
                  f"{100 * rows[-1]['mean_gap']:.2f} %, {rows[-1]['ms_per_scenario']:.1f} ms", flush=True)
        best = min(rows, key=lambda r: (-r["feasible"], r["mean_gap"]))
        doc["validation"][fam], doc["chosen"][fam] = rows, best["decoding"]
        sampling_alone = min((r for r in rows if r["starts"] == 1), key=lambda r: (-r["feasible"], r["mean_gap"]))
        # and the library's default temperature (one for every family: the least sum of validation gaps)
        default = next(r for r in rows if r["starts"] == 1 and r["temperature"] == SAMPLE_TEMPERATURE)
        for where in ("helsinki", "zug"):
            path = common.held_out_set(fam, where, args.count)
            for r in {id(x): x for x in (rows[0], sampling_alone, default, best)}.values():
                key = (where, fam, r["starts"], r["samples"], r["temperature"])
                h = done[key] if key in done else run(policy, path, r["starts"], r["samples"], r["temperature"])
                doc["held_out"].append({**h, "family": fam, "map": where})
                print(f"held out {fam} {where}: {h['decoding']}: feasible {h['feasible']:.1%}, gap "
                      f"{100 * h['mean_gap']:.2f} %, {h['ms_per_scenario']:.1f} ms", flush=True)
    common.write_result(common.RESULTS, args.name, doc, markdown(doc), indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
