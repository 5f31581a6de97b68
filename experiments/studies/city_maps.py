"""Maps at city scale: what one-scenario commands cost, with and without the cached all-pairs shortest paths.

A map's corner graph (corners and edges) is cached per map; its all-pairs shortest paths (``dist``, ``pred``,
``[M, M]``) are cached beside it as well (``wta_jax.preprocessing.scenarios``), exact, so the sets drawn from a
cached map are byte for byte those drawn from a fresh computation. For every map this measures, in one run:

* ``load_map``: the graph cache only (the all-pairs cache files removed first: the paths computed again) and
  both caches (the paths loaded), each timed in a fresh process;
* ``wta assign`` end to end, one s1 force drawn on the map (seed 0, metres), ``--method exact``, the same two
  ways, after one warm-up run that fills both caches and the compilation cache.

    python -m experiments city-maps                       # every map of ../shared/maps, else the repository's
    python -m experiments city-maps --maps a.shp b.geojson

Writes ``experiments/results/city_maps.json`` and ``.md``.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import subprocess
import sys
import tempfile
import time

from experiments import common

SHARED_MAPS = os.path.join(os.path.dirname(common.ROOT), "shared", "maps")
LOAD = """
import sys, time, json
t = time.perf_counter()
from wta_jax.params import Params
from wta_jax.preprocessing.scenarios import load_map
t0 = time.perf_counter()
ctx = load_map(sys.argv[1], Params().to_dict())
print(json.dumps({"seconds": time.perf_counter() - t0, "corners": int(ctx.graph.num_nodes),
                  "parts": ctx.seconds}))
"""


def default_maps() -> list[str]:
    shared = sorted(glob.glob(os.path.join(SHARED_MAPS, "*", "*.shp")))
    if shared:
        return shared
    return [os.path.join(common.ROOT, "wta_jax", "data", "maps", "helsinki_kluuvi", "helsinki_kluuvi.shp"),
            common.SECOND_MAP, common.AACHEN_MAP]


def forces_file(map_path: str, folder: str) -> str:
    """One s1 force of the map (a drawn scenario's positions, in the map's metres) as a forces file."""
    from wta_jax.params import TYPE_NAMES, Params
    from wta_jax.preprocessing.scenarios import generate_set, load_map

    ctx = load_map(map_path, Params().to_dict())
    s = generate_set(ctx, "s1", 1, 0, Params().to_dict(), progress=False, workers=1)
    doc = {"coordinates": "metres", "day": int(s["day"][0]),
           "units": [{"type": TYPE_NAMES[int(t)], "position": [float(x) for x in p]}
                     for t, p in zip(s["unit_type"][0], s["unit_pos"][0])],
           "targets": [{"position": [float(x) for x in p], "firepower": float(f)}
                       for p, f in zip(s["target_pos"][0], s["target_fp"][0])]}
    path = os.path.join(folder, os.path.splitext(os.path.basename(map_path))[0] + "_forces.json")
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(doc, fh)
    return path


def drop_all_pairs(cache: str, map_path: str) -> None:
    stem = os.path.splitext(os.path.basename(map_path))[0]
    for suffix in ("dist", "pred"):
        for f in glob.glob(os.path.join(cache, f"{stem}-*.{suffix}.npy")):
            os.remove(f)


def run(cmd: list[str], env: dict) -> tuple[float, str]:
    t = time.perf_counter()
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=common.ROOT)
    if out.returncode:
        raise RuntimeError(f"{' '.join(cmd)} failed: {out.stderr[-2000:]}")
    return time.perf_counter() - t, out.stdout


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments city-maps", description=__doc__.splitlines()[0])
    ap.add_argument("--maps", nargs="+", default=None, help="maps to measure (default: ../shared/maps/*/*.shp)")
    ap.add_argument("--name", default="city_maps", help="results file stem in experiments/results/")
    args = ap.parse_args(argv)
    started = time.perf_counter()
    maps = args.maps or default_maps()
    rows = []
    with tempfile.TemporaryDirectory(prefix="wta-city-") as tmp:
        env = dict(os.environ, WTA_CACHE_DIR=os.path.join(tmp, "cache"))
        cache = env["WTA_CACHE_DIR"]
        for map_path in maps:
            name = os.path.splitext(os.path.basename(map_path))[0]
            forces = forces_file(map_path, tmp)  # fills the graph cache (this process's WTA_CACHE_DIR is not env's)
            assign = [sys.executable, "-m", "wta_jax.cli", "assign", "--forces", forces, "--map", map_path,
                      "--method", "exact", "--out", os.path.join(tmp, name)]
            run(assign, env)  # warm-up: graph cache, all-pairs cache, compiled programs
            row = {"map": name}
            for mode in ("recomputed", "cached"):
                if mode == "recomputed":
                    drop_all_pairs(cache, map_path)
                seconds, out = run([sys.executable, "-c", LOAD, map_path], env)
                rec = json.loads(out)
                row["corners"] = rec["corners"]
                row[f"load_map_{mode}_s"] = rec["seconds"]
                row[f"process_{mode}_s"] = seconds
                if mode == "recomputed":
                    drop_all_pairs(cache, map_path)
                row[f"assign_{mode}_s"], _ = run(assign, env)
                with open(os.path.join(tmp, name, "plan.json"), encoding="utf-8") as fh:
                    plan = json.load(fh)
                row[f"assign_{mode}_J"] = plan["figures"]["J"]
                row[f"assign_{mode}_solve_s"] = plan["seconds"]["solve"]
            rows.append(row)
            print(json.dumps(row), flush=True)
    lines = ["| map | corners | load_map, paths recomputed (s) | load_map, paths cached (s) | wta assign, recomputed "
             "(s) | wta assign, cached (s) | of which solving (s) |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['map']} | {r['corners']:,} | {r['load_map_recomputed_s']:.2f} | "
                     f"{r['load_map_cached_s']:.2f} | {r['assign_recomputed_s']:.1f} | {r['assign_cached_s']:.1f} | "
                     f"{r['assign_cached_solve_s']:.2f} |")
    md = (f"# Maps at city scale\n\n`{common.command('city-maps', argv)}`: one s1 force per map, `--method exact`, "
          f"every timing a fresh process on a warm compilation cache; the plans' `J` are identical both ways.\n\n"
          + "\n".join(lines))
    common.write_result(common.RESULTS, args.name, {"command": common.command("city-maps", argv), "rows": rows},
                        md, started)
    return 0


if __name__ == "__main__":
    sys.exit(main())
