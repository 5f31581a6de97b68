"""``wta export``: a plan of a set as GeoJSON (longitude/latitude where the map's CRS is known)."""
from __future__ import annotations

import argparse
import dataclasses
import sys

from wta_jax.config import _f

PARAMS = False  # whether it takes --param NAME=VALUE (model constants)


@dataclasses.dataclass(frozen=True)
class Config:
    set: str = _f("scenarios.npz", "scenario set (.npz)")
    plans: str = _f("plans.json", "plan file (JSON, one plan per scenario; or a plan.json of wta assign)")
    index: int = _f(0, "scenario index in the set", low=0)
    out: str = _f("plan.geojson", "output GeoJSON: the plan's paths, units and targets")
    candidates: str | None = _f(None, "also write every candidate path of the scenario to this GeoJSON file")


def run(cfg: Config, args: argparse.Namespace) -> int:
    from wta_jax.describe import plan_record
    from wta_jax.geojson import candidates_geojson, plan_geojson, write_geojson
    from wta_jax.io import check_output, load_plans, load_set, plans_to_arrays

    check_output(cfg.out, "GeoJSON")
    data = load_set(cfg.set)
    s = data["path_valid"].shape[0]
    if not 0 <= cfg.index < s:
        raise ValueError(f"--index {cfg.index} out of range 0..{s - 1} of {cfg.set}")
    target, path = plans_to_arrays(load_plans(cfg.plans), data)  # validates every plan against the set
    record = plan_record(data, cfg.index, target[cfg.index], path[cfg.index])
    doc, lonlat = plan_geojson(data, cfg.index, record)
    cand = candidates_geojson(data, cfg.index, record)[0] if cfg.candidates else None
    write_geojson(cfg.out, doc)
    if cand is not None:
        write_geojson(cfg.candidates, cand)
    if not lonlat:
        print("warning: the set's map has no known CRS: coordinates are the map's metres, not longitude/latitude",
              file=sys.stderr)
    print(f"wrote {cfg.out}" + (f" and {cfg.candidates}" if cfg.candidates else "") +
          f": scenario {cfg.index}, {sum(1 for u in record['units'] if u['target'] >= 0)} paths, "
          f"J {record['figures']['J']:.4f}, {'feasible' if record['figures']['feasible'] else 'infeasible'}")
    return 0
