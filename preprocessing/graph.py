"""Critical path points and their connectivity graph (docs/model.md section 2, steps 3-4). Built once per map.

* Critical points: contours of the dilated obstacles (``cv2.findContours``, chain code), simplified by
  Douglas-Peucker (``cv2.approxPolyDP``, epsilon 1 px); each convex corner is pushed into free space along its
  bisector, by **two** pixels where that pixel is free (else 1.5, else 1). With one pixel,
  segments that graze a corner at a shallow angle round onto the corner's own obstacle pixels, the graph
  misses such routes, and on the Zug map 5 of 49 random pairs came out longer than an 8-connected grid path
  (up to 62.7 m longer); with two, none of them. Concave corners cannot lie on a shortest path and are dropped.
* Connectivity: two points are connected when every point sampled on the segment between them
  (``n = max(|dx|, |dy|)`` samples, rounded to pixels) is free; every pair of corners is tested. (Pruning to
  bitangent segments was tried and dropped: on rasterised, pushed corners it cut real shortest paths, up to
  47 times longer on the default map.)
* All-pairs shortest paths among the corners (Dijkstra, C code in SciPy) are computed once per map; a scenario
  then joins its units and targets with one min-plus product per endpoint instead of one search per path.
"""
from __future__ import annotations

import dataclasses
import time

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import shortest_path

from .raster import MapRaster

_STRIDE = 8  # coarse pass of the segment test: every 8th sample (a subset of the exact samples)
_BLOCK = 8  # coarse samples per marching step


def round_half_up(x: np.ndarray) -> np.ndarray:
    """Round to the nearest integer, halves upwards (deterministic, unlike banker's rounding)."""
    return np.floor(np.asarray(x) + 0.5).astype(np.int64)


def segment_free(free: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether each segment ``a[e] -> b[e]`` (pixel coordinates ``(col, row)``) is collision-free.

    Exactly the model's rule (docs/model.md section 2): ``n = max(|dx|, |dy|)`` (rounded up), points
    ``a + (b - a) * s / n`` for ``s = 0..n`` rounded to pixels, all of them free. Off-raster points are walls.

    The test marches all segments together in blocks of coarse samples (every ``_STRIDE``-th exact sample) and
    drops a segment at its first blocked sample, then checks the survivors at every sample. Both passes use only
    exact samples, so the result is the exact rule; the coarse pass only saves work on the many blocked ones.

    Args:
        free: ``[H, W]`` bool, True where motion is allowed.
        a, b: ``[E, 2]`` float pixel coordinates.
    Returns:
        ``[E]`` bool.
    """
    a = np.asarray(a, np.float64).reshape(-1, 2)
    b = np.asarray(b, np.float64).reshape(-1, 2)
    h, w = free.shape
    flat = free.ravel()
    d = b - a
    n = np.maximum(np.ceil(np.abs(d).max(axis=1) - 1e-9), 1).astype(np.int64)
    # A segment whose two ends round to pixels of the raster has every sample on the raster (samples are
    # convex combinations of the ends); one with an end off the raster is blocked at that end.
    ends = round_half_up(np.concatenate([a, b], axis=1))
    ok = ((ends[:, 0::2] >= 0) & (ends[:, 0::2] < w) & (ends[:, 1::2] >= 0) & (ends[:, 1::2] < h)).all(axis=1)
    ax, ay, dx, dy, nf = a[:, 0], a[:, 1], d[:, 0], d[:, 1], n.astype(np.float64)

    def blocked_at(idx: np.ndarray, s: np.ndarray) -> np.ndarray:
        """[len(idx), S] sample steps -> [len(idx)] any sample blocked (all samples on the raster)."""
        nn = nf[idx, None]
        t = np.minimum(s, nn) / nn
        col = np.floor(ax[idx, None] + dx[idx, None] * t + 0.5)
        row = np.floor(ay[idx, None] + dy[idx, None] * t + 0.5)
        return ~flat[(row * w + col).astype(np.intp)].all(axis=1)

    # Coarse march.
    active = np.flatnonzero(ok)
    start = 0
    while active.size and start <= n.max():
        s = start + _STRIDE * np.arange(_BLOCK)
        hit = blocked_at(active, np.broadcast_to(s, (active.size, _BLOCK)))
        ok[active[hit]] = False
        active = active[~hit & (n[active] > s[-1])]
        start = s[-1] + _STRIDE
    # Fine pass on the survivors, in chunks bounded in memory, longest first.
    cand = np.flatnonzero(ok)
    cand = cand[np.argsort(-n[cand], kind="stable")]
    i = 0
    while i < cand.size:
        span = int(n[cand[i]]) + 1
        chunk = cand[i:i + max(1, 2_000_000 // span)]
        s = np.broadcast_to(np.arange(span), (chunk.size, span))
        ok[chunk[blocked_at(chunk, s)]] = False
        i += chunk.size
    return ok


@dataclasses.dataclass(frozen=True)
class MapGraph:
    """The corner graph of one map, with all-pairs shortest paths.

    ``nodes [M, 2]`` int pixel ``(col, row)``; ``dist [M, M]`` float64 metres (inf where unreachable); ``pred [M, M]`` int (int16 from the cache),
    ``pred[u, v]`` the
    node before ``v`` on the shortest path from ``u`` (-9999 at ``u`` itself or when unreachable).
    """

    nodes: np.ndarray
    edges: np.ndarray  # [E, 2] int: connected corner pairs (u < v)
    dist: np.ndarray
    pred: np.ndarray
    seconds: dict

    @property
    def num_nodes(self) -> int:
        return len(self.nodes)


def critical_points(motion_free: np.ndarray, epsilon_px: float = 1.0,
                    pushes: tuple[float, ...] = (2.0, 1.5, 1.0)) -> np.ndarray:
    """Convex corners of the dilated obstacles, pushed into free space: ``[M, 2]`` int ``(col, row)``.

    Each corner moves ``pushes[0]`` pixels along its bisector, or the next of ``pushes`` where that pixel is not
    free (see the module docstring for why the default starts at two pixels, not one).
    """
    obstacle = (~motion_free).astype(np.uint8)
    contours, _ = cv2.findContours(obstacle, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
    h, w = motion_free.shape
    nodes = []
    for cnt in contours:
        poly = cv2.approxPolyDP(cnt, epsilon_px, True).reshape(-1, 2).astype(np.float64)
        if len(poly) < 3:
            continue
        prev, nxt = np.roll(poly, 1, axis=0), np.roll(poly, -1, axis=0)
        ep, en = prev - poly, nxt - poly
        up = ep / np.linalg.norm(ep, axis=1, keepdims=True)
        un = en / np.linalg.norm(en, axis=1, keepdims=True)
        bis = up + un  # points into the smaller wedge between the two contour edges
        norm = np.linalg.norm(bis, axis=1)
        keep = norm > 1e-3  # nearly straight: not a corner
        bis = bis[keep] / norm[keep, None]
        v = poly[keep]
        probe = round_half_up(v + 1.5 * bis)
        inside = (probe[:, 0] >= 0) & (probe[:, 0] < w) & (probe[:, 1] >= 0) & (probe[:, 1] < h)
        probe_c = np.clip(probe, 0, [w - 1, h - 1])
        convex = inside & obstacle[probe_c[:, 1], probe_c[:, 0]].astype(bool)  # wedge is obstacle: convex
        for step in pushes:
            p = round_half_up(v - step * bis)
            pc = np.clip(p, 0, [w - 1, h - 1])
            good = convex & motion_free[pc[:, 1], pc[:, 0]] & (p == pc).all(axis=1)
            nodes.append(p[good])
            convex = convex & ~good
    if not nodes:
        return np.zeros((0, 2), np.int64)
    nodes_a = np.concatenate(nodes)
    _, first = np.unique(nodes_a[:, 1] * w + nodes_a[:, 0], return_index=True)
    return nodes_a[np.sort(first)]


def visible_from(free: np.ndarray, nodes: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Indices of the corners connected to an arbitrary free point (a unit or target): ``[V]`` int."""
    if len(nodes) == 0:
        return np.zeros(0, np.int64)
    point = np.asarray(point, np.float64)
    ok = segment_free(free, nodes.astype(np.float64), np.broadcast_to(point, (len(nodes), 2)))
    return np.flatnonzero(ok)


def all_pairs(m: int, edges: np.ndarray, length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All-pairs Dijkstra over an undirected graph: ``dist [M, M]`` float64, ``pred [M, M]`` int32."""
    if m == 0:
        return np.zeros((0, 0)), np.zeros((0, 0), np.int32)
    adj = coo_matrix((length, (edges[:, 0], edges[:, 1])), shape=(m, m)).tocsr()
    dist, pred = shortest_path(adj, method="D", directed=False, return_predecessors=True)
    return dist, pred.astype(np.int32)


def build_graph(raster: MapRaster, epsilon_px: float = 1.0, chunk: int = 400_000) -> MapGraph:
    """Corners, their connectivity and all-pairs shortest paths for one map."""
    t0 = time.perf_counter()
    nodes = critical_points(raster.motion_free, epsilon_px)
    # Keep the corners of the main component only: every unit and target is drawn there.
    nodes = nodes[raster.component[nodes[:, 1], nodes[:, 0]] == raster.main_component]
    t1 = time.perf_counter()
    m = len(nodes)
    iu, ju = np.triu_indices(m, k=1)
    good = np.zeros(iu.size, bool)
    for s in range(0, iu.size, chunk):
        sl = slice(s, s + chunk)
        good[sl] = segment_free(raster.motion_free, nodes[iu[sl]], nodes[ju[sl]])
    edges = np.stack([iu[good], ju[good]], axis=1)
    t2 = time.perf_counter()
    length = np.linalg.norm((nodes[edges[:, 1]] - nodes[edges[:, 0]]).astype(np.float64), axis=1) * raster.grid.res
    dist, pred = all_pairs(m, edges, length)
    t3 = time.perf_counter()
    return MapGraph(nodes=nodes, edges=edges, dist=dist, pred=pred,
                    seconds={"corners": t1 - t0, "connectivity": t2 - t1, "all_pairs": t3 - t2})
