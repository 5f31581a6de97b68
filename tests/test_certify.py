"""The certifying solver (``highs``): the programme is the cost exactly, the bounds are sound, the plans agree
with the exact solver and with brute force, warm starts are kept, and the command writes its certificates."""
from __future__ import annotations

import json

import jax.numpy as jnp
import numpy as np
import pytest

from test_solvers import brute_force, zh_scenarios
from wta_jax.cli import main as wta_main
from wta_jax.env import make_env_data
from wta_jax.model import cost_set, scenarios_from_set
from wta_jax.params import Params
from wta_jax.solvers import _numpy_scenario, solve
from wta_jax.solvers.certify import certify
from wta_jax.solvers.groups import group_cost, price, problem
from wta_jax.solvers.mip import build, plan_values, satisfies, solve_mip


def one_cost(env_data, p, s, target, path) -> tuple[float, bool]:
    n = env_data.num_scenarios
    f = cost_set(env_data.scen, env_data.der, p, jnp.asarray(np.tile(target, (n, 1))),
                 jnp.asarray(np.tile(path, (n, 1))))
    return float(f.J[s]), bool(f.feasible[s])


@pytest.fixture(scope="module")
def s1_real(zug_ctx, params):
    """Four s1 scenarios on the Zug map (6 paths per pair), their environment data and exact optima."""
    from wta_jax.preprocessing.scenarios import generate_set

    data = generate_set(zug_ctx, "s1", 4, 31, params, paths=6, progress=False)
    p = Params()
    env_data = make_env_data(scenarios_from_set(data), p)
    return p, env_data, solve("exact", p, env_data)


@pytest.mark.parametrize("z_min", [1.0, 0.8])
def test_highs_equals_brute_force_and_its_bound_never_exceeds_the_optimum(z_min):
    """On tiny random scenarios (every plan enumerated), z_min < 1 included (the excess then has its own
    variables): the plan is optimal, the bound is at most the optimum, infeasibility is proven."""
    data = zh_scenarios(4, 5)
    p = Params(z_min=z_min)
    best, env_data = brute_force(data, p)
    res = solve("highs", p, env_data, time_limit=10.0)
    assert np.isfinite(best).sum() >= 3
    for s in range(len(best)):
        if np.isfinite(best[s]):
            J, feasible = one_cost(env_data, p, s, res.target[s], res.path[s])
            assert feasible and J == pytest.approx(best[s], rel=1e-6, abs=1e-7)
            assert res.bound[s] <= best[s]
            assert J / res.bound[s] - 1 <= 1e-5  # proven optimal
        else:
            assert not res.found[s] and res.bound[s] == np.inf


def test_the_programme_values_every_plan_at_its_cost(s1_real):
    """At every integer point the programme's objective is J: for the exact optimum, the greedy plan and random
    feasible plans of real scenarios, the columns a plan implies satisfy every row and price it at its J."""
    from wta_jax.solvers.search import greedy_set

    p, env_data, exact = s1_real
    gt, gq = (np.asarray(a) for a in greedy_set(p, env_data, jnp.arange(env_data.num_scenarios), True))
    rng = np.random.default_rng(0)
    checked = 0
    for s in range(env_data.num_scenarios):
        d = _numpy_scenario(env_data, s)
        model = build(d, p)
        plans = [(exact.target[s], exact.path[s]), (gt[s], gq[s])]
        allowed = np.argwhere(d["allowed"])
        for _ in range(200):  # random plans: each unit to a random allowed option or reserve
            t, q = np.full(len(d["Z"]), -1), np.zeros(len(d["Z"]), np.int64)
            for i in range(len(t)):
                mine = allowed[allowed[:, 0] == i]
                if len(mine) and rng.random() < 0.8:
                    _, t[i], q[i] = mine[rng.integers(len(mine))]
            plans.append((t, q))
        for t, q in plans:
            J, feasible = one_cost(env_data, p, s, t, q)
            v = plan_values(model, d, p, t, q)
            if not feasible or v is None:  # a dominated path: the programme has only the better one
                continue
            assert satisfies(model, v)
            assert model.cost @ v + model.offset == pytest.approx(J, rel=1e-6, abs=1e-7)
            checked += 1
    assert checked >= 8


def test_highs_agrees_with_the_exact_solver_and_bounds_soundly(s1_real):
    p, env_data, exact = s1_real
    res = solve("highs", p, env_data, time_limit=20.0)
    for s in range(env_data.num_scenarios):
        if not exact.found[s]:
            continue
        J, feasible = one_cost(env_data, p, s, res.target[s], res.path[s])
        assert feasible and J == pytest.approx(exact.optimum[s], rel=1e-6)
        assert res.bound[s] <= exact.optimum[s]
        d = _numpy_scenario(env_data, s)
        mip = solve_mip(d, p, 20.0)  # the compact programme alone
        assert mip.bound <= exact.optimum[s] and mip.objective == pytest.approx(exact.optimum[s], rel=1e-6)


def test_pricing_is_exact_on_the_exact_grid_and_lower_on_a_coarse_one(s1_real):
    """Pricing against every group (every subset of units, each costed exactly): for random unit prices, the
    exact grid's minimum is the least reduced cost of any group, a coarse grid's is never above it, and the
    optimum's groups cost exactly their share of J*."""
    import itertools

    p, env_data, exact = s1_real
    rng = np.random.default_rng(0)
    for s in range(2):
        d = _numpy_scenario(env_data, s)
        fine, coarse = problem(d, p, 1 << 30, 1 << 30), problem(d, p, 3, 2)
        pi = np.zeros(fine.n)
        pi[fine.units] = -rng.uniform(0.0, 0.05, len(fine.units))
        for td, tc in zip(fine.targets, coarse.targets):
            reach = np.unique(td.opt_unit)
            every = min(group_cost(fine, td, np.asarray(g))[0] - pi[list(g)].sum()
                        for n in range(1, len(reach) + 1) for g in itertools.combinations(reach, n))
            assert price(fine, td, pi)[0] == pytest.approx(every, rel=1e-9, abs=1e-12)
            assert price(coarse, tc, pi)[0] <= every + 1e-12
        if exact.found[s]:
            total = sum(group_cost(fine, td, np.flatnonzero(exact.target[s] == td.j))[0] for td in fine.targets)
            assert total == pytest.approx(exact.optimum[s], rel=1e-6)


def test_branch_and_price_closes_a_gap_the_relaxation_leaves():
    """On tiny random scenarios where the set-partitioning relaxation is not integral, branching still ends at
    the brute-force optimum with the tree searched to the end."""
    from wta_jax.solvers.branch import branch_and_price

    data = zh_scenarios(4, 9, count=8)
    p = Params()
    best, env_data = brute_force(data, p)
    closed = 0
    for s in range(len(best)):
        r = branch_and_price(_numpy_scenario(env_data, s), p, 20.0)
        if not np.isfinite(best[s]):
            assert r is None or r.bound == np.inf
            continue
        assert r.closed and r.value == pytest.approx(best[s], rel=1e-6, abs=1e-7) and r.bound <= best[s] * (1 + 1e-6)
        closed += r.nodes > 1
    assert np.isfinite(best).sum() >= 4 and closed >= 1  # at least one scenario needed branching


def test_a_warm_start_is_kept_and_certified(s1_real):
    """With no time to search, the plan returned is the start (never worse), and the bound certifies it."""
    p, env_data, exact = s1_real
    from wta_jax.solvers.search import greedy_set

    gt, gq = (np.asarray(a) for a in greedy_set(p, env_data, jnp.arange(env_data.num_scenarios), True))
    s = int(np.flatnonzero(exact.found)[0])
    d = _numpy_scenario(env_data, s)
    J0, feasible = one_cost(env_data, p, s, gt[s], gq[s])
    assert feasible
    c = certify(d, p, 0.01, [(gt[s], gq[s])])
    J, ok = one_cost(env_data, p, s, c.target, c.path)
    assert ok and J <= J0 + 1e-7 and c.bound <= exact.optimum[s]


def test_an_unreachable_target_is_proven_to_have_no_plan(s1_real):
    p, env_data, _ = s1_real
    d = dict(_numpy_scenario(env_data, 0))
    d["allowed"] = d["allowed"].copy()
    d["allowed"][:, 0] = False
    c = certify(d, p, 5.0)
    assert c.infeasible and not c.found and np.all(c.target == -1)


def test_solve_cli_writes_certified_plans_and_takes_a_start(tmp_path, zug_set, capsys):
    from wta_jax.preprocessing.scenarios import write_set

    set_path = str(tmp_path / "set.npz")
    write_set(set_path, zug_set)
    start = str(tmp_path / "start.json")
    assert wta_main(["solve", "--set", set_path, "--method", "greedy", "--out", start]) == 0
    out = str(tmp_path / "plans.json")
    assert wta_main(["solve", "--set", set_path, "--method", "highs", "--seconds-per-scenario", "5",
                     "--start", start, "--out", out]) == 0
    printed = capsys.readouterr().out
    assert "proven optimal 3 of 3" in printed
    plans = json.load(open(out))
    assert len(plans) == 3 and all(pl["optimal"] and pl["bound"] <= pl["J"] for pl in plans)
    from wta_jax.io import load_plans, plans_to_arrays, set_params

    p = set_params(zug_set)
    env_data = make_env_data(scenarios_from_set(zug_set), p)
    f = cost_set(env_data.scen, env_data.der, p, *(jnp.asarray(a) for a in plans_to_arrays(load_plans(start), zug_set)))
    assert all(pl["J"] <= J + 1e-7 for pl, J in zip(plans, np.asarray(f.J)))  # never worse than the start
    assert all(pl["gap"] == pytest.approx(pl["J"] / pl["bound"] - 1) for pl in plans)
    with pytest.raises(SystemExit, match="--start is for --method highs"):
        wta_main(["solve", "--set", set_path, "--method", "local", "--start", start, "--out", out])
    policy_plans = str(tmp_path / "policy.json")
    assert wta_main(["plan", "--set", set_path, "--certify-seconds-per-scenario", "5", "--out", policy_plans]) == 0
    assert "highs: proven optimal 3 of 3" in capsys.readouterr().out
    certified = json.load(open(policy_plans))
    assert [pl["J"] for pl in certified] == pytest.approx([pl["J"] for pl in plans], rel=1e-6)  # both the optima


def test_a_coarse_final_grid_keeps_the_tree_bound_below_the_optimum():
    """With pricing on a rounded grid to the end (as above 25 units), column generation can stall on a plan
    that is not optimal; the node's own (rounded) bound must then still count: on random scenarios the tree's
    bound never exceeds the exact optimum, and a plan it calls closed is the optimum."""
    from wta_jax.solvers.branch import branch_and_price
    from wta_jax.solvers.exact import solve_exact

    p = Params()
    checked = 0
    for seed in range(12):
        rng = np.random.default_rng(seed)
        n, k, L = 7, 2, 4
        ut = rng.permutation(np.resize([0, 1, 2, 3], n))
        Z = np.asarray(p.atk, float)[ut]
        c, web = rng.uniform(1, 10, (n, k, L)), rng.uniform(0, 0.9, (n, k, L))
        m, de = rng.uniform(0, 1, (n, k, L)), rng.uniform(0, 1, (n, k, L))
        d = dict(unit_mask=np.ones(n, bool), target_mask=np.ones(k, bool), unit_type=ut, Z=Z, c=c, web=web, m=m,
                 de=de, allowed=np.ones((n, k, L), bool), target_fp=rng.uniform(0.15, 0.35, k) * Z.sum(),
                 T0=k * c.mean(), M0=k * m.mean(), De0=k * de.mean(), S0=Z.sum())
        exact = solve_exact(d, p)
        if exact is None:
            continue
        r = branch_and_price(d, p, 5.0, grids=((2, 2),))
        assert r.bound <= exact[2] * (1 + 1e-9) + 1e-12
        if r.closed:
            assert r.value == pytest.approx(exact[2], rel=1e-6)
        checked += 1
    assert checked >= 8
