"""Benchmarks that print their figures (``wta bench prep|model|train``). Timings belong here, never in tests."""
from __future__ import annotations

import resource
import time

import numpy as np


def peak_rss_mib() -> float:
    """Peak resident memory of this process (and of finished children), MiB."""
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return max(own, kids) / 1024.0


def bench_prep(map_path: str | None, count: int, seed: int, families=("s1", "s2", "s5")) -> dict:
    """One-time map cost, then per-scenario milliseconds (mean, p95) for each family, single process."""
    from preprocessing.scenarios import FAMILIES, load_map, random_scenario
    from wta_jax.params import Params

    params = Params().to_dict()
    t0 = time.perf_counter()
    ctx = load_map(map_path, params, cache_dir=None)  # no cache: the true one-time cost
    map_s = time.perf_counter() - t0
    out = {"map": ctx.raster.name, "raster_px": list(ctx.raster.image.shape), "corners": ctx.graph.num_nodes,
           "edges": int(len(ctx.graph.edges)), "map_seconds": round(map_s, 3),
           **{k: round(v, 3) for k, v in ctx.seconds.items()}, "families": {}}
    print(f"map {ctx.raster.name}: raster {ctx.raster.image.shape[1]}x{ctx.raster.image.shape[0]} px in "
          f"{ctx.seconds['raster']:.2f} s; graph {ctx.graph.num_nodes} corners, {len(ctx.graph.edges)} edges in "
          f"{ctx.seconds['graph']:.2f} s (corners {ctx.seconds['graph_corners']:.2f}, connectivity "
          f"{ctx.seconds['graph_connectivity']:.2f}, all-pairs {ctx.seconds['graph_all_pairs']:.2f})")
    for fam in families:
        f = FAMILIES[fam]
        times = []
        for s in range(count):
            rng = np.random.default_rng([seed, s])
            t = time.perf_counter()
            random_scenario(ctx, rng, f.unit_types(), f.targets, f.paths, params)
            times.append(1000 * (time.perf_counter() - t))
        times = np.asarray(times)
        out["families"][fam] = {"mean_ms": round(float(times.mean()), 1),
                                "p95_ms": round(float(np.percentile(times, 95)), 1), "count": count}
        print(f"{fam}: {count} scenarios, mean {times.mean():.1f} ms, p95 {np.percentile(times, 95):.1f} ms per "
              f"scenario (one process)")
    out["peak_rss_mib"] = round(peak_rss_mib(), 1)
    print(f"peak memory {out['peak_rss_mib']:.0f} MiB")
    return out
