"""The tests' own loop-based NumPy copy of docs/model.md sections 3-4 (the one deliberate second copy)."""
from __future__ import annotations

import math

import numpy as np


def reference_cost(sc: dict, p: dict, target, path) -> dict:
    """Figures of one plan of one scenario, written from docs/model.md line by line with plain loops."""
    ut, fp, day = sc["unit_type"], sc["target_fp"], int(sc["day"])
    valid, dis, cong, exposed, danger = sc["path_valid"], sc["dis"], sc["cong"], sc["exposed"], sc["danger"]
    n, k, l = valid.shape
    lmax = max(dis[i, j, q] for i in range(n) for j in range(k) for q in range(l) if valid[i, j, q])
    lref = max(dis[i, j, 0] for i in range(n) for j in range(k) if valid[i, j, 0])

    def quantities(i, j, q):
        t = ut[i]
        v = p["speed"][t]
        c = dis[i, j, q] / (60 * v) * (1 + cong[i, j, q])
        allowed = bool(valid[i, j, q]) and dis[i, j, q] <= p["supply"][t] * lref
        D, W = exposed[i, j, q] / p["l0_m"], danger[i, j, q]
        im = (p["imp_zh_day"] if day == 1 else p["imp_zh_night"]) if t == 0 else p["imp"][t]
        m = im * D * W / p["dfn"][t]
        web = dis[i, j, q] / (p["d0_m"] + lmax)
        pdes = 1 - math.exp(-D * W)
        if c <= p["t_th_min"]:
            ele = p["k1"] * c
        else:
            ele = p["k1"] * p["t_th_min"] + p["k2"] * (math.exp(min((c - p["t_th_min"]) / p["t_th_min"], 20)) - 1)
        dni = 1.0 if day == 1 else p["dni_night"]
        de = (web / (1 + web) + pdes + ele) / dni
        return dict(c=c, allowed=allowed, m=m, web=web, de=de)

    allq = [quantities(i, j, q) for i in range(n) for j in range(k) for q in range(l) if valid[i, j, q]]
    T0 = k * np.mean([a["c"] for a in allq])
    M0 = k * np.mean([a["m"] for a in allq]) + 1e-9
    De0 = k * np.mean([a["de"] for a in allq])
    Z = [p["atk"][t] for t in ut]
    S0 = sum(Z)
    T = M = De = V = 0.0
    excess = 0.0
    short = 0  # targets short of coverage (what the environment's cover penalty counts)
    reserve = sum(Z[i] for i in range(n) if target[i] < 0)
    makespan = 0.0
    path_length = 0.0
    for i in range(n):
        if target[i] >= 0:
            qi = quantities(i, target[i], path[i])
            path_length += dis[i, target[i], path[i]]
            if not qi["allowed"]:
                V += 1
    for j in range(k):
        group = [i for i in range(n) if target[i] == j]
        bz = sum(1 for i in group if ut[i] == 3)
        hq = sum(1 for i in group if ut[i] == 1)
        zh = sum(1 for i in group if ut[i] == 0)
        qs = [quantities(i, j, path[i]) for i in group]
        t_j = max([q["c"] for q in qs], default=0.0) / (1 + p["bz_gain"] * bz)
        makespan = max(makespan, t_j)
        T += t_j
        M += sum(q["m"] for q in qs)
        De += sum(q["de"] for q in qs)
        raw = sum(Z[i] for i in group)
        gain = 1 - max([q["web"] for q in qs], default=0.0)
        F = raw * (1 + p["hq_gain"] * hq + p["zh_gain"] * gain * zh)
        excess += max(0.0, F - fp[j])
        V += (max(0.0, p["z_min"] * fp[j] - F) + max(0.0, raw - p["z_max"] * fp[j])) / fp[j]
        short += (p["z_min"] * fp[j] - F) / fp[j] > 1e-5
    S = reserve + p["eta"] * excess
    b = p["beta"]
    J = b[0] * T / T0 + b[1] * M / M0 + b[2] * (1 - S / S0) + b[3] * De / De0 + p["lam"] * V
    return dict(J=J, T=T, M=M, S=S, De=De, V=V, feasible=V == 0, path_length=path_length, makespan=makespan,
                short=short)


def random_scenario_arrays(rng: np.random.Generator, n: int, k: int, l: int, day: int | None = None) -> dict:
    """A random scenario's tensors (no map): for cost and solver tests."""
    valid = rng.random((n, k, l)) < 0.8
    valid[:, :, 0] = True
    base = rng.uniform(200, 900, size=(n, k, 1))
    dis = np.sort(base * rng.uniform(1.0, 2.0, size=(n, k, l)), axis=2)
    dis[:, :, 0] = base[:, :, 0]
    unit_type = rng.integers(0, 4, size=n)
    unit_type[0] = 0
    return {
        "unit_type": unit_type, "target_fp": rng.uniform(2, 6, size=k),
        "day": int(rng.integers(2)) if day is None else day, "path_valid": valid,
        "dis": np.where(valid, dis, 0.0), "cong": np.where(valid, rng.uniform(0, 0.6, (n, k, l)), 0.0),
        "exposed": np.where(valid, rng.uniform(0, 300, (n, k, l)), 0.0),
        "danger": np.where(valid, rng.uniform(0, 3, (n, k, l)), 0.0),
    }


def stack(scens: list[dict]) -> dict:
    return {key: np.stack([np.asarray(s[key]) for s in scens]) for key in scens[0]}
