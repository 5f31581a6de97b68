"""Damaged and hostile input: every file the tool reads is refused with a message naming the file and the
problem (exit status 2 at the command line, nothing written), or read into a valid result (training's own
guards, non-finite values and damaged checkpoints, are tested in ``test_train.py`` beside its other runs).

The property tests (hypothesis, derandomised so the suite is deterministic) mutate valid sets, plans, forces
and GeoJSON maps: keys dropped, retyped or reshaped, NaN and negative values injected, bytes truncated or
flipped.
"""
from __future__ import annotations

import copy
import json
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wta_jax.cli import main as wta_main
from wta_jax.io import (EXTRA_KEYS, SET_KEYS, WtaFileError, check_set, load_plans, load_set, plans_to_arrays,
                        set_params)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PROPERTY = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@pytest.fixture(scope="module")
def set_file(zug_set, tmp_path_factory):
    path = tmp_path_factory.mktemp("sets") / "valid.npz"
    from wta_jax.preprocessing.scenarios import write_set

    write_set(str(path), zug_set)
    return path


def _save(tmp_path, arrays, name="mutated.npz"):
    path = tmp_path / name
    np.savez(str(path), **arrays)
    return path


# --------------------------------------------------------------------------------------------- sets
def _damaged_sets(zug_set, set_file, tmp_path):
    raw = set_file.read_bytes()
    out = {"truncated": raw[: len(raw) // 2], "random bytes": bytes(np.random.default_rng(0).integers(0, 256, 4096,
                                                                                                    np.uint8)),
           "empty file": b""}
    flipped = bytearray(raw)
    flipped[len(raw) // 2] ^= 0xFF
    out["flipped byte"] = bytes(flipped)
    files = {}
    for name, data in out.items():
        files[name] = tmp_path / f"{name.replace(' ', '_')}.npz"
        files[name].write_bytes(data)

    def edit(name, fn):
        d = {k: np.array(v, copy=True) for k, v in zug_set.items()}
        fn(d)
        files[name] = _save(tmp_path, d, f"{name.replace(' ', '_')}.npz")

    edit("NaN distance", lambda d: d["dis"].__setitem__((0, 0, 0, 0), np.nan))
    edit("infinite danger", lambda d: d["danger"].__setitem__((1, 0, 0, 0), np.inf))
    edit("negative congestion", lambda d: d["cong"].__setitem__((0, 1, 0, 0), -1.0))
    edit("negative firepower", lambda d: d["target_fp"].__setitem__((0, 0), -2.0))
    edit("missing key", lambda d: d.pop("exposed"))
    edit("extra key", lambda d: d.__setitem__("notes", np.zeros(3)))
    edit("text positions", lambda d: d.__setitem__("unit_pos", d["unit_pos"].astype(str)))
    edit("wrong shape", lambda d: d.__setitem__("target_pos", d["target_pos"][:, :1]))
    edit("valid path without geometry", lambda d: d["path_xy"].__setitem__((0, 0, 0, 0), np.nan))
    edit("unreadable constants", lambda d: d.__setitem__("params_json", np.array("{lam: 3")))
    edit("constants out of range", lambda d: d.__setitem__("params_json", np.array(json.dumps(
        {**json.loads(str(d["params_json"])), "lam": float("nan")}))))
    return files


def test_every_damaged_set_is_refused_by_name(zug_set, set_file, tmp_path):
    for name, path in _damaged_sets(zug_set, set_file, tmp_path).items():
        with pytest.raises(WtaFileError) as exc:
            load_set(str(path))
        assert str(path) in str(exc.value), name
        assert "allow_pickle" not in str(exc.value), name  # never advice to unpickle


def test_a_set_holding_python_objects_is_refused_without_unpickling(zug_set, tmp_path):
    d = dict(zug_set)
    d["meta_json"] = np.array([{"x": 1}], dtype=object)
    path = _save(tmp_path, d)
    with pytest.raises(WtaFileError, match="Python objects"):
        load_set(str(path))


@pytest.mark.parametrize("command", ["eval", "solve", "render", "plan"])
def test_commands_refuse_damaged_sets_and_write_nothing(command, zug_set, set_file, tmp_path, capsys):
    files = _damaged_sets(zug_set, set_file, tmp_path)
    plans = tmp_path / "plans.json"
    n = zug_set["unit_type"].shape[1]
    plans.write_text(json.dumps([{"target": [-1] * n, "path": [0] * n}] * zug_set["unit_type"].shape[0]))
    out = tmp_path / "out" / "result"
    out.parent.mkdir()
    for name in ("truncated", "random bytes", "NaN distance", "missing key", "valid path without geometry"):
        args = {"eval": ["eval", "--set", str(files[name]), "--plans", str(plans)],
                "solve": ["solve", "--set", str(files[name]), "--method", "greedy", "--out", str(out)],
                "render": ["render", "--set", str(files[name]), "--out", str(out)],
                "plan": ["plan", "--set", str(files[name]), "--out", str(out)]}[command]
        assert wta_main(args) == 2, name
        err = capsys.readouterr().err
        assert err.startswith("error: ") and str(files[name]) in err and "Traceback" not in err, (name, err)
        assert os.listdir(out.parent) == [], name


MUTATIONS = ("drop", "to text", "to integer", "drop an axis", "nan", "negative", "inf", "empty")


def _mutate(arrays: dict, key: str, how: str, where: int) -> dict:
    d = {k: np.array(v, copy=True) for k, v in arrays.items()}
    a = d[key]
    if how == "drop":
        d.pop(key)
    elif how == "to text":
        d[key] = a.astype(str)
    elif how == "to integer":
        d[key] = np.zeros(a.shape, np.int64) if a.dtype.kind != "U" else np.zeros(a.shape, np.int64)
    elif how == "drop an axis":
        d[key] = a.reshape(-1)[:1] if a.ndim <= 1 else a[..., 0]
    elif how == "empty":
        d[key] = a.reshape(-1)[:0]
    elif a.dtype.kind == "f" and a.size:
        flat = a.reshape(-1)
        flat[where % flat.size] = {"nan": np.nan, "negative": -abs(flat[where % flat.size]) - 1.0, "inf": np.inf}[how]
        d[key] = flat.reshape(a.shape)
    return d


@PROPERTY
@given(key=st.sampled_from(SET_KEYS + tuple(k for k in EXTRA_KEYS if k in ("map_res", "map_origin", "meta_json"))),
       how=st.sampled_from(MUTATIONS), where=st.integers(0, 10_000))
def test_mutated_sets_are_refused_or_valid(zug_set, tmp_path, key, how, where):
    """A mutated set either fails to load with a WtaFileError naming the file, or loads into tensors whose
    every figure is finite."""
    if key not in zug_set:
        return
    path = _save(tmp_path, _mutate(zug_set, key, how, where))
    try:
        data = load_set(str(path))
    except WtaFileError as exc:
        assert str(path) in str(exc)
        return
    _assert_valid_set(data)


@PROPERTY
@given(cut=st.integers(0, 10**9), flip=st.integers(0, 10**9), kind=st.sampled_from(("truncate", "flip")))
def test_damaged_bytes_are_refused_or_read_whole(set_file, tmp_path, cut, flip, kind):
    raw = bytearray(set_file.read_bytes())
    if kind == "truncate":
        raw = raw[: cut % len(raw)]
    else:
        raw[flip % len(raw)] ^= 1 + cut % 255
    path = tmp_path / "damaged.npz"
    path.write_bytes(bytes(raw))
    try:
        data = load_set(str(path))
    except WtaFileError as exc:
        assert str(path) in str(exc)
        return
    _assert_valid_set(data)


def _assert_valid_set(data):
    check_set(data)  # idempotent: what loaded passes the checks again
    import dataclasses

    from wta_jax.model import derive_set, scenarios_from_set

    der = derive_set(scenarios_from_set(data), set_params(data))
    for f in dataclasses.fields(der):
        value = np.asarray(getattr(der, f.name))
        assert value.dtype == bool or np.isfinite(value.astype(float)).all(), f.name


# --------------------------------------------------------------------------------------------- plans
ENTRY = st.one_of(st.integers(-3, 8), st.booleans(), st.none(), st.floats(allow_nan=True), st.text(max_size=2))


@PROPERTY
@given(data=st.data())
def test_mutated_plans_are_refused_or_valid(zug_set, tmp_path, data):
    s, n, k, l = zug_set["path_valid"].shape
    plans = [{"target": [-1] * n, "path": [0] * n} for _ in range(s)]
    how = data.draw(st.sampled_from(("entry", "drop key", "length", "count", "not a list", "retype")))
    i, u = data.draw(st.integers(0, s - 1)), data.draw(st.integers(0, n - 1))
    field = data.draw(st.sampled_from(("target", "path")))
    if how == "entry":
        plans[i][field][u] = data.draw(ENTRY)
        if field == "path":
            plans[i]["target"][u] = data.draw(st.integers(-1, k))
    elif how == "drop key":
        plans[i].pop(field)
    elif how == "length":
        plans[i][field] = plans[i][field][: data.draw(st.integers(0, n + 2))] + [0] * data.draw(st.integers(0, 2))
    elif how == "count":
        plans = plans[: data.draw(st.integers(0, s + 1))]
    elif how == "not a list":
        plans[i] = data.draw(st.sampled_from((None, 3, "plan", [1, 2])))
    else:
        plans[i][field] = data.draw(st.sampled_from(("abc", 7, None, {"a": 1})))
    path = tmp_path / "plans.json"
    path.write_text(json.dumps(plans))
    try:
        target, paths = plans_to_arrays(load_plans(str(path)), zug_set)
    except WtaFileError:
        return
    valid = zug_set["path_valid"]
    assigned = target >= 0
    assert ((target >= -1) & (target < k)).all() and ((paths >= 0) & (paths < l)).all()
    si, ui = np.nonzero(assigned)
    assert valid[si, ui, target[assigned], paths[assigned]].all()


# --------------------------------------------------------------------------------------------- forces
@pytest.fixture(scope="module")
def helsinki_ctx():
    from wta_jax.params import Params
    from wta_jax.preprocessing.scenarios import load_map

    return load_map(None, Params().to_dict())


FORCES_VALUES = st.one_of(st.none(), st.booleans(), st.integers(-5, 5), st.floats(allow_nan=True),
                          st.text(max_size=3), st.lists(st.floats(allow_nan=True), max_size=3))


@PROPERTY
@given(data=st.data())
def test_mutated_forces_are_refused_or_placed(helsinki_ctx, tmp_path, data):
    from wta_jax.params import Params
    from wta_jax.preprocessing.forces import load_forces, place_forces

    with open(os.path.join(ROOT, "examples", "forces_helsinki_metres.json"), encoding="utf-8") as fh:
        doc = json.load(fh)
    where = data.draw(st.sampled_from(("top", "unit", "target")))
    holder = doc if where == "top" else doc["units" if where == "unit" else "targets"][data.draw(st.integers(0, 3))]
    key = data.draw(st.sampled_from(sorted(holder) + ["extra"]))
    if data.draw(st.booleans()) and key in holder:
        holder.pop(key)
    else:
        holder[key] = data.draw(FORCES_VALUES)
    path = tmp_path / "forces.json"
    path.write_text(json.dumps(doc))  # NaN written as the JSON extension NaN: the loader must refuse it
    try:
        forces = load_forces(str(path), Params().to_dict())
        placed = place_forces(forces, helsinki_ctx, "forces.json")
    except ValueError as exc:  # ForcesError, PlacementError: named, no traceback at the command line
        assert str(exc)
        return
    assert np.isfinite(np.asarray(placed.unit_pos, float)).all()
    assert np.isfinite(np.asarray(placed.target_pos, float)).all()
    assert (np.asarray(placed.target_fp, float) > 0).all()


# --------------------------------------------------------------------------------------------- maps
def _geojson_town() -> dict:
    blocks = [[(10 + 40 * c, 10 + 40 * r), (40 + 40 * c, 10 + 40 * r), (40 + 40 * c, 40 + 40 * r),
               (10 + 40 * c, 40 + 40 * r), (10 + 40 * c, 10 + 40 * r)] for r in range(2) for c in range(2)]
    return {"type": "FeatureCollection", "crs": {"type": "name", "properties": {"name": "EPSG:32632"}},
            "features": [{"type": "Feature", "properties": {},
                          "geometry": {"type": "Polygon", "coordinates": [[list(p) for p in ring]]}}
                         for ring in blocks]}


@PROPERTY
@given(data=st.data())
def test_mutated_geojson_maps_are_refused_or_read(tmp_path, data):
    from wta_jax.preprocessing.errors import MapError
    from wta_jax.preprocessing.maps import read_footprints

    doc = _geojson_town()
    how = data.draw(st.sampled_from(("value", "drop", "truncate")))
    f = data.draw(st.integers(0, 3))
    feature = doc["features"][f]
    text = None
    if how == "value":
        target = data.draw(st.sampled_from(("type", "features", "geometry", "geometry.type", "coordinates",
                                            "point", "crs")))
        value = data.draw(st.one_of(FORCES_VALUES, st.just({}), st.just([[["a", 1]]])))
        if target == "type":
            doc["type"] = value
        elif target == "features":
            doc["features"] = value
        elif target == "geometry":
            feature["geometry"] = value
        elif target == "geometry.type":
            feature["geometry"]["type"] = value
        elif target == "coordinates":
            feature["geometry"]["coordinates"] = value
        elif target == "point":
            feature["geometry"]["coordinates"][0][data.draw(st.integers(0, 4))] = value
        else:
            doc["crs"] = value
    elif how == "drop":
        key = data.draw(st.sampled_from(("features", "type", "geometry", "coordinates")))
        holder = doc if key in ("features", "type") else feature if key == "geometry" else feature["geometry"]
        holder.pop(key)
    else:
        full = json.dumps(doc)
        text = full[: data.draw(st.integers(0, len(full) - 1))]
    path = tmp_path / "town.geojson"
    path.write_text(text if text is not None else json.dumps(doc))
    try:
        fp = read_footprints(str(path))
    except MapError as exc:
        assert str(path) in str(exc)
        return
    for poly in fp.polygons:
        for ring in poly:
            assert np.isfinite(ring).all() and ring.shape[1] == 2


# --------------------------------------------------------------------------------------------- policies
def test_damaged_policy_files_are_refused_by_name(tmp_path):
    from flax import serialization

    from wta_jax.policy import DEFAULT_POLICY, load_policy

    raw = open(DEFAULT_POLICY, "rb").read()
    blob = serialization.msgpack_restore(raw)
    leaf_path = []
    node = blob["params"]
    while isinstance(node, dict):
        key = sorted(node)[0]
        leaf_path.append(key)
        node = node[key]

    def with_leaf(value):
        b = copy.deepcopy(blob)
        node = b["params"]
        for key in leaf_path[:-1]:
            node = node[key]
        node[leaf_path[-1]] = value
        return serialization.msgpack_serialize(b)

    other = copy.deepcopy(blob)
    other["train_config"] = json.dumps({**json.loads(blob["train_config"]), "hidden": 8})
    cases = {"truncated": raw[: len(raw) // 2], "random bytes": os.urandom(2048), "empty": b"",
             "another network's shapes": with_leaf(np.zeros((3, 3), np.float32)),
             "NaN parameter": with_leaf(np.full(np.shape(node), np.nan, np.float32)),
             "config of another width": serialization.msgpack_serialize(other),
             "config not JSON": serialization.msgpack_serialize({**blob, "train_config": "{hidden: 8"})}
    for name, data in cases.items():
        path = tmp_path / f"{name.replace(' ', '_')}.msgpack"
        path.write_bytes(data)
        with pytest.raises(WtaFileError) as exc:
            load_policy(str(path))
        assert str(path) in str(exc.value), name


def test_options_out_of_range_are_refused_before_any_work(tmp_path, capsys):
    out = tmp_path / "x.npz"
    for args, pattern in ((["prep", "--count", "-3"], "--count must be at least 1"),
                          (["prep", "--day", "2"], "--day must be at most 1"),
                          (["plan", "--polish", "nan"], "--polish-seconds-per-scenario must be positive"),
                          (["solve", "--time-limit", "0"], "--seconds-per-scenario must be positive"),
                          (["train", "--lr-start", "-1", "--set", "none.npz"], "--lr-start must be positive"),
                          (["assign", "--samples", "-1"], "--samples must be at least 0")):
        assert wta_main([*args, "--out", str(out)]) == 2, args
        assert pattern in capsys.readouterr().err, args
    assert not out.exists()


def test_size_limits_come_before_loading_the_map(tmp_path, capsys):
    """``--method exact`` on 13 units is refused from the forces file alone: the map named does not exist."""
    with open(os.path.join(ROOT, "examples", "forces_helsinki_metres.json"), encoding="utf-8") as fh:
        doc = json.load(fh)
    doc["units"] = doc["units"] + [{**u, "id": f"{u['id']}-{k}"} for k in range(2) for u in doc["units"][:3]]
    forces = tmp_path / "thirteen.json"
    forces.write_text(json.dumps(doc))
    assert len(doc["units"]) == 13
    assert wta_main(["assign", "--forces", str(forces), "--method", "exact", "--map", str(tmp_path / "none.shp"),
                     "--out", str(tmp_path / "out")]) == 2
    assert "at most 12 units" in capsys.readouterr().err
    assert sorted(os.listdir(tmp_path)) == ["thirteen.json"]


def test_the_compile_journal_tells_a_first_round_cold_from_warm(tmp_path, monkeypatch):
    from wta_jax import compile_cache
    from wta_jax.rounds import COLD_ROUND_FACTOR, FIRST_ROUND_FACTOR, first_round_cost

    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv(compile_cache.ENV, raising=False)
    assert not compile_cache.compiled_before("greedy:a")
    assert first_round_cost(1.0, "greedy:a", "local:a") == FIRST_ROUND_FACTOR  # both compile afresh
    compile_cache.note_compiled("greedy:a")
    compile_cache.note_compiled("greedy:a")  # once in the journal
    assert (tmp_path / compile_cache.JOURNAL).read_text() == "greedy:a\n"
    assert first_round_cost(1.0, "greedy:a", "local:a") == COLD_ROUND_FACTOR  # a cached start, a fresh round
    compile_cache.note_compiled("local:a")
    assert first_round_cost(1.0, "greedy:a", "local:a") == FIRST_ROUND_FACTOR
    monkeypatch.setenv(compile_cache.ENV, "0")  # the cache off: nothing is remembered
    assert not compile_cache.compiled_before("greedy:a")
