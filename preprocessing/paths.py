"""Shortest and distinct alternative paths between units and targets (MODEL.md section 2, steps 4-5).

Algorithm (one scenario):

1. Each unit and target joins the corner graph: the corners it sees (segment test), then one min-plus product
   with the map's all-pairs distances gives its distance to every corner and the first corner on the way
   (equivalent to a shortest-path tree rooted at the endpoint, without a search).
2. For a pair ``(i, j)`` every corner ``v`` names one *via path*: shortest ``i -> v`` then shortest ``v -> j``,
   of length ``d_i(v) + d_j(v)``; the straight segment is one more candidate when ``i`` sees ``j``. The least
   is the shortest path (what A* on this graph returns). Candidates longer than ``max_stretch`` times it are
   dropped; equal lengths are one path; paths that visit a corner twice (a U-turn at the via corner) go, and
   so do via paths that are not shortest from the corner before ``v`` to the corner after it (a detour to a
   corner and back; every locally taut route is still found through its own corners).
3. Candidates are taken in order of length; one is kept when, for every path kept before it, at least
   ``min_distinct`` of its length lies farther than ``alt_tol_m`` from that path, measured on the geometry:
   the kept path's tolerance tube (a polyline ``2 * alt_tol_m + 1`` pixels thick) is drawn on a canvas, and
   the candidate's ``N_DISTINCT_SAMPLES`` equal pieces are tested by their midpoints (so to within a pixel, not
   on shared graph edges). The first ``L`` kept are the pair's paths, sorted by length.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from preprocessing.errors import UnreachableError
import cv2

from preprocessing.graph import MapGraph, round_half_up, segment_free, visible_from

N_DISTINCT_SAMPLES = 64
MAX_CANDIDATES = 400  # via paths examined per pair at most (in order of length)
_BLOCK = 48  # candidates reconstructed at a time


@dataclasses.dataclass(frozen=True)
class EndpointTree:
    """The shortest-path tree of one endpoint over the corners.

    ``dist [M]`` metres; ``first [M]`` the corner the path enters the graph by; ``parent [M]`` the corner before
    each corner on its path (-1: the endpoint itself, or unreachable).
    """

    dist: np.ndarray
    first: np.ndarray
    parent: np.ndarray


def join_endpoint(graph: MapGraph, free: np.ndarray, point_px: np.ndarray, res: float) -> EndpointTree:
    m = graph.num_nodes
    vis = visible_from(free, graph.nodes, point_px)
    if vis.size == 0:
        return EndpointTree(np.full(m, np.inf), np.full(m, -1, np.int64), np.full(m, -1, np.int64))
    w = np.linalg.norm(graph.nodes[vis] - np.asarray(point_px, np.float64), axis=1) * res
    total = w[:, None] + graph.dist[vis]  # [V, M]
    best = np.argmin(total, axis=0)
    v = np.arange(m)
    first = vis[best]
    dist = total[best, v]
    parent = np.where((first == v) | ~np.isfinite(dist), -1, graph.pred[first, v]).astype(np.int64)
    return EndpointTree(dist, first, parent)


def _locally_taut(graph: MapGraph, tree_u: EndpointTree, tree_t: EndpointTree, shortest: float,
                  res: float) -> np.ndarray:
    """``[M]`` bool: the via path through corner ``v`` is a shortest path from the corner before ``v`` to the
    corner after it (to within one pixel). A via path that detours to a corner and back fails this test.
    """
    v = np.arange(graph.num_nodes)
    a, b = tree_u.parent, tree_t.parent  # corner before / after v; -1: the unit / the target itself
    a0, b0 = np.maximum(a, 0), np.maximum(b, 0)
    # Length of the path a -> v -> b, and the shortest a -> b.
    leg_a = np.where(a < 0, tree_u.dist, graph.dist[a0, v])
    leg_b = np.where(b < 0, tree_t.dist, graph.dist[v, b0])
    best = np.where(a < 0, np.where(b < 0, shortest, tree_u.dist[b0]),
                    np.where(b < 0, tree_t.dist[a0], graph.dist[a0, b0]))
    return best >= leg_a + leg_b - res


def _chains(tree: EndpointTree, dst: np.ndarray) -> np.ndarray:
    """Corner sequences ``dst -> ... -> first`` up a tree, ``[C, H]`` int, -1 after the end."""
    out = [dst.copy()]
    cur = dst.copy()
    while len(tree.parent):
        cur = np.where(cur >= 0, tree.parent[np.maximum(cur, 0)], -1)
        if not (cur >= 0).any():
            break
        out.append(cur)
        if len(out) > len(tree.parent) + 1:  # pragma: no cover - guards a corrupt predecessor matrix
            raise RuntimeError("predecessor chain does not end")
    return np.stack(out, axis=1)


def _resample_midpoints(verts: np.ndarray, nvert: np.ndarray, n: int) -> np.ndarray:
    """Midpoints of ``n`` equal-length pieces of each polyline: ``verts [C, H, 2]`` -> ``[C, n, 2]``."""
    c, h = verts.shape[:2]
    seg = np.diff(verts, axis=1)
    seglen = np.linalg.norm(seg, axis=2)
    seglen = np.where(np.arange(h - 1)[None, :] < (nvert[:, None] - 1), seglen, 0.0)
    cum = np.concatenate([np.zeros((c, 1)), np.cumsum(seglen, axis=1)], axis=1)  # [C, H]
    total = cum[:, -1:]
    s = total * (np.arange(n) + 0.5)[None, :] / n  # [C, n]
    # One searchsorted over all rows: row r lives in [r * span, r * span + total_r].
    span = float(total.max(initial=0.0)) + 1.0
    rows = np.arange(c)[:, None]
    flat_cum = (cum[:, :-1] + rows * span).ravel()
    g = np.searchsorted(flat_cum, (s + rows * span).ravel(), side="right") - 1  # flat segment index [C * n]
    k = np.clip(g.reshape(c, n) - rows * (h - 1), 0, h - 2)
    g = (k + rows * (h - 1)).ravel()
    t = np.clip((s.ravel() - flat_cum[g] + (g // (h - 1)) * span) / np.maximum(seglen.ravel()[g], 1e-12), 0.0, 1.0)
    start = verts[:, :-1].reshape(-1, 2)[g]
    return (start + seg.reshape(-1, 2)[g] * t[:, None]).reshape(c, n, 2)


@dataclasses.dataclass(frozen=True)
class PairPaths:
    """The paths of one unit-target pair, sorted by length: lists of ``[P, 2]`` pixel vertex arrays."""

    vertices: list[np.ndarray]
    lengths: np.ndarray  # [len(vertices)] metres


def _via_polylines(graph: MapGraph, tree_u: EndpointTree, tree_t: EndpointTree, via: np.ndarray,
                   unit_px: np.ndarray, target_px: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices of the via paths through corners ``via [C]`` (``-1``: the straight segment).

    Returns ``verts [C, H, 2]`` pixels (padded by repeating the target), ``nvert [C]``, and ``simple [C]``
    (False where the path visits a corner twice).
    """
    c = len(via)
    is_via = via >= 0
    v = np.where(is_via, via, -1)
    head = _chains(tree_u, v)[:, ::-1]  # first_u(v) ... v
    tail = _chains(tree_t, v)[:, 1:]  # after v ... first_t(v)
    seq = np.concatenate([head, tail], axis=1)  # [C, H'] corners, -1 padding inside
    seq[~is_via] = -1
    order = np.argsort(seq < 0, axis=1, kind="stable")  # compact: corners in order, then padding
    seq = np.take_along_axis(seq, order, axis=1)
    ncorner = (seq >= 0).sum(axis=1)
    srt = np.sort(np.where(seq >= 0, seq, -1 - np.arange(seq.shape[1])[None, :]), axis=1)
    simple = ~((srt[:, 1:] == srt[:, :-1]) & (srt[:, 1:] >= 0)).any(axis=1)
    h = seq.shape[1] + 2
    verts = np.empty((c, h, 2))
    verts[:] = target_px
    verts[:, 0] = unit_px
    inside = seq >= 0
    verts[:, 1:-1][inside] = graph.nodes[seq[inside]]
    return verts, ncorner + 2, simple


_CANVASES: list[np.ndarray] = []


def _canvas(i: int, shape: tuple[int, int]) -> np.ndarray:
    """The ``i``-th zeroed uint8 canvas of the map's shape, reused (every drawing on one is erased again)."""
    if _CANVASES and _CANVASES[0].shape != shape:
        _CANVASES.clear()
    while len(_CANVASES) <= i:
        _CANVASES.append(np.zeros(shape, np.uint8))
    return _CANVASES[i]


def pair_paths(graph: MapGraph, shape: tuple[int, int], res: float, unit_px: np.ndarray, target_px: np.ndarray,
               tree_u: EndpointTree, tree_t: EndpointTree, direct: bool, num_paths: int,
               alt_tol_m: float, max_stretch: float = 2.0, min_distinct: float = 0.1) -> PairPaths:
    unit_px = np.asarray(unit_px, np.float64)
    target_px = np.asarray(target_px, np.float64)
    via_len = tree_u.dist + tree_t.dist  # [M]
    direct_len = float(np.linalg.norm(target_px - unit_px) * res) if direct else np.inf
    shortest = min(direct_len, float(via_len.min(initial=np.inf)))
    if not np.isfinite(shortest):
        return PairPaths([], np.zeros(0))
    bound = max_stretch * shortest * (1 + 1e-9) + 1e-9
    cand = np.flatnonzero((via_len <= bound) & _locally_taut(graph, tree_u, tree_t, shortest, res))
    lengths = via_len[cand]
    if direct:
        cand, lengths = np.append(cand, -1), np.append(lengths, direct_len)
    order = np.argsort(lengths, kind="stable")
    cand, lengths = cand[order], lengths[order]
    # Equal lengths (to a micrometre) are the same path reached through another of its corners.
    _, first = np.unique(np.round(lengths, 6), return_index=True)
    first = np.sort(first)[:MAX_CANDIDATES]
    cand, lengths = cand[first], lengths[first]
    # Distinctness, in order of length, block by block: each kept path's tolerance tube is drawn on a canvas
    # of its own, and candidates' sample points are looked up in the tubes of the paths kept before them.
    tube = 2 * int(round(alt_tol_m / res)) + 1
    max_near = int(np.floor(N_DISTINCT_SAMPLES * (1.0 - min_distinct) + 1e-9))
    kept_verts: list[np.ndarray] = []
    kept_len: list[float] = []
    lines: list[list[np.ndarray]] = []
    try:
        for start in range(0, len(cand), _BLOCK):
            blk = slice(start, start + _BLOCK)
            verts, nvert, simple = _via_polylines(graph, tree_u, tree_t, cand[blk], unit_px, target_px)
            samples = round_half_up(_resample_midpoints(verts, nvert, N_DISTINCT_SAMPLES))
            lin = np.clip(samples[..., 1], 0, shape[0] - 1) * shape[1] + np.clip(samples[..., 0], 0, shape[1] - 1)
            ok = simple.copy()
            for q in range(len(lines)):
                ok &= _canvas(q, shape).reshape(-1)[lin].sum(axis=1, dtype=np.int32) <= max_near
            for c in range(len(verts)):
                if not ok[c]:
                    continue
                kept_verts.append(verts[c, :nvert[c]])
                kept_len.append(float(lengths[start + c]))
                if len(kept_verts) == num_paths:
                    return PairPaths(kept_verts, np.asarray(kept_len))
                line = [round_half_up(kept_verts[-1]).astype(np.int32)]
                canvas = _canvas(len(lines), shape)
                cv2.polylines(canvas, line, False, 1, thickness=tube, lineType=cv2.LINE_8)
                lines.append(line)
                rest = np.flatnonzero(ok[c + 1:]) + c + 1
                ok[rest] = canvas.reshape(-1)[lin[rest]].sum(axis=1, dtype=np.int32) <= max_near
        return PairPaths(kept_verts, np.asarray(kept_len))
    finally:
        for q, line in enumerate(lines):
            cv2.polylines(_canvas(q, shape), line, False, 0, thickness=tube, lineType=cv2.LINE_8)


def scenario_paths(graph: MapGraph, free: np.ndarray, res: float, unit_px: np.ndarray, target_px: np.ndarray,
                   num_paths: int, alt_tol_m: float, max_stretch: float = 2.0) -> list[list[PairPaths]]:
    """All pairs of one scenario: ``result[i][j]`` holds unit ``i``'s paths to target ``j``.

    Raises:
        UnreachableError: naming the first pair with no path at all.
    """
    n, k = len(unit_px), len(target_px)
    trees_u = [join_endpoint(graph, free, p, res) for p in unit_px]
    trees_t = [join_endpoint(graph, free, p, res) for p in target_px]
    ii, jj = np.meshgrid(np.arange(n), np.arange(k), indexing="ij")
    direct = segment_free(free, unit_px[ii.ravel()].astype(np.float64),
                          target_px[jj.ravel()].astype(np.float64)).reshape(n, k)
    out = []
    for i in range(n):
        row = []
        for j in range(k):
            pp = pair_paths(graph, free.shape, res, unit_px[i], target_px[j], trees_u[i], trees_t[j], bool(direct[i, j]),
                            num_paths, alt_tol_m, max_stretch)
            if not pp.vertices:
                raise UnreachableError(f"target {j} is unreachable from unit {i}: no collision-free path joins "
                                       f"them on this map")
            row.append(pp)
        out.append(row)
    return out
