"""Scenario families (docs/model.md section 6), building one scenario's tensors, and writing sets (section 7).

A :class:`MapContext` holds what depends on the map alone (raster layers, corner graph, all-pairs distances);
it is built once and its graph is cached on disk, keyed by the map's bytes and the constants that shape it.
Scenario ``s`` of a set draws from ``numpy.random.default_rng([seed, s])``, so a set is the same whatever the
number of worker processes, and the same seed gives byte-identical files.

Example:
    >>> ctx = load_map(None, params)                         # doctest: +SKIP
    >>> arrays = generate_set(ctx, "s1", 8, 0, params)       # doctest: +SKIP
    >>> write_set("s1.npz", arrays)                          # doctest: +SKIP
"""
from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import multiprocessing as mp
import os
import sys
import time
import zipfile
import zlib
from typing import Any, Mapping, Sequence

import numpy as np

from .errors import MapError, PlacementError, PrepError, UnreachableError
from .fileio import atomic_write_bytes
from .graph import MapGraph, all_pairs, build_graph, round_half_up
from .maps import is_raster_path, read_footprints, read_raster_image
from .metrics import path_metrics, viewshed
from .paths import scenario_paths
from .progress import Progress
from .raster import MapRaster, raster_from_footprints, raster_from_image

GRAPH_CACHE_VERSION = "graph-v2"  # v2: corners pushed two pixels
# The bundled map travels in the package's data folder (this folder is installed as wta_jax.preprocessing).
DEFAULT_MAP = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data", "maps",
                           "helsinki_kluuvi", "helsinki_kluuvi.shp")

STAGING_RADIUS = 0.15  # of the extent
TARGET_MIN_DIST = 0.40  # of the extent, from the staging centre
TARGET_SEPARATION_M = 30.0
FP_LOW, FP_HIGH = 2.0, 6.0
FORCE_RATIO = 0.7  # z_min * sum(Zs) = FORCE_RATIO * sum(Z_i)


@dataclasses.dataclass(frozen=True)
class Family:
    counts: tuple[int, int, int, int]  # units of type zh, hq, zj, bz
    targets: int
    paths: int

    def unit_types(self, units: int | None = None) -> np.ndarray:
        counts = np.asarray(self.counts)
        if units is not None and units != counts.sum():
            if units < 1:
                raise PrepError(f"--units must be at least 1, got {units}")
            share = counts / counts.sum() * units
            counts = np.floor(share).astype(int)
            for t in np.argsort(-(share - counts), kind="stable")[: units - counts.sum()]:
                counts[t] += 1
        return np.repeat(np.arange(4), counts)


FAMILIES: dict[str, Family] = {
    "s1": Family((1, 1, 3, 2), 4, 20),
    "s2": Family((1, 2, 4, 3), 6, 20),
    "s3": Family((1, 1, 3, 2), 4, 30),
    "s4": Family((2, 4, 8, 6), 10, 20),
    "s5": Family((5, 10, 20, 15), 20, 10),
}


@dataclasses.dataclass(frozen=True)
class MapContext:
    raster: MapRaster
    graph: MapGraph
    main_pixels: np.ndarray  # [Q, 2] int (col, row): the pixels where units and targets may stand
    source: str
    crs: dict
    seconds: dict


# --------------------------------------------------------------------------------------------- the map
def _map_files(path: str) -> list[str]:
    if is_raster_path(path):
        return [path]
    base = os.path.splitext(path)[0] if path.lower().endswith(".shp") else path
    if path.lower().endswith((".geojson", ".json")):
        return [path]
    return [base + s for s in (".shp", ".shx", ".dbf", ".prj") if os.path.exists(base + s)]


def _cache_key(path: str, params: Mapping[str, Any], raster_opts: Mapping[str, Any]) -> str:
    h = hashlib.sha256(GRAPH_CACHE_VERSION.encode())
    for f in _map_files(path):
        with open(f, "rb") as fh:
            h.update(fh.read())
    h.update(json.dumps({"res_m": params["res_m"], "inflate_m": params["inflate_m"], **raster_opts},
                        sort_keys=True).encode())
    return h.hexdigest()[:24]


def default_cache_dir() -> str:
    return os.environ.get("WTA_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "wta-jax"))


def load_map(path: str | None, params: Mapping[str, Any], raster_res: float | None = None,
             block_size: int = 51, offset: float = 10.0, cache_dir: str | None = "default") -> MapContext:
    """Read, rasterise and graph a map (footprints or a raster image). ``path=None`` is the bundled map."""
    path = path or DEFAULT_MAP
    if not os.path.exists(path) and not os.path.exists(path + ".shp"):
        raise MapError(f"map {path} does not exist")
    t0 = time.perf_counter()
    res, inflate = float(params["res_m"]), float(params["inflate_m"])
    name = os.path.splitext(os.path.basename(path))[0]
    raster_opts: dict[str, Any] = {}
    if is_raster_path(path):
        raster_opts = {"raster_res": raster_res or res, "block_size": block_size, "offset": offset}
        raster = raster_from_image(read_raster_image(path), raster_res or res, inflate, name, block_size, offset)
        crs: dict = {"kind": "raster-pixels", "res_m": raster_res or res}
    else:
        fp = read_footprints(path)
        raster = raster_from_footprints(fp, res, inflate)
        crs = fp.crs
    t1 = time.perf_counter()
    graph = None
    cache_file = None
    if cache_dir is not None:
        cache_dir = default_cache_dir() if cache_dir == "default" else cache_dir
        cache_file = os.path.join(cache_dir, f"{name}-{_cache_key(path, params, raster_opts)}.npz")
        if os.path.exists(cache_file):
            try:
                with np.load(cache_file) as z:
                    graph = _graph_from_edges(raster, z["nodes"], z["edges"], _all_pairs_files(cache_file))
            except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error):
                graph = None  # a damaged cache is rebuilt
    if graph is None:
        graph = build_graph(raster)
        if cache_file is not None:
            try:
                os.makedirs(os.path.dirname(cache_file), exist_ok=True)
                buf = io.BytesIO()
                np.savez(buf, nodes=graph.nodes, edges=graph.edges)
                atomic_write_bytes(cache_file, buf.getvalue())
            except OSError:
                pass  # a read-only cache folder only costs time
    if cache_file is not None and "all_pairs" in graph.seconds:  # computed here: kept for the next command
        _save_all_pairs(cache_file, graph)
    t2 = time.perf_counter()
    rows, cols = np.nonzero(raster.component == raster.main_component)
    main = np.stack([cols, rows], axis=1).astype(np.int32)
    return MapContext(raster=raster, graph=graph, main_pixels=main, source=os.path.abspath(path), crs=crs,
                      seconds={"raster": t1 - t0, "graph": t2 - t1, **{f"graph_{k}": v for k, v in
                                                                         graph.seconds.items()}})


def context_from_raster(raster: MapRaster, source: str = "<array>", crs: dict | None = None) -> MapContext:
    """A :class:`MapContext` for an in-memory raster (synthetic maps in tests, rasters built elsewhere)."""
    t0 = time.perf_counter()
    graph = build_graph(raster)
    rows, cols = np.nonzero(raster.component == raster.main_component)
    return MapContext(raster=raster, graph=graph, main_pixels=np.stack([cols, rows], axis=1).astype(np.int32),
                      source=source, crs=crs or {"kind": "raster-pixels"},
                      seconds={"raster": 0.0, "graph": time.perf_counter() - t0})


def _all_pairs_files(cache_file: str) -> tuple[str, str]:
    """The cached all-pairs arrays beside a map's graph cache: ``dist`` float64, ``pred`` int16 or int32."""
    stem = os.path.splitext(cache_file)[0]
    return stem + ".dist.npy", stem + ".pred.npy"


def _save_all_pairs(cache_file: str, graph: MapGraph) -> None:
    """Keep a map's all-pairs shortest paths beside its graph cache (exact float64 distances: the sets drawn
    from the cache are byte for byte those drawn from a fresh computation), predecessors as int16 where the
    corners fit. About ``10 M^2`` bytes: 28 MB for 1,682 corners, 161 MB for 4,011."""
    m = len(graph.nodes)
    pred = graph.pred.astype(np.int16) if m < 2 ** 15 else graph.pred
    for path, array in zip(_all_pairs_files(cache_file), (graph.dist, pred)):
        try:
            buf = io.BytesIO()
            np.save(buf, np.ascontiguousarray(array), allow_pickle=False)
            atomic_write_bytes(path, buf.getvalue())
        except OSError:
            return  # a full or read-only cache folder only costs time


def _graph_from_edges(raster: MapRaster, nodes: np.ndarray, edges: np.ndarray,
                      all_pairs_files: tuple[str, str] | None = None) -> MapGraph:
    """The graph from its cached corners and edges; its all-pairs shortest paths from their cache files where
    these fit (else computed, and ``seconds["all_pairs"]`` says so)."""
    t0 = time.perf_counter()
    m = len(nodes)
    if all_pairs_files is not None and all(os.path.exists(f) for f in all_pairs_files):
        try:
            dist = np.load(all_pairs_files[0], mmap_mode="r", allow_pickle=False)
            pred = np.load(all_pairs_files[1], mmap_mode="r", allow_pickle=False)
            if dist.shape == (m, m) and pred.shape == (m, m) and dist.dtype == np.float64 and pred.dtype.kind == "i":
                return MapGraph(nodes=nodes, edges=edges, dist=dist, pred=pred,
                                seconds={"cached": 1.0, "all_pairs_loaded": time.perf_counter() - t0})
        except (OSError, ValueError):
            pass  # damaged: computed again and rewritten
    length = np.linalg.norm((nodes[edges[:, 1]] - nodes[edges[:, 0]]).astype(np.float64), axis=1) * raster.grid.res
    dist, pred = all_pairs(m, edges, length)
    return MapGraph(nodes=nodes, edges=edges, dist=dist, pred=pred,
                    seconds={"cached": 1.0, "all_pairs": time.perf_counter() - t0})


# --------------------------------------------------------------------------------------------- one scenario
def check_placement(ctx: MapContext, pos_m: np.ndarray, what: str, names: Sequence[str] | None = None
                    ) -> np.ndarray:
    """Positions (metres) -> pixel positions; a :class:`PlacementError` naming the first bad one (as
    ``names[i]`` where given, else ``"{what} {i}"``)."""
    r = ctx.raster
    px = round_half_up(r.grid.to_px(np.asarray(pos_m, np.float64).reshape(-1, 2)))
    h, w = r.image.shape
    for i, (c, row) in enumerate(px):
        x, y = np.asarray(pos_m, np.float64).reshape(-1, 2)[i]
        where = f"{names[i] if names is not None else f'{what} {i}'} at ({x:.1f}, {y:.1f})"
        if not (0 <= c < w and 0 <= row < h):
            raise PlacementError(f"{where} lies outside the map")
        if r.image[row, c] == 0:
            raise PlacementError(f"{where} lies inside a building")
        if not r.motion_free[row, c]:
            raise PlacementError(f"{where} lies within inflate_m of a building (or the map edge): no vehicle "
                                 f"fits there")
    return px


def build_scenario(ctx: MapContext, unit_type: np.ndarray, unit_pos: np.ndarray, target_pos: np.ndarray,
                   target_fp: np.ndarray, day: int, num_paths: int, params: Mapping[str, Any],
                   unit_names: Sequence[str] | None = None, target_names: Sequence[str] | None = None,
                   allow_unreachable: bool = False) -> dict[str, Any]:
    """Paths and base metrics of one scenario. Positions in metres (snapped to pixel centres).

    Returns a dict of the section-7 arrays of one scenario (no leading ``S`` axis), with ``path_xy`` as a
    nested list ``[N][K]`` of lists of ``[P, 2]`` metre arrays. ``unit_names`` / ``target_names`` name the
    entries in errors. ``allow_unreachable``: a pair with no path has none (``path_valid`` false) -- the unit
    cannot go there -- but a target that no unit reaches is still an error.

    Raises:
        PlacementError: a unit or target off the map, in a building, or too close to one to move.
        UnreachableError: a pair with no path (a target no unit reaches, with ``allow_unreachable``), named.
    """
    unit_type = np.asarray(unit_type, np.int64)
    target_fp = np.asarray(target_fp, np.float64)
    if unit_type.ndim != 1 or np.any((unit_type < 0) | (unit_type > 3)):
        raise PrepError(f"unit types must be a list of 0..3, got {unit_type.tolist()}")
    if target_fp.ndim != 1 or len(target_fp) != len(np.asarray(target_pos).reshape(-1, 2)) or np.any(target_fp <= 0):
        raise PrepError("target firepowers must be positive, one per target")
    upx = check_placement(ctx, unit_pos, "unit", unit_names)
    tpx = check_placement(ctx, target_pos, "target", target_names)
    if len(upx) != len(unit_type):
        raise PrepError(f"{len(upx)} unit positions for {len(unit_type)} unit types")
    res = ctx.raster.grid.res
    pairs = scenario_paths(ctx.graph, ctx.raster.motion_free, res, upx, tpx, num_paths, float(params["alt_tol_m"]),
                           allow_unreachable=allow_unreachable)
    n, k = len(upx), len(tpx)
    for j in range(k):
        if not any(pairs[i][j].vertices for i in range(n)):
            name = target_names[j] if target_names is not None else f"target {j}"
            raise UnreachableError(f"{name} is unreachable from every unit: no collision-free path joins it to "
                                   f"any of them on this map")
    flat = [pp.vertices[l] for i in range(n) for j in range(k) for pp in [pairs[i][j]] for l in range(len(pp.vertices))]
    radius = int(np.ceil(float(params["los_range_m"]) / res))
    sheds = [viewshed(ctx.raster.buildings, p, radius) for p in tpx]
    met = path_metrics(flat, ctx.raster.clearance_m, sheds, target_fp, res, float(params["los_range_m"]),
                       float(params["w_ref_m"]))
    out = {name: np.zeros((n, k, num_paths)) for name in ("dis", "cong", "exposed", "danger")}
    valid = np.zeros((n, k, num_paths), bool)
    q = 0
    for i in range(n):
        for j in range(k):
            verts = pairs[i][j].vertices
            for l in range(len(verts)):
                for name in out:
                    out[name][i, j, l] = met[name][q]
                q += 1
            valid[i, j, :len(verts)] = True
    # Pixels to metres for all paths at once, then back into the [N][K] lists (``flat``'s order).
    it = iter(np.split(ctx.raster.grid.to_m(np.concatenate(flat)), np.cumsum([len(v) for v in flat])[:-1]))
    path_xy = [[[next(it) for _ in pairs[i][j].vertices] for j in range(k)] for i in range(n)]
    return {"unit_type": unit_type, "unit_pos": ctx.raster.grid.to_m(upx), "target_pos": ctx.raster.grid.to_m(tpx),
            "target_fp": target_fp, "day": int(day), "path_valid": valid, **out, "path_xy": path_xy}


# --------------------------------------------------------------------------------------------- drawing
def greedy_cover(unit_fp: np.ndarray, target_fp: np.ndarray, z_min: float, z_max: float) -> bool:
    """docs/model.md section 6's check: largest units first, each to the target with the largest remaining need."""
    need = z_min * target_fp
    raw = np.zeros_like(target_fp)
    for z in np.sort(unit_fp)[::-1]:
        gap = need - raw
        j = int(np.argmax(gap))
        if gap[j] <= 0:
            break
        if raw[j] + z <= z_max * target_fp[j] + 1e-9:
            raw[j] += z
    return bool(np.all(raw >= need - 1e-9) and np.all(raw <= z_max * target_fp + 1e-9))


def draw_firepower(rng: np.random.Generator, unit_type: np.ndarray, k: int, params: Mapping[str, Any]) -> np.ndarray:
    z_i = np.asarray(params["atk"], np.float64)[unit_type]
    z_min, z_max = float(params["z_min"]), float(params["z_max"])
    for _ in range(1000):
        zs = rng.uniform(FP_LOW, FP_HIGH, size=k)
        zs *= FORCE_RATIO * z_i.sum() / (z_min * zs.sum())
        if greedy_cover(z_i, zs, z_min, z_max):
            return zs
    raise PrepError(f"no firepower draw for {k} targets can be covered by units of types {unit_type.tolist()}")


def _sample_where(rng: np.random.Generator, main: np.ndarray, accept, count: int, tries: int = 16,
                  batch: int = 4096) -> np.ndarray:
    """Up to ``count`` distinct rows of ``main`` drawn uniformly among those where ``accept(rows)`` holds.

    Rejection sampling in batches (instead of testing every pixel of the map): the accepted rows, in the
    order drawn, without repeats. Fewer than ``count`` come back when ``tries`` batches found no more.
    """
    got: list[int] = []
    seen: set[int] = set()
    for _ in range(tries):
        idx = rng.integers(len(main), size=batch)
        for q in idx[accept(main[idx])]:
            if int(q) not in seen:
                seen.add(int(q))
                got.append(int(q))
                if len(got) == count:
                    return np.asarray(got, np.int64)
    return np.asarray(got, np.int64)


def draw_positions(rng: np.random.Generator, ctx: MapContext, n: int, k: int
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Units in a staging disc, targets far from it and apart (docs/model.md section 6).

    The staging centre is a uniform pixel of the main free component; the units are distinct uniform pixels of
    it within the disc; the targets uniform pixels of it at least ``TARGET_MIN_DIST`` of the extent away, each
    ``TARGET_SEPARATION_M`` from the others (rejection sampling throughout).

    Returns pixel ``(col, row)`` positions of the units ``[N, 2]``, the targets ``[K, 2]`` and the staging
    centre ``[2]``.
    """
    res = ctx.raster.grid.res
    ext_px = ctx.raster.extent_m / res
    main = ctx.main_pixels
    sep2 = (TARGET_SEPARATION_M / res) ** 2
    disc2, far2 = (STAGING_RADIUS * ext_px) ** 2, (TARGET_MIN_DIST * ext_px) ** 2
    for _ in range(200):
        centre = main[rng.integers(len(main))].astype(np.int64)

        def dist2(p: np.ndarray) -> np.ndarray:
            return ((p.astype(np.float64) - centre) ** 2).sum(axis=-1)

        in_disc = _sample_where(rng, main, lambda p: dist2(p) <= disc2, n)
        if in_disc.size < n:
            continue
        units = main[in_disc].astype(np.int64)
        chosen: list[np.ndarray] = []
        for q in _sample_where(rng, main, lambda p: dist2(p) >= far2, 50 * k):
            p = main[q].astype(np.int64)
            if all(((p - c) ** 2).sum() >= sep2 for c in chosen):
                chosen.append(p)
                if len(chosen) == k:
                    return units, np.stack(chosen), centre
    raise PrepError(f"map {ctx.raster.name!r} has no room for {n} units in a staging disc and {k} targets "
                    f"{TARGET_SEPARATION_M:.0f} m apart at {TARGET_MIN_DIST:.0%} of the extent")


def random_scenario(ctx: MapContext, rng: np.random.Generator, unit_type: np.ndarray, k: int, num_paths: int,
                    params: Mapping[str, Any], day: int | None = None) -> dict[str, Any]:
    for _ in range(50):
        upx, tpx, centre = draw_positions(rng, ctx, len(unit_type), k)
        fp = draw_firepower(rng, unit_type, k, params)
        d = int(rng.integers(2)) if day is None else int(day)
        try:
            scen = build_scenario(ctx, unit_type, ctx.raster.grid.to_m(upx), ctx.raster.grid.to_m(tpx), fp, d,
                                  num_paths, params)
            scen["staging_center"] = ctx.raster.grid.to_m(centre)
            return scen
        except UnreachableError:
            continue  # a pair the corner graph cannot join: draw again
    raise PrepError("50 draws in a row had an unreachable pair; the map's free space is too fragmented")


# --------------------------------------------------------------------------------------------- sets
_WORKER: dict[str, Any] = {}


def _one(index: int) -> dict[str, Any]:
    w = _WORKER
    rng = np.random.default_rng([w["seed"], index])
    return random_scenario(w["ctx"], rng, w["unit_type"], w["k"], w["num_paths"], w["params"], w["day"])


def stack_scenarios(scens: Sequence[dict[str, Any]], num_paths: int) -> dict[str, np.ndarray]:
    """Stack scenarios of equal sizes into section-7 arrays (``path_xy`` padded with NaN to the longest)."""
    if not scens:
        raise PrepError("a scenario set needs at least one scenario")
    n, k = len(scens[0]["unit_type"]), len(scens[0]["target_fp"])
    pmax = max(len(v) for s in scens for row in s["path_xy"] for cell in row for v in cell)
    xy = np.full((len(scens), n, k, num_paths, pmax, 2), np.nan)
    for si, s in enumerate(scens):
        for i in range(n):
            for j in range(k):
                for l, v in enumerate(s["path_xy"][i][j]):
                    xy[si, i, j, l, :len(v)] = v
    out = {key: np.stack([np.asarray(s[key]) for s in scens]) for key in
           ("unit_type", "unit_pos", "target_pos", "target_fp", "day", "path_valid", "dis", "cong", "exposed",
            "danger")}
    if all("staging_center" in s for s in scens):
        out["staging_center"] = np.stack([s["staging_center"] for s in scens])
    out["unit_type"] = out["unit_type"].astype(np.int32)
    out["day"] = out["day"].astype(np.int32)
    out["path_xy"] = xy
    return out


def jax_started() -> bool:
    """Whether this process runs JAX's runtime (its backends, and their threads, started). Importing JAX alone
    starts no thread, so a process that only imported it can still fork workers."""
    jax = sys.modules.get("jax")
    if jax is None:
        return False
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge.backends_are_initialized())
    except (ImportError, AttributeError):  # another JAX's internals: assume it started
        return True


def generate_set(ctx: MapContext, family: str, count: int, seed: int, params: Mapping[str, Any],
                 units: int | None = None, targets: int | None = None, paths: int | None = None,
                 day: int | None = None, workers: int = 1, progress: bool = True) -> dict[str, np.ndarray]:
    """``count`` scenarios of a family on one map, as section-7 arrays plus provenance keys."""
    if family not in FAMILIES:
        raise PrepError(f"unknown family {family!r}; choose one of {sorted(FAMILIES)}")
    if count < 1:
        raise PrepError(f"--count must be at least 1, got {count}")
    fam = FAMILIES[family]
    unit_type = fam.unit_types(units)
    k = targets if targets is not None else fam.targets
    num_paths = paths if paths is not None else fam.paths
    if k < 1 or num_paths < 1:
        raise PrepError(f"--targets and --paths must be at least 1, got {k} and {num_paths}")
    _WORKER.update(ctx=ctx, seed=int(seed), unit_type=unit_type, k=k, num_paths=num_paths, params=dict(params),
                   day=day)
    bar = Progress(count, f"prep {family} on {ctx.raster.name}", unit="scen",
                   stream=sys.stderr if progress else None)
    scens: list[dict[str, Any]] = []
    if workers > 1 and jax_started():
        # Forking a process whose JAX runtime has started threads can deadlock: stay in this process.
        print("prep: JAX's runtime has started in this process; drawing scenarios in one process", file=sys.stderr)
        workers = 1
    if workers > 1 and count > 1 and "fork" in mp.get_all_start_methods():
        with mp.get_context("fork").Pool(workers) as pool:
            for s in pool.imap(_one, range(count), chunksize=max(1, min(16, count // (4 * workers)))):
                scens.append(s)
                bar.update()
    else:
        for i in range(count):
            scens.append(_one(i))
            bar.update()
    out = stack_scenarios(scens, num_paths)
    out.update(provenance(ctx, params, family=family, seed=seed))
    return out


def provenance(ctx: MapContext, params: Mapping[str, Any], **extra: Any) -> dict[str, np.ndarray]:
    """The keys beside the section-7 arrays: constants, map raster and origin, projection, versions."""
    import cv2
    import scipy

    p = dict(params)
    p["projection"] = ctx.crs
    g = ctx.raster.grid
    versions = {"numpy": np.__version__, "scipy": scipy.__version__, "opencv": cv2.__version__,
                "python": sys.version.split()[0], "graph_cache": GRAPH_CACHE_VERSION}
    return {
        "params_json": np.array(json.dumps(p, sort_keys=True)),
        "map_name": np.array(ctx.raster.name),
        "map_source": np.array(os.path.basename(ctx.source)),
        "map_image": ctx.raster.image,
        "map_origin": np.array([g.origin_x, g.origin_y]),
        "map_res": np.array(g.res),
        "meta_json": np.array(json.dumps({**extra, "versions": versions}, sort_keys=True)),
    }


def write_set(path: str, arrays: Mapping[str, np.ndarray]) -> None:
    """Write a scenario set as one compressed ``.npz``: to a temporary file beside it, then renamed.

    Deterministic bytes: same arrays, same file (zip entries carry a fixed timestamp).
    """
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise PrepError(f"cannot write {path}: folder {folder} does not exist")
    buf = io.BytesIO()
    _savez_deterministic(buf, arrays)
    atomic_write_bytes(path, buf.getvalue())


def _savez_deterministic(fh, arrays: Mapping[str, np.ndarray]) -> None:
    import zipfile

    from numpy.lib import format as npformat

    with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for key in sorted(arrays):
            info = zipfile.ZipInfo(key + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            data = io.BytesIO()
            npformat.write_array(data, np.asanyarray(arrays[key]), allow_pickle=False)
            zf.writestr(info, data.getvalue())
