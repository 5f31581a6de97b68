"""`wta assign` and `wta export`: a user's forces on the bundled map to plan.json, plan.geojson, plan.png, plan.md;
GeoJSON geometry and coordinates; the same plan from metres and from longitude / latitude; bad input."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest
import shapely.geometry

from wta_jax.preprocessing.projection import TransverseMercator, projection_from_wkt, projection_of
from wta_jax.preprocessing.scenarios import DEFAULT_MAP, load_map
from wta_jax.cli import main as wta_main
from wta_jax.params import Params

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLE = os.path.join(ROOT, "examples", "forces_helsinki.json")
EXAMPLE_M = os.path.join(ROOT, "examples", "forces_helsinki_metres.json")
OUTPUTS = ("plan.json", "plan.geojson", "plan.png", "plan.md", "scenario.npz")


@pytest.fixture(scope="module")
def assigned(tmp_path_factory):
    """The example forces (longitude / latitude) planned by `wta assign` (auto: exact), candidates included."""
    out = tmp_path_factory.mktemp("assign") / "plan"
    assert wta_main(["assign", "--forces", EXAMPLE, "--out", str(out), "--candidates"]) == 0
    return out


@pytest.fixture(scope="module")
def helsinki():
    return load_map(None, Params().to_dict())


def _example(path=EXAMPLE) -> dict:
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


def test_assign_writes_every_output_and_plan_json_agrees_with_eval(assigned, capsys):
    for name in OUTPUTS + ("plan_candidates.geojson",):
        assert (assigned / name).stat().st_size > 0, name
    assert not [n for n in os.listdir(assigned.parent) if n.startswith(".wta-assign-")]  # no staging left
    assert (assigned / "plan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rec = json.loads((assigned / "plan.json").read_text())
    assert rec["method"] == "exact" and rec["method_requested"] == "auto"
    assert rec["figures"]["feasible"]
    capsys.readouterr()
    assert wta_main(["eval", "--set", str(assigned / "scenario.npz"), "--plans", str(assigned / "plan.json"),
                     "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)["scenarios"][0]
    assert ev == pytest.approx(rec["figures"], rel=1e-6)
    # The cost parts add up to J, and the groups hold every assigned unit once.
    assert sum(rec["cost_parts"].values()) == pytest.approx(rec["figures"]["J"], rel=1e-5)
    grouped = [u for g in rec["groups"] for u in g["units"]]
    ids = [u["id"] for u in rec["units"]]
    assert sorted(grouped + rec["reserve"]) == sorted(ids) == sorted(u["id"] for u in _example()["units"])
    for g in rec["groups"]:
        assert g["covered"]
        assert g["effective_firepower"] >= g["Zs"] * (1 - 1e-6)


def test_auto_is_the_proven_optimum_up_to_twelve_units(assigned, tmp_path, capsys):
    """auto plans every force of up to 12 units with the exact solver and says the plan is optimal (proven)."""
    rec = json.loads((assigned / "plan.json").read_text())
    assert rec["optimality"] == "optimal (proven)"
    assert "**Optimal (proven).**" in (assigned / "plan.md").read_text()
    doc = _example(EXAMPLE_M)
    extra = [{**u, "id": f"{u['id']}-b"} for u in doc["units"][2:7]]  # 7 + 5 = 12 units
    doc["units"] = doc["units"] + extra
    forces = tmp_path / "twelve.json"
    forces.write_text(json.dumps(doc))
    out = tmp_path / "plan12"
    capsys.readouterr()
    assert wta_main(["assign", "--forces", str(forces), "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip().endswith("plan: optimal (proven)")
    rec = json.loads((out / "plan.json").read_text())
    assert rec["method"] == "exact" and len(rec["units"]) == 12
    assert wta_main(["solve", "--set", str(out / "scenario.npz"), "--method", "exact",
                     "--out", str(tmp_path / "exact.json")]) == 0
    capsys.readouterr()
    assert wta_main(["eval", "--set", str(out / "scenario.npz"), "--plans", str(tmp_path / "exact.json"),
                     "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["scenarios"][0]["J"] == pytest.approx(rec["figures"]["J"], rel=1e-6)


def test_plan_md_names_every_unit_exactly_once(assigned):
    text = (assigned / "plan.md").read_text()
    for u in _example()["units"]:
        hits = re.findall(r"(?<![\w-])" + re.escape(u["id"]) + r"(?![\w-])", text)
        assert len(hits) == 1, (u["id"], len(hits))
    assert "Feasible" in text and "| **J** |" in text


def test_plan_geojson_is_valid_lonlat_and_paths_join_units_to_targets(assigned, helsinki):
    doc = json.loads((assigned / "plan.geojson").read_text())
    rec = json.loads((assigned / "plan.json").read_text())
    assert doc["type"] == "FeatureCollection"
    tm = projection_of(helsinki.crs)
    feats = doc["features"]
    for f in feats:
        geom = shapely.geometry.shape(f["geometry"])
        assert geom.is_valid, f["properties"]
        xy = np.asarray(geom.coords)
        assert np.all((-180 <= xy[:, 0]) & (xy[:, 0] <= 180) & (-90 <= xy[:, 1]) & (xy[:, 1] <= 90))
    points = {(f["properties"]["kind"], f["properties"].get("unit_id") if f["properties"]["kind"] == "unit" else
               f["properties"]["target_id"]): np.asarray(f["geometry"]["coordinates"]) for f in feats
              if f["geometry"]["type"] == "Point"}
    paths = [f for f in feats if f["properties"]["kind"] == "path"]
    assert len(paths) == sum(1 for u in rec["units"] if u["target"] >= 0)
    res = Params().res_m
    for f in paths:
        ll = np.asarray(f["geometry"]["coordinates"])
        e, n = tm.forward(ll[:, 0], ll[:, 1])
        pr = f["properties"]
        start = np.stack(tm.forward(*points[("unit", pr["unit_id"])]))
        end = np.stack(tm.forward(*points[("target", pr["target_id"])]))
        assert np.hypot(e[0] - start[0], n[0] - start[1]) <= res
        assert np.hypot(e[-1] - end[0], n[-1] - end[1]) <= res
        # The LineString's length in metres is the path's dis (docs/model.md section 2).
        assert np.sum(np.hypot(np.diff(e), np.diff(n))) == pytest.approx(pr["dis_m"], rel=1e-3)
    given = {u["id"]: u["position"] for u in _example()["units"]}
    for uid, ll in given.items():  # units stand where the file put them, to within the map's resolution
        got = np.stack(tm.forward(*points[("unit", uid)]))
        assert np.hypot(*(got - np.stack(tm.forward(*ll)))) <= res
    cand = json.loads((assigned / "plan_candidates.geojson").read_text())["features"]
    assert sum(f["properties"]["chosen"] for f in cand) == len(paths)


def test_same_forces_in_metres_and_lonlat_give_the_same_plan(assigned, tmp_path):
    out = tmp_path / "m"
    assert wta_main(["assign", "--forces", EXAMPLE_M, "--out", str(out)]) == 0
    a = json.loads((assigned / "plan.json").read_text())
    b = json.loads((out / "plan.json").read_text())
    assert (a["target"], a["path"]) == (b["target"], b["path"])
    assert a["figures"] == b["figures"]


def test_assign_with_the_shipped_policy_from_another_folder(assigned, tmp_path, monkeypatch, capsys):
    """The shipped policy is found from any folder (it travels in the package), for assign and for plan."""
    monkeypatch.chdir(tmp_path)
    assert wta_main(["assign", "--forces", EXAMPLE, "--out", "p", "--method", "policy", "--samples", "4"]) == 0
    rec = json.loads((tmp_path / "p" / "plan.json").read_text())
    assert rec["method"] == "policy" and rec["figures"]["feasible"]
    exact = json.loads((assigned / "plan.json").read_text())["figures"]["J"]
    assert rec["figures"]["J"] >= exact - 1e-6  # no better than the optimum
    assert wta_main(["plan", "--set", str(assigned / "scenario.npz"), "--out", "plans.json"]) == 0
    assert json.loads((tmp_path / "plans.json").read_text())[0]["target"]


def test_assign_certifies_the_policys_plan_and_highs_alone_proves_the_optimum(assigned, tmp_path, capsys):
    """--certify-seconds runs the certifying solver from the policy's plan: the plan is never worse and its
    words give the proven gap; --method highs alone reaches the exact solver's optimum, proven."""
    exact = json.loads((assigned / "plan.json").read_text())["figures"]["J"]
    out = tmp_path / "p"
    assert wta_main(["assign", "--forces", EXAMPLE, "--out", str(out), "--method", "policy", "--samples", "0",
                     "--certify-seconds", "2"]) == 0
    rec = json.loads((out / "plan.json").read_text())
    assert rec["figures"]["feasible"] and rec["bound"] <= exact <= rec["figures"]["J"] + 1e-6
    gap = rec["figures"]["J"] / rec["bound"] - 1
    words = "optimal (proven)" if gap <= 1e-5 else f"within {gap:.2%} of optimal (proven)"
    assert rec["optimality"] == words and words[1:] in (out / "plan.md").read_text()
    assert f"plan: {words}" in capsys.readouterr().out
    assert wta_main(["assign", "--forces", EXAMPLE, "--out", str(out), "--method", "highs", "--time-limit", "5"]) == 0
    rec = json.loads((out / "plan.json").read_text())
    assert rec["method"] == "highs" and rec["optimality"] == "optimal (proven)"
    assert rec["figures"]["J"] == pytest.approx(exact, rel=1e-6)


def test_assign_with_a_q_network_turns_its_samples_into_unit_orders(assigned, tmp_path, capsys):
    """A Rainbow export has no policy to sample from: the default 63 samples become 63 more unit orders, said so,
    and the plan is feasible and no better than the optimum."""
    rainbow = os.path.join(ROOT, "checkpoints", "baselines", "rainbow_4300800_seed0", "params.msgpack")
    out = tmp_path / "q"
    assert wta_main(["assign", "--forces", EXAMPLE, "--out", str(out), "--method", "policy", "--policy", rainbow,
                     "--samples", "3"]) == 0
    said = capsys.readouterr()
    assert "a rainbow policy cannot be sampled; its 3 samples become 3 more unit orders" in said.err
    assert "policy (best of the guarded greedy plan, 3 more unit orders, " in said.out
    rec = json.loads((out / "plan.json").read_text())
    assert rec["figures"]["feasible"]
    assert rec["figures"]["J"] >= json.loads((assigned / "plan.json").read_text())["figures"]["J"] - 1e-6


def test_packaged_policy_is_the_shipped_run_and_is_in_the_wheel():
    from wta_jax.policy import DEFAULT_POLICY

    with open(DEFAULT_POLICY, "rb") as a, open(os.path.join(ROOT, "checkpoints", "shipped", "params.msgpack"),
                                               "rb") as b:
        assert a.read() == b.read()
    import tomllib

    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as fh:
        data = tomllib.load(fh)["tool"]["setuptools"]["package-data"]["wta_jax"]
    rel = os.path.relpath(DEFAULT_POLICY, os.path.join(ROOT, "wta_jax"))
    import fnmatch

    assert any(fnmatch.fnmatch(rel, pattern) for pattern in data)


def test_the_wheel_installs_preprocessing_inside_the_package_only():
    """The top-level preprocessing/ folder goes into the wheel as wta_jax.preprocessing (through the link
    wta_jax/preprocessing), never as a top-level module of that generic name."""
    import tomllib

    setuptools = pytest.importorskip("setuptools")
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as fh:
        include = tomllib.load(fh)["tool"]["setuptools"]["packages"]["find"]["include"]
    found = setuptools.find_packages(ROOT, include=include)
    assert "wta_jax.preprocessing" in found and "wta_jax.cli" in found
    assert not [p for p in found if not p.startswith("wta_jax")], found
    assert os.path.samefile(os.path.join(ROOT, "wta_jax", "preprocessing"), os.path.join(ROOT, "preprocessing"))


def test_wta_help_lists_every_command(capsys):
    from wta_jax.cli import COMMANDS

    with pytest.raises(SystemExit) as exc:
        wta_main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    listed = {line.split()[0] for line in out.splitlines() if line.startswith("    ") and line.split()}
    assert set(COMMANDS) <= listed, out


def test_export_of_a_plan_file_matches_assign(assigned, tmp_path):
    out = tmp_path / "e.geojson"
    cand = tmp_path / "c.geojson"
    assert wta_main(["export", "--set", str(assigned / "scenario.npz"), "--plans", str(assigned / "plan.json"),
                     "--index", "0", "--out", str(out), "--candidates", str(cand)]) == 0
    a = json.loads(out.read_text())
    b = json.loads((assigned / "plan.geojson").read_text())
    assert a["features"] == b["features"]
    assert json.loads(cand.read_text())["features"] == json.loads(
        (assigned / "plan_candidates.geojson").read_text())["features"]


def test_export_of_a_prepared_set(zug_set, tmp_path, capsys):
    """A set made by `wta prep` (no ids): generic names, longitude / latitude from the map's .prj."""
    from wta_jax.preprocessing.scenarios import write_set

    set_path = tmp_path / "z.npz"
    write_set(str(set_path), zug_set)
    n = zug_set["unit_type"].shape[1]
    plans = [{"target": [0] + [-1] * (n - 1), "path": [0] * n} for _ in range(zug_set["unit_type"].shape[0])]
    (tmp_path / "p.json").write_text(json.dumps(plans))
    out = tmp_path / "z.geojson"
    assert wta_main(["export", "--set", str(set_path), "--plans", str(tmp_path / "p.json"), "--index", "2",
                     "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    path = [f for f in doc["features"] if f["properties"]["kind"] == "path"]
    assert len(path) == 1 and path[0]["properties"]["unit_id"] == "u0" and path[0]["properties"]["target_id"] == "T0"
    lon, lat = np.asarray(path[0]["geometry"]["coordinates"]).T
    assert np.all((8.4 < lon) & (lon < 8.6) & (47.1 < lat) & (lat < 47.2))  # Zug
    assert wta_main(["export", "--set", str(set_path), "--plans", str(tmp_path / "p.json"), "--index", "9",
                     "--out", str(tmp_path / "bad.geojson")]) == 2
    assert "--index 9 out of range" in capsys.readouterr().err
    assert not (tmp_path / "bad.geojson").exists()


# --------------------------------------------------------------------------------------------- bad input
def _courtyard_and_building(ctx) -> tuple[list[float], list[float]]:
    """A free spot cut off from the streets (a courtyard) and a spot inside a building, in metres."""
    r = ctx.raster
    comp = r.component
    labels, counts = np.unique(comp[(comp > 0) & (comp != r.main_component)], return_counts=True)
    lab = labels[np.argmax(counts)]
    rows, cols = np.nonzero(comp == lab)
    q = np.argmax(r.clearance_m[rows, cols])
    court = r.grid.to_m(np.array([cols[q], rows[q]], float))
    inside = r.image == 0
    core = inside[2:-2, 2:-2] & inside[:-4, 2:-2] & inside[4:, 2:-2] & inside[2:-2, :-4] & inside[2:-2, 4:]
    cells = np.argwhere(core) + 2
    brow, bcol = cells[len(cells) // 2]
    building = r.grid.to_m(np.array([bcol, brow], float))
    assert r.image[brow, bcol] == 0
    return court.tolist(), building.tolist()


BAD_CASES = {
    "unit inside a building": (lambda d, c, b: d["units"][1].update(position=b), "units\\[1\\] 'logistics' .* inside a building"),
    "target inside a building": (lambda d, c, b: d["targets"][2].update(position=b), "targets\\[2\\] 'T2' .* inside a building"),
    "unit off the map": (lambda d, c, b: d["units"][0].update(position=[0.0, 0.0]), "units\\[0\\] 'command' .* outside the map"),
    "lonlat given as metres": (lambda d, c, b: d.update(coordinates="metres", units=[
        {**u, "position": [24.94, 60.17]} for u in d["units"]]), "outside the map .* look like longitude/latitude"),
    "metres given as lonlat": (lambda d, c, b: d.update(coordinates="lonlat", units=[
        {**u, "position": [385887.18, 6672528.01]} for u in d["units"]]), "is not longitude/latitude"),
    "unknown unit type": (lambda d, c, b: d["units"][3].update(type="tank"), "units\\[3\\] 'armor-2': type 'tank' is not a unit type"),
    "unreachable target": (lambda d, c, b: d["targets"][0].update(position=c), "targets\\[0\\] 'T0' is unreachable from every unit"),
    "missing firepower": (lambda d, c, b: d["targets"][1].pop("firepower"), "targets\\[1\\] 'T1': 'firepower' .* missing"),
    "negative firepower": (lambda d, c, b: d["targets"][1].update(firepower=-2), "firepower must be positive"),
    "unknown key": (lambda d, c, b: d["units"][0].update(speed=9), "units\\[0\\] 'command': unknown key\\(s\\) \\['speed'\\]"),
    "duplicate ids": (lambda d, c, b: d["units"][1].update(id="command"), "share the id 'command'"),
    "no units": (lambda d, c, b: d.update(units=[]), "'units' must be a non-empty list"),
    "bad param": (lambda d, c, b: d.update(params={"lamda": 3}), "params: unknown constant"),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_forces_are_named_and_nothing_is_written(case, helsinki, tmp_path, capsys):
    court, building = _courtyard_and_building(helsinki)
    doc = _example(EXAMPLE_M) if case not in ("lonlat given as metres",) else _example(EXAMPLE)
    edit, pattern = BAD_CASES[case]
    edit(doc, court, building)
    forces = tmp_path / "forces.json"
    forces.write_text(json.dumps(doc))
    out = tmp_path / "out"
    assert wta_main(["assign", "--forces", str(forces), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert re.search(pattern, err), err
    assert sorted(os.listdir(tmp_path)) == ["forces.json"]  # no output folder, no staging folder


def test_malformed_forces_file_and_existing_outputs_survive(tmp_path, capsys):
    forces = tmp_path / "forces.json"
    forces.write_text('{"units": [{"id": "a", "type": "zj", "position": [1, 2]}')  # cut short
    out = tmp_path / "out"
    out.mkdir()
    (out / "plan.json").write_text("an earlier plan")
    assert wta_main(["assign", "--forces", str(forces), "--out", str(out)]) == 2
    assert "cannot read forces file" in capsys.readouterr().err
    assert (out / "plan.json").read_text() == "an earlier plan" and os.listdir(out) == ["plan.json"]
    assert wta_main(["assign", "--forces", str(tmp_path / "none.json"), "--out", str(out)]) == 2
    assert "does not exist" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------- projection
def test_transverse_mercator_round_trip_and_the_maps_prj():
    tm = TransverseMercator.utm(32)
    rng = np.random.default_rng(0)
    lon, lat = rng.uniform(6.0, 12.0, 500), rng.uniform(-70.0, 80.0, 500)
    e, n = tm.forward(lon, lat)
    lon2, lat2 = tm.inverse(e, n)
    e2, n2 = tm.forward(lon2, lat2)
    assert np.max(np.hypot(e2 - e, n2 - n)) < 2e-3  # metres
    with open(os.path.splitext(DEFAULT_MAP)[0] + ".prj", encoding="utf-8") as fh:
        assert projection_from_wkt(fh.read()) == TransverseMercator.utm(35, north=True)
    assert projection_of({"kind": "utm-from-lonlat", "utm_zone": 35, "hemisphere": "N"}) == TransverseMercator.utm(35)
    assert projection_of({"kind": "projected", "name": "urn:ogc:def:crs:EPSG::32735"}) == TransverseMercator.utm(35, False)
    lambert = 'PROJCS["x",GEOGCS["g"],PROJECTION["Lambert_Conformal_Conic"],UNIT["Meter",1.0]]'
    assert projection_from_wkt(lambert) is None and projection_of({"kind": "raster-pixels"}) is None
    # A latitude of origin and false offsets move the origin to (false easting, false northing).
    o = TransverseMercator(lon0=10.0, lat0=45.0, k0=1.0, false_easting=100.0, false_northing=200.0)
    e, n = o.forward(np.array([10.0]), np.array([45.0]))
    assert (float(e[0]), float(n[0])) == pytest.approx((100.0, 200.0), abs=1e-6)


def test_every_subcommand_prints_its_help(capsys):
    """argparse formats help with %: a help text holding a bare % (as in "99.2 % feasible") must not break it."""
    from wta_jax.cli import COMMANDS, build_parser

    build_parser()
    for name in sorted(COMMANDS):
        with pytest.raises(SystemExit) as exc:
            wta_main([name, "--help"])
        assert exc.value.code == 0, name
        assert "--" in capsys.readouterr().out


def test_wta_keeps_compiled_programs_in_its_cache_folder(tmp_path, monkeypatch):
    """wta_jax.compile_cache: on in <WTA_CACHE_DIR>/xla, off with WTA_XLA_CACHE=0, a folder set for JAX kept; set
    through JAX's environment (wta prep draws in worker processes only while JAX is not loaded)."""
    import jax

    from wta_jax.compile_cache import enable_compile_cache

    before = jax.config.jax_compilation_cache_dir
    try:
        jax.config.update("jax_compilation_cache_dir", None)
        monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
        monkeypatch.setenv("WTA_XLA_CACHE", "0")
        assert enable_compile_cache() is None and jax.config.jax_compilation_cache_dir is None
        monkeypatch.delenv("WTA_XLA_CACHE")
        monkeypatch.setenv("WTA_CACHE_DIR", str(tmp_path / "cache"))
        folder = enable_compile_cache()
        assert folder == str(tmp_path / "cache" / "xla") and os.path.isdir(folder)
        assert jax.config.jax_compilation_cache_dir == folder == os.environ["JAX_COMPILATION_CACHE_DIR"]
        assert enable_compile_cache(str(tmp_path / "other")) == folder  # the folder already set is kept
    finally:
        jax.config.update("jax_compilation_cache_dir", before)
    # A fresh process: the cache is on once wta's entry point ran, and JAX was not imported for it.
    code = ("import sys; from wta_jax.compile_cache import enable_compile_cache as e; f = e(); "
            "print(f, 'jax' in sys.modules)")
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR", "WTA_XLA_CACHE")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**env, "WTA_CACHE_DIR": str(tmp_path / "fresh")}).stdout.split()
    assert out == [str(tmp_path / "fresh" / "xla"), "False"]
