"""A plan as a record and in words: every figure of docs/model.md section 4, its groups, and its units' paths.

:func:`plan_record` turns one scenario's plan into a JSON-ready dict (``plan.json`` of ``wta assign``: it holds
``target`` and ``path`` too, so ``wta eval`` and ``wta render`` read it as a plan file); :func:`plan_markdown`
writes that record as a planner reads a plan ("armor-1, armor-3 and support-2 form one group against T2 ...").
Both read the one definition of the cost (:mod:`wta_jax.model`).

Example:
    >>> rec = plan_record(data, 0, target, path)   # doctest: +SKIP
    >>> print(plan_markdown(rec))                  # doctest: +SKIP
"""
from __future__ import annotations

import functools
from typing import Any, Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from wta_jax.io import entity_ids, set_params
from wta_jax.model import (FEASIBLE_TOL, FIGURE_NAMES, derive, figures_from_groups, figures_to_dicts, group_stats,
                           scenarios_from_set, slice_tree, target_terms)
from wta_jax.params import TYPE_NAMES

PLAN_FORMAT = "wta-jax-plan-v1"
TYPE_LONG = ("command", "logistics", "armored", "support")
COST_PARTS = ("time", "threat", "force", "dynamic", "violation")


def scenario_arrays(data: Mapping[str, np.ndarray], index: int) -> tuple[Any, Any]:
    """``(Scenario, Derived)`` of scenario ``index`` of a set (docs/model.md sections 3 and 7)."""
    scen = slice_tree(scenarios_from_set(data), index)
    return scen, _derive(scen, set_params(data))


_derive = jax.jit(derive, static_argnums=1)


@functools.partial(jax.jit, static_argnums=2)
def _plan_arrays(scen, der, p, target, path):
    """One compiled call for everything :func:`plan_record` reads: figures, groups, per-target terms."""
    g = group_stats(scen, der, target, path)
    return figures_from_groups(scen, der, g, p), g, target_terms(g, scen.target_fp, p)


def plan_record(data: Mapping[str, np.ndarray], index: int, target: Sequence[int], path: Sequence[int],
                extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Everything about the plan ``target, path [N]`` (-1 reserve) of scenario ``index`` as a JSON-ready dict.

    Keys: ``target`` and ``path`` (the plan file format of docs/model.md section 7), ``figures`` (section 4),
    ``cost_parts`` (the weighted terms of ``J``: time, threat, force, dynamic, violation), ``normalisers``,
    ``groups`` (one per target: its units and paths, time, threat, firepower ratio, coverage), ``reserve``
    (unit ids), ``units`` (per unit: type, target, path and the path's metrics) and what ``extra`` adds.
    """
    p = set_params(data)
    scen, der = scenario_arrays(data, index)
    t = jnp.asarray(np.asarray(target, np.int32))
    q = jnp.asarray(np.asarray(path, np.int32))
    fig, g, tt = _plan_arrays(scen, der, p, t, q)
    fig = figures_to_dicts(_batch(fig))[0]
    scen, der, g, tt = jax.device_get((scen, der, g, tt))  # NumPy from here: no device call per element
    units, targets = entity_ids(data, index)
    tgt, pth = np.asarray(target, int), np.asarray(path, int)
    b = p.beta
    parts = {"time": b[0] * fig["T"] / float(der.T0), "threat": b[1] * fig["M"] / float(der.M0),
             "force": b[2] * (1.0 - fig["S"] / float(der.S0)), "dynamic": b[3] * fig["De"] / float(der.De0),
             "violation": p.lam * fig["V"]}
    utype = np.asarray(data["unit_type"][index])
    zs = np.asarray(data["target_fp"][index], float)
    unit_rows = []
    for i in range(len(units)):
        row: dict[str, Any] = {"index": i, "id": units[i], "type": TYPE_NAMES[utype[i]],
                               "firepower": float(der.Z[i]), "target": int(tgt[i]),
                               "target_id": targets[tgt[i]] if tgt[i] >= 0 else None,
                               "path": int(pth[i]) if tgt[i] >= 0 else None}
        if tgt[i] >= 0:
            j, k = tgt[i], pth[i]
            row.update({"allowed": bool(der.allowed[i, j, k]), "dis_m": float(scen.dis[i, j, k]),
                        "c_min": float(der.c[i, j, k]), "m": float(der.m[i, j, k]), "de": float(der.de[i, j, k]),
                        "web": float(der.web[i, j, k]), "Pdes": float(der.Pdes[i, j, k]),
                        "Ele": float(der.Ele[i, j, k]), "cong": float(scen.cong[i, j, k]),
                        "exposed_m": float(scen.exposed[i, j, k]), "danger": float(scen.danger[i, j, k])})
        unit_rows.append(row)
    groups = []
    for j in range(len(targets)):
        members = [i for i in range(len(units)) if tgt[i] == j]
        F, raw = float(tt.F[j]), float(g.raw[j])
        groups.append({
            "target": j, "target_id": targets[j], "Zs": float(zs[j]), "units": [units[i] for i in members],
            "unit_index": members, "paths": [int(pth[i]) for i in members], "time_min": float(tt.t[j]),
            "threat": float(g.Msum[j]), "dynamic": float(g.Desum[j]), "raw_firepower": raw,
            "effective_firepower": F, "firepower_ratio": F / float(zs[j]), "raw_ratio": raw / float(zs[j]),
            "covered": bool(float(tt.V[j]) <= FEASIBLE_TOL),
            "violation": float(tt.V[j])})
    rec: dict[str, Any] = {
        "format": PLAN_FORMAT, "target": [int(x) for x in tgt],
        "path": [int(x) if tx >= 0 else 0 for x, tx in zip(pth, tgt)], "scenario_index": int(index),
        "day": int(data["day"][index]), "figures": fig, "cost_parts": parts,
        "normalisers": {"T0": float(der.T0), "M0": float(der.M0), "S0": float(der.S0), "De0": float(der.De0)},
        "groups": groups, "reserve": [units[i] for i in range(len(units)) if tgt[i] < 0], "units": unit_rows,
        "constants": {"beta": list(p.beta), "lam": p.lam, "z_min": p.z_min, "z_max": p.z_max, "eta": p.eta},
    }
    rec = short_floats(rec)
    rec.update(extra or {})
    return rec


def short_floats(x: Any) -> Any:
    """Floats to 7 significant digits (what float32 holds), so the files read ``863.0667``, not
    ``863.066650390625``."""
    if isinstance(x, float):
        return float(f"{x:.7g}")
    if isinstance(x, dict):
        return {k: short_floats(v) for k, v in x.items()}
    if isinstance(x, list):
        return [short_floats(v) for v in x]
    return x


def _batch(fig):
    """A single plan's figures with a leading axis of one (for :func:`figures_to_dicts`)."""
    return type(fig)(**{name: jnp.asarray(getattr(fig, name))[None] for name in FIGURE_NAMES})


def _names(items: Sequence[str]) -> str:
    items = list(items)
    if len(items) <= 1:
        return "".join(items)
    return ", ".join(items[:-1]) + " and " + items[-1]


def plan_markdown(rec: Mapping[str, Any], title: str = "Plan") -> str:
    """The plan of a :func:`plan_record` in words: verdict, groups, reserve, cost parts."""
    f = rec["figures"]
    by_id = {u["id"]: u for u in rec["units"]}
    lines = [f"# {title}", ""]
    if "method" in rec:
        lines += [f"Made by **{rec['method']}**" + (f" ({rec['method_detail']})" if rec.get("method_detail") else "")
                  + ".", ""]
    if "optimality" in rec:
        lines += [f"**{rec['optimality'][0].upper() + rec['optimality'][1:]}.**", ""]
    verdict = ("**Feasible**: every target is covered (`V = 0`)." if f["feasible"] else
               f"**Infeasible** (`V = {f['V']:.4f}`): not every target is covered within `[z_min Zs, z_max Zs]`; "
               f"short: {', '.join(g['target_id'] for g in rec['groups'] if not g['covered']) or '-'}.")
    lines += [verdict, "",
              f"Cost `J = {f['J']:.4f}`; total time `T = {f['T']:.2f}` min (makespan {f['makespan']:.2f} min), "
              f"threat `M = {f['M']:.4f}`, remaining firepower `S = {f['S']:.2f}`, dynamic impact "
              f"`De = {f['De']:.4f}`, path length {f['path_length']:.0f} m; "
              f"{'day' if rec.get('day', 1) == 1 else 'night'}.", "", "## Groups", ""]
    for g in rec["groups"]:
        if not g["units"]:
            lines.append(f"- **{g['target_id']}** (firepower {g['Zs']:.2f}): no unit assigned, "
                         f"{'covered' if g['covered'] else '**not covered**'}.")
            continue
        legs = []
        for u in g["units"]:  # each unit named once in the whole text
            r = by_id[u]
            legs.append(f"{u} ({r['type']}, path {r['path']}: {r['dis_m']:.0f} m, {r['c_min']:.2f} min, "
                        f"{r['exposed_m']:.0f} m exposed, threat {r['m']:.4f}"
                        + ("" if r["allowed"] else ", **beyond its supply radius**") + ")")
        verb = "goes alone" if len(legs) == 1 else "form one group"
        lines.append(f"- {_names(legs)} {verb} against **{g['target_id']}** (firepower {g['Zs']:.2f}): "
                     f"effective firepower {g['effective_firepower']:.2f} = {g['firepower_ratio']:.2f} x its "
                     f"firepower (raw {g['raw_ratio']:.2f} x), {'covered' if g['covered'] else '**not covered**'}; "
                     f"group time {g['time_min']:.2f} min, threat {g['threat']:.4f}.")
    lines += ["", "## Reserve", "",
              ("- " + _names([f"{u} ({by_id[u]['type']})" for u in rec["reserve"]]) + " stay in reserve."
               if rec["reserve"] else "- No unit stays in reserve."), "", "## Cost parts", "",
              "| part | weighted value |", "| --- | --- |"]
    labels = {"time": "time `beta_1 T / T0`", "threat": "threat `beta_2 M / M0`",
              "force": "force `beta_3 (1 - S / S0)`", "dynamic": "dynamic impact `beta_4 De / De0`",
              "violation": "violation `lam V`"}
    for key in COST_PARTS:
        lines.append(f"| {labels[key]} | {rec['cost_parts'][key]:.4f} |")
    lines.append(f"| **J** | **{f['J']:.4f}** |")
    return "\n".join(lines) + "\n"
