"""The NumPy/OpenCV half: maps, raster, graph, paths, metrics, scenario sets (docs/model.md sections 2, 6, 7)."""
from __future__ import annotations

import json
import os
import shutil

import numpy as np
import pytest
import shapefile
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from conftest import AACHEN, ZUG, px_to_m, synthetic_context
from wta_jax.preprocessing.errors import MapError, PlacementError, UnreachableError
from wta_jax.preprocessing.maps import lonlat_to_utm, read_footprints, read_geojson
from wta_jax.preprocessing.metrics import path_metrics, viewshed
from wta_jax.preprocessing.raster import binarise
from wta_jax.preprocessing.scenarios import (FAMILIES, build_scenario, greedy_cover, load_map, write_set)
from wta_jax.cli import main as wta_main


# --------------------------------------------------------------------------------------------- reference checks
def rule_free(free: np.ndarray, a, b) -> bool:
    """The model's segment rule (docs/model.md section 2), one point at a time (the tests' own loop-based copy)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = int(np.ceil(np.abs(b - a).max() - 1e-9)) or 1
    for s in range(n + 1):
        p = a + (b - a) * s / n
        c, r = int(np.floor(p[0] + 0.5)), int(np.floor(p[1] + 0.5))
        if not (0 <= r < free.shape[0] and 0 <= c < free.shape[1]) or not free[r, c]:
            return False
    return True


def grid_distances(free: np.ndarray, sources) -> np.ndarray:
    """8-connected grid shortest path lengths (pixels) on the dilated raster from each ``(col, row)`` source:
    ``[S, H, W]``."""
    h, w = free.shape
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, wts = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = free[max(0, -dr):h - max(0, dr), max(0, -dc):w - max(0, dc)]
        b = free[max(0, dr):, max(0, dc):][:a.shape[0], :a.shape[1]] if dc >= 0 else \
            free[dr:, :w + dc][:a.shape[0], :a.shape[1]]
        ia = idx[max(0, -dr):h - max(0, dr), max(0, -dc):w - max(0, dc)]
        ib = ia + dr * w + dc
        m = a & b
        rows.append(ia[m]); cols.append(ib[m]); wts.append(np.full(m.sum(), np.hypot(dr, dc)))
    g = coo_matrix((np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))), shape=(h * w, h * w))
    d = dijkstra(g.tocsr(), directed=False, indices=[int(idx[r, c]) for c, r in sources])
    return d.reshape(-1, h, w)


def grid_shortest_px(free: np.ndarray, src, dst) -> float:
    """8-connected grid shortest path length (pixels) on the dilated raster."""
    return float(grid_distances(free, [src])[0, dst[1], dst[0]])


def polyline_dist(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    a, b = poly[:-1], poly[1:]
    ab = b - a
    ap = points[:, None, :] - a[None]
    t = np.clip((ap * ab).sum(-1) / np.maximum((ab ** 2).sum(-1), 1e-12), 0, 1)
    return np.linalg.norm(ap - t[..., None] * ab, axis=-1).min(axis=1)


def midpoints(poly: np.ndarray, n: int = 64) -> np.ndarray:
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    cum = np.concatenate([[0], np.cumsum(seg)])
    s = cum[-1] * (np.arange(n) + 0.5) / n
    return np.stack([np.interp(s, cum, poly[:, 0]), np.interp(s, cum, poly[:, 1])], axis=1)


def paths_of(data, s):
    """Yield (i, j, l, vertices in metres) of every valid path of scenario s."""
    valid, xy = data["path_valid"][s], data["path_xy"][s]
    for i, j, l in zip(*np.nonzero(valid)):
        p = xy[i, j, l]
        yield i, j, l, p[~np.isnan(p[:, 0])]


# --------------------------------------------------------------------------------------------- maps
def test_utm_projection_reference_points():
    e, n = lonlat_to_utm(np.array([27.0, 27.0]), np.array([0.0, 60.0]), 35, True)
    assert e[0] == pytest.approx(500000.0, abs=1e-6) and n[0] == pytest.approx(0.0, abs=1e-6)
    # Meridian arc to 60 degrees on WGS 84 is 6,654,072.82 m; times k0 = 0.9996.
    assert e[1] == pytest.approx(500000.0, abs=1e-6) and n[1] == pytest.approx(6654072.82 * 0.9996, abs=1.0)


def test_shapefile_polygons_with_holes_and_projection():
    fp = read_footprints(ZUG)
    assert len(fp.polygons) >= 190 and fp.crs["kind"] == "projected"
    x0, y0, x1, y1 = fp.bbox
    assert 462800 < x0 < x1 < 463600 and 5224500 < y0 < y1 < 5225400


def test_geojson_lonlat_is_projected(tmp_path):
    lon, lat = 24.94, 60.17
    ring = [[lon, lat], [lon + 0.001, lat], [lon + 0.001, lat + 0.0005], [lon, lat + 0.0005], [lon, lat]]
    hole = [[lon + 0.0004, lat + 0.0001], [lon + 0.0006, lat + 0.0001], [lon + 0.0006, lat + 0.0003],
            [lon + 0.0004, lat + 0.0001]]
    doc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [ring, hole]}}]}
    f = tmp_path / "m.geojson"
    f.write_text(json.dumps(doc))
    fp = read_geojson(str(f))
    assert fp.crs["kind"] == "utm-from-lonlat" and fp.crs["utm_zone"] == 35
    outer = fp.polygons[0][0]
    width = outer[:, 0].max() - outer[:, 0].min()
    assert 50 < width < 60  # 0.001 degrees of longitude at 60 N is about 55.6 m
    assert len(fp.polygons[0]) == 2  # the hole is kept


def test_courtyard_hole_stays_free(params, tmp_path):
    w = shapefile.Writer(str(tmp_path / "yard"), shapeType=shapefile.POLYGON)
    w.field("name", "C")
    x0, y0 = 500000.0, 5000000.0  # metres (no .prj: small numbers would be taken for longitude/latitude)
    outer = [(x0, y0), (x0, y0 + 60), (x0 + 60, y0 + 60), (x0 + 60, y0), (x0, y0)]  # clockwise: ESRI outer ring
    inner = [(x0 + 20, y0 + 20), (x0 + 40, y0 + 20), (x0 + 40, y0 + 40), (x0 + 20, y0 + 40), (x0 + 20, y0 + 20)]
    w.poly([outer, inner])
    w.record("block")
    w.close()
    ctx = load_map(str(tmp_path / "yard.shp"), params, cache_dir=None)
    img, g = ctx.raster.image, ctx.raster.grid
    c, r = np.round(g.to_px(np.array([x0 + 30.0, y0 + 30.0]))).astype(int)
    assert img[r, c] == 255  # courtyard
    c, r = np.round(g.to_px(np.array([x0 + 10.0, y0 + 10.0]))).astype(int)
    assert img[r, c] == 0  # building


def test_binarise_adaptive_gaussian_and_binary_passthrough():
    rng = np.random.default_rng(0)
    photo = np.clip(180 + rng.normal(0, 3, (120, 120)), 0, 255).astype(np.uint8)
    photo[40:80, 40:80] = np.clip(60 + rng.normal(0, 3, (40, 40)), 0, 255).astype(np.uint8)
    out = binarise(photo, block_size=51, offset=10)
    assert set(np.unique(out)) <= {0, 255}
    assert (out[45:75, 45:75] == 0).mean() > 0.3  # dark building is (partly) obstacle
    assert (out[:20, :20] == 255).mean() > 0.95  # bright ground is free
    binary = np.where(photo > 120, 255, 0).astype(np.uint8)
    assert np.array_equal(binarise(binary), binary)  # a rendered map is not thresholded


# --------------------------------------------------------------------------------------------- paths
def test_paths_collision_free_and_endpoints(zug_ctx, zug_set):
    free = zug_ctx.raster.motion_free
    g = zug_ctx.raster.grid
    for s in range(zug_set["path_valid"].shape[0]):
        for i, j, l, p in paths_of(zug_set, s):
            px = g.to_px(p)
            assert np.allclose(p[0], zug_set["unit_pos"][s, i]) and np.allclose(p[-1], zug_set["target_pos"][s, j])
            for a, b in zip(px[:-1], px[1:]):
                assert rule_free(free, a, b), (s, i, j, l)


def test_shortest_path_bounds_on_real_map(zug_ctx, zug_set):
    free = zug_ctx.raster.motion_free
    g = zug_ctx.raster.grid
    s = 0
    for i in range(zug_set["unit_pos"].shape[1]):
        u = np.round(g.to_px(zug_set["unit_pos"][s, i])).astype(int)
        for j in range(zug_set["target_pos"].shape[1]):
            t = np.round(g.to_px(zug_set["target_pos"][s, j])).astype(int)
            d0 = zug_set["dis"][s, i, j, 0]
            straight = np.linalg.norm(zug_set["target_pos"][s, j] - zug_set["unit_pos"][s, i])
            assert d0 >= straight - 1e-6
            assert d0 <= grid_shortest_px(free, u, t) * g.res + 2.0


def test_shortest_path_never_longer_than_grid_path(zug_ctx, params):
    """Many pairs on a real map, including one whose route grazes a corner at a shallow angle: with corners
    pushed only one pixel that pair's graph path was 13.6 m longer than the grid path."""
    from wta_jax.preprocessing.paths import scenario_paths

    rng = np.random.default_rng(11)
    main = zug_ctx.raster.component == zug_ctx.raster.main_component
    rows, cols = np.nonzero(main)
    pick = rng.choice(len(rows), size=16, replace=False)
    pts = np.stack([cols[pick], rows[pick]], axis=1)
    units, targets = np.vstack([pts[:4], [[618, 704]]]), np.vstack([pts[4:], [[259, 719]]])
    free = zug_ctx.raster.motion_free
    grid = grid_distances(free, units)
    pairs = scenario_paths(zug_ctx.graph, free, zug_ctx.raster.grid.res, units, targets, 1, params["alt_tol_m"])
    for i in range(len(units)):
        for j in range(len(targets)):
            d0 = pairs[i][j].lengths[0]
            assert d0 <= grid[i, targets[j, 1], targets[j, 0]] * zug_ctx.raster.grid.res + 2.0, (i, j)


def test_alternatives_sorted_stretch_and_distinct(zug_set, params):
    tol = params["alt_tol_m"]
    for s in range(zug_set["path_valid"].shape[0]):
        valid, dis = zug_set["path_valid"][s], zug_set["dis"][s]
        n, k, l = valid.shape
        for i in range(n):
            for j in range(k):
                m = int(valid[i, j].sum())
                assert valid[i, j, :m].all() and not valid[i, j, m:].any()  # valid slots first
                d = dis[i, j, :m]
                assert np.all(np.diff(d) >= -1e-6) and d[-1] <= 2.0 * d[0] + 1e-6
                polys = [p for (ii, jj, ll, p) in paths_of(zug_set, s) if ii == i and jj == j]
                for q in range(1, m):
                    pts = midpoints(polys[q])
                    for e in range(q):
                        far = (polyline_dist(pts, polys[e]) > tol - 1.0).mean()  # to within a pixel
                        assert far >= 0.1, (s, i, j, q, e, far)


def test_grid_town_paths_and_many_alternatives(blocks_ctx, params):
    u, t = (5, 5), (254, 254)
    scen = build_scenario(blocks_ctx, [2], px_to_m(blocks_ctx, [u]), px_to_m(blocks_ctx, [t]), [3.0], 1, 8, params)
    d = scen["dis"][0, 0]
    assert scen["path_valid"][0, 0].sum() >= 4  # a street grid has many near-shortest routes
    assert d[0] <= grid_shortest_px(blocks_ctx.raster.motion_free, u, t) + 2.0
    assert d[0] >= np.hypot(249, 249) - 1e-6


# --------------------------------------------------------------------------------------------- metrics
def _open_ground(params, extra=None):
    img = np.full((200, 600), 255, np.uint8)
    img[190:195, 590:595] = 0  # one tiny building, far from everything
    if extra is not None:
        extra(img)
    return img


def test_exposed_open_ground_equals_length_within_range(params):
    img = _open_ground(params)
    sheds = [viewshed(img == 0, np.array([300.0, 140.0]), 150)]
    path = np.array([[20.0, 50.0], [580.0, 50.0]])
    m = path_metrics([path], np.full(img.shape, 1e3, np.float32), sheds, np.array([4.0]), 1.0, 150.0, 8.0)
    expect = 2 * np.sqrt(150.0 ** 2 - 90.0 ** 2)  # chord of the range circle: 240 m
    assert m["dis"][0] == pytest.approx(560.0)
    assert m["exposed"][0] == pytest.approx(expect, abs=2.0)
    assert m["danger"][0] == pytest.approx(1.0)  # one target: Zs / mean(Zs) = 1
    assert m["cong"][0] == 0.0


def test_no_exposure_beyond_range_and_no_congestion_far_from_walls(params):
    img = _open_ground(params)
    ctx = synthetic_context(img, params)
    scen = build_scenario(ctx, [2], px_to_m(ctx, [(20, 40)]), px_to_m(ctx, [(560, 40)]), [3.0], 1, 1, params)
    assert scen["dis"][0, 0, 0] == pytest.approx(540.0)
    assert scen["exposed"][0, 0, 0] == pytest.approx(150.0, abs=1.5)  # only the last 150 m see the target
    assert scen["cong"][0, 0, 0] == 0.0


def test_wall_blocks_line_of_sight(params):
    def wall(img):
        img[80:90, :] = 0
    img = _open_ground(params, wall)
    sheds = [viewshed(img == 0, np.array([300.0, 120.0]), 150)]
    path = np.array([[20.0, 50.0], [580.0, 50.0]])
    m = path_metrics([path], np.full(img.shape, 1e3, np.float32), sheds, np.array([4.0]), 1.0, 150.0, 8.0)
    assert m["exposed"][0] == 0.0 and m["danger"][0] == 0.0


def test_corridor_congestion(params):
    img = np.zeros((200, 400), np.uint8)
    img[94:107, :] = 255  # free rows 94..106 between walls at rows 93 and 107: centre row 100 is 7 px away
    img[20:40, 0:5] = 255  # a second free pocket, irrelevant
    ctx = synthetic_context(img, params)
    scen = build_scenario(ctx, [2], px_to_m(ctx, [(30, 100)]), px_to_m(ctx, [(370, 100)]), [3.0], 1, 1, params)
    assert scen["cong"][0, 0, 0] == pytest.approx(1 - 7.0 / params["w_ref_m"], abs=1e-6)


# --------------------------------------------------------------------------------------------- scenarios
def test_generated_scenarios_follow_section_6(zug_ctx, zug_set, params):
    ext = zug_ctx.raster.extent_m
    atk = np.asarray(params["atk"])
    comp, main = zug_ctx.raster.component, zug_ctx.raster.main_component
    g = zug_ctx.raster.grid
    for s in range(zug_set["unit_pos"].shape[0]):
        c = zug_set["staging_center"][s]
        assert np.all(np.linalg.norm(zug_set["unit_pos"][s] - c, axis=1) <= 0.15 * ext + 1e-6)
        tp = zug_set["target_pos"][s]
        assert np.all(np.linalg.norm(tp - c, axis=1) >= 0.40 * ext - 1e-6)
        dd = np.linalg.norm(tp[:, None] - tp[None], axis=-1) + np.eye(len(tp)) * 1e9
        assert dd.min() >= 30.0
        for p in np.concatenate([zug_set["unit_pos"][s], tp]):
            col, row = np.round(g.to_px(p)).astype(int)
            assert comp[row, col] == main
        z_i = atk[zug_set["unit_type"][s]]
        zs = zug_set["target_fp"][s]
        assert params["z_min"] * zs.sum() == pytest.approx(0.7 * z_i.sum())
        assert greedy_cover(z_i, zs, params["z_min"], params["z_max"])
    meta = json.loads(str(zug_set["params_json"]))
    for key in ("atk", "dfn", "imp", "imp_zh_day", "imp_zh_night", "speed", "supply", "beta", "lam"):
        assert key in meta


def test_family_sizes():
    assert {f: (len(v.unit_types()), v.targets, v.paths) for f, v in FAMILIES.items()} == {
        "s1": (7, 4, 20), "s2": (10, 6, 20), "s3": (7, 4, 30), "s4": (20, 10, 20), "s5": (50, 20, 10)}
    assert list(FAMILIES["s1"].unit_types()) == [0, 1, 2, 2, 2, 3, 3]


def test_same_seed_byte_identical_any_worker_count(tmp_path):
    # In fresh processes (no JAX loaded), so that two workers really fork.
    import subprocess
    import sys

    env = dict(os.environ, WTA_CACHE_DIR=str(tmp_path / "cache"))
    outs = []
    for workers, seed in ((1, 11), (2, 11), (2, 12)):
        out = tmp_path / f"w{workers}_s{seed}.npz"
        cmd = [sys.executable, "-m", "wta_jax.cli", "prep", "--map", ZUG, "--count", "3", "--seed", str(seed),
               "--units", "3", "--targets", "2", "--paths", "3", "--workers", str(workers), "--out", str(out)]
        res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
        assert res.returncode == 0, res.stderr[-2000:]
        assert "JAX's runtime has started" not in res.stderr
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]
    assert outs[0] != outs[2]


def test_set_format_section_7(zug_set):
    s, n, k, l = zug_set["path_valid"].shape
    assert (s, n, k, l) == (3, 4, 3, 6)
    assert zug_set["unit_type"].shape == (s, n) and zug_set["unit_pos"].shape == (s, n, 2)
    assert zug_set["target_pos"].shape == (s, k, 2) and zug_set["target_fp"].shape == (s, k)
    assert zug_set["day"].shape == (s,) and zug_set["path_valid"].dtype == bool
    for key in ("dis", "cong", "exposed", "danger"):
        assert zug_set[key].shape == (s, n, k, l)
        assert np.all(zug_set[key][~zug_set["path_valid"]] == 0)
    xy = zug_set["path_xy"]
    assert xy.shape[:4] == (s, n, k, l) and xy.shape[5] == 2
    assert np.all(np.isnan(xy[~zug_set["path_valid"]]))
    assert np.all((zug_set["cong"] >= 0) & (zug_set["cong"] <= 1))
    assert np.all(zug_set["exposed"] <= zug_set["dis"] + 1e-6)


# --------------------------------------------------------------------------------------------- bad input
def test_shapefile_missing_parts(tmp_path, params):
    for drop in (".shx", ".dbf"):
        d = tmp_path / drop[1:]
        d.mkdir()
        for f in os.listdir(os.path.dirname(ZUG)):
            if not f.endswith(drop):
                shutil.copy(os.path.join(os.path.dirname(ZUG), f), d / f)
        with pytest.raises(MapError, match=f"missing its \\{drop}"):
            read_footprints(str(d / "zug_bahnhof.shp"))


def test_shapefile_of_points_or_lines(tmp_path):
    for kind, fill in ((shapefile.POINT, lambda w: w.point(1, 2)), (shapefile.POLYLINE, lambda w: w.line([[(0, 0), (5, 5)]]))):
        w = shapefile.Writer(str(tmp_path / f"k{kind}"), shapeType=kind)
        w.field("name", "C")
        fill(w)
        w.record("x")
        w.close()
        with pytest.raises(MapError, match="must be polygons"):
            read_footprints(str(tmp_path / f"k{kind}.shp"))


def test_empty_map(tmp_path, params):
    w = shapefile.Writer(str(tmp_path / "empty"), shapeType=shapefile.POLYGON)
    w.field("name", "C")
    w.close()
    with pytest.raises(MapError, match="empty map"):
        read_footprints(str(tmp_path / "empty.shp"))


def test_raster_that_is_not_an_image(tmp_path, params):
    f = tmp_path / "map.png"
    f.write_text("this is not a picture")
    with pytest.raises(MapError, match="not an image"):
        load_map(str(f), params, cache_dir=None)


def test_unit_inside_building_and_near_wall(blocks_ctx, params):
    with pytest.raises(PlacementError, match="unit 0 .* inside a building"):
        build_scenario(blocks_ctx, [2], px_to_m(blocks_ctx, [(50, 50)]), px_to_m(blocks_ctx, [(5, 5)]), [3.0], 1, 2,
                       params)
    with pytest.raises(PlacementError, match="target 0 .* within inflate_m"):
        build_scenario(blocks_ctx, [2], px_to_m(blocks_ctx, [(5, 5)]), px_to_m(blocks_ctx, [(29, 50)]), [3.0], 1, 2,
                       params)


def test_unreachable_target_names_the_pair(blocks_ctx, params):
    # The courtyard of the centre block is free but enclosed.
    with pytest.raises(UnreachableError, match="target 1 is unreachable from unit 0"):
        build_scenario(blocks_ctx, [2], px_to_m(blocks_ctx, [(5, 5)]), px_to_m(blocks_ctx, [(250, 250), (125, 125)]),
                       [3.0, 3.0], 1, 2, params)


def test_cli_errors_leave_no_partial_file(tmp_path, capsys):
    out = tmp_path / "missing_folder" / "s.npz"
    assert wta_main(["prep", "--map", ZUG, "--count", "1", "--out", str(out)]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert not out.parent.exists()
    bad = tmp_path / "bad.png"
    bad.write_text("nope")
    out2 = tmp_path / "s2.npz"
    assert wta_main(["prep", "--map", str(bad), "--count", "1", "--out", str(out2)]) == 2
    assert "not an image" in capsys.readouterr().err
    assert os.listdir(tmp_path) == ["bad.png"]


def test_write_set_is_atomic(tmp_path, zug_set):
    target = tmp_path / "s.npz"
    target.write_bytes(b"old content")
    broken = dict(zug_set)
    broken["oops"] = np.array([object()], dtype=object)  # cannot be written without pickle
    with pytest.raises(ValueError):
        write_set(str(target), broken)
    assert target.read_bytes() == b"old content"
    assert sorted(os.listdir(tmp_path)) == ["s.npz"]


def test_atomic_write_gives_the_usual_permissions(tmp_path):
    """The temporary file's 0600 must not stick to the result: same mode as a plain open() would give."""
    from wta_jax.preprocessing.fileio import atomic_write_bytes

    plain = tmp_path / "plain.bin"
    plain.write_bytes(b"x")
    atomic_write_bytes(str(tmp_path / "atomic.bin"), b"x")
    assert (os.stat(tmp_path / "atomic.bin").st_mode & 0o777) == (os.stat(plain).st_mode & 0o777)


def test_prep_and_render_cli_on_a_second_map(tmp_path):
    out = tmp_path / "a.npz"
    assert wta_main(["prep", "--map", AACHEN, "--count", "2", "--units", "3", "--targets", "2", "--paths", "3",
                     "--workers", "1", "--out", str(out)]) == 0
    png = tmp_path / "a.png"
    assert wta_main(["render", "--set", str(out), "--index", "1", "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_all_pairs_paths_are_cached_exactly_and_a_damaged_cache_is_rebuilt(params, tmp_path):
    """The second load of a map reads its all-pairs shortest paths from the cache: the same float64 distances
    and predecessors, so the sets drawn are the same bytes; a damaged cache file is computed again."""
    from wta_jax.preprocessing.scenarios import generate_set, load_map

    first = load_map(ZUG, params, cache_dir=str(tmp_path))
    again = load_map(ZUG, params, cache_dir=str(tmp_path))
    assert "all_pairs" in first.graph.seconds and "all_pairs_loaded" in again.graph.seconds
    np.testing.assert_array_equal(np.asarray(again.graph.dist), first.graph.dist)
    np.testing.assert_array_equal(np.asarray(again.graph.pred), first.graph.pred)
    a = generate_set(first, "s1", 2, 5, params, units=3, targets=2, paths=4, progress=False)
    b = generate_set(again, "s1", 2, 5, params, units=3, targets=2, paths=4, progress=False)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    dist_file = next(f for f in os.listdir(tmp_path) if f.endswith(".dist.npy"))
    (tmp_path / dist_file).write_bytes(b"\x93NUMPY damaged")
    rebuilt = load_map(ZUG, params, cache_dir=str(tmp_path))
    assert "all_pairs" in rebuilt.graph.seconds
    np.testing.assert_array_equal(rebuilt.graph.dist, first.graph.dist)
