"""Solvers: exact against brute force, heuristics feasible and never better than exact, CLI."""
from __future__ import annotations

import itertools
import types
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from reference import random_scenario_arrays, stack
from wta_jax.cli import main as wta_main
from wta_jax.env import make_env_data
from wta_jax.model import cost_set, scenarios_from_set
from wta_jax.params import Params
from wta_jax.solvers import solve
from wta_jax.solvers.exact import TooLargeError


def every_plan(data, p):
    """``(t, q [P, N], J [S, P], env_data)``: every plan (reserve or any (target, path) per unit) and its ``J``
    in every scenario, ``inf`` where it is infeasible."""
    scen = scenarios_from_set(data)
    env_data = make_env_data(scen, p)
    s, n, k, l = data["path_valid"].shape
    actions = [(-1, 0)] + [(j, q) for j in range(k) for q in range(l)]
    plans = np.array(list(itertools.product(range(len(actions)), repeat=n)))
    t = np.array([[actions[a][0] for a in row] for row in plans])
    q = np.array([[actions[a][1] for a in row] for row in plans])
    every = []
    for si in range(s):
        rep = lambda tree: jax.tree_util.tree_map(lambda x: jnp.repeat(x[si:si + 1], len(plans), 0), tree)  # noqa
        f = cost_set(rep(env_data.scen), rep(env_data.der), p, jnp.asarray(t), jnp.asarray(q))
        every.append(np.where(np.asarray(f.feasible), np.asarray(f.J), np.inf))
    return t, q, np.array(every), env_data


def brute_force(data, p):
    """Least J over feasible plans by enumerating every plan."""
    _, _, J, env_data = every_plan(data, p)
    return J.min(1), env_data


def zh_scenarios(n_units, seed, count=6):
    rng = np.random.default_rng(seed)
    scens = []
    for _ in range(count):
        sc = random_scenario_arrays(rng, n_units, 2, 3)
        sc["unit_type"][:] = rng.permutation(np.resize([0, 1, 2, 3], n_units))  # zh in every instance
        sc["target_fp"] = rng.uniform(1.0, 2.5, size=2)
        scens.append(sc)
    return stack(scens)


@pytest.mark.parametrize("n_units", [3, 4])
def test_exact_equals_brute_force(n_units):
    data = zh_scenarios(n_units, n_units)
    p = Params()
    best, env_data = brute_force(data, p)
    res = solve("exact", p, env_data)
    assert np.any(np.isfinite(best))
    for s in range(len(best)):
        if np.isfinite(best[s]):
            assert res.found[s]
            assert res.optimum[s] == pytest.approx(best[s], rel=1e-5, abs=1e-6)
            f = cost_set(jax.tree_util.tree_map(lambda x: x[s:s + 1], env_data.scen),
                         jax.tree_util.tree_map(lambda x: x[s:s + 1], env_data.der), p,
                         jnp.asarray(res.target[s:s + 1]), jnp.asarray(res.path[s:s + 1]))
            assert bool(f.feasible[0]) and float(f.J[0]) == pytest.approx(best[s], rel=1e-5, abs=1e-6)
        else:
            assert not res.found[s]


def test_exact_with_a_fixed_prefix_is_the_best_completion():
    """``solve_exact(prefix=...)`` equals brute force over the plans that begin with the prefix -- for prefixes
    of 1 and 2 units drawn among every plan (feasible completions or none), reserve prefixes included."""
    from wta_jax.solvers import _numpy_scenario
    from wta_jax.solvers.exact import solve_exact

    data, p = zh_scenarios(4, 7), Params()
    t, q, J, env_data = every_plan(data, p)
    rng = np.random.default_rng(3)
    checked = {True: 0, False: 0}  # prefixes with / without a feasible completion
    for s in range(J.shape[0]):
        d = _numpy_scenario(env_data, s)
        for length in (1, 2):
            for plan in rng.choice(len(t), 12, replace=False):
                pt, pq = t[plan, :length], q[plan, :length]
                if np.any((pt >= 0) & ~d["allowed"][np.arange(length), np.maximum(pt, 0), pq]):
                    continue  # not a legal prefix
                same = np.all(t[:, :length] == pt, 1) & np.all((q[:, :length] == pq) | (pt < 0), 1)
                want = J[s][same].min()
                got = solve_exact(d, p, (pt, pq))
                checked[bool(np.isfinite(want))] += 1
                if not np.isfinite(want):
                    assert got is None
                    continue
                tt, qq, value = got
                np.testing.assert_array_equal(tt[:length], pt)
                np.testing.assert_array_equal(qq[:length][pt >= 0], pq[pt >= 0])
                assert value == pytest.approx(want, rel=1e-5, abs=1e-6)
                f = cost_set(jax.tree_util.tree_map(lambda x: x[s:s + 1], env_data.scen),
                             jax.tree_util.tree_map(lambda x: x[s:s + 1], env_data.der), p,
                             jnp.asarray(tt[None]), jnp.asarray(qq[None]))
                assert bool(f.feasible[0]) and float(f.J[0]) == pytest.approx(want, rel=1e-5, abs=1e-6)
    assert checked[True] >= 20 and checked[False] >= 1, checked
    with pytest.raises(ValueError, match="prefix unit 1 takes target 5 path 0, which is not allowed"):
        solve_exact(_numpy_scenario(env_data, 0), p, (np.array([-1, 5]), np.array([0, 0])))


def test_exact_returns_no_plan_exactly_when_none_is_feasible():
    rng = np.random.default_rng(11)
    scens = [random_scenario_arrays(rng, 3, 2, 3) for _ in range(4)]
    scens[0]["target_fp"] = np.array([50.0, 50.0])  # far more than all units together
    scens[1]["target_fp"] = np.array([0.2, 0.2])  # even the weakest unit exceeds z_max on its own
    scens[1]["unit_type"][:] = 2
    data = stack(scens)
    p = Params()
    best, env_data = brute_force(data, p)
    res = solve("exact", p, env_data)
    assert not np.isfinite(best[0]) and not np.isfinite(best[1])
    np.testing.assert_array_equal(res.found, np.isfinite(best))


def test_exact_refuses_above_12_units():
    rng = np.random.default_rng(0)
    data = stack([random_scenario_arrays(rng, 13, 2, 2)])
    p = Params()
    with pytest.raises(TooLargeError, match="at most 12 units"):
        solve("exact", p, make_env_data(scenarios_from_set(data), p))


@pytest.fixture(scope="module")
def s1_set(zug_ctx, params):
    from wta_jax.preprocessing.scenarios import generate_set
    return generate_set(zug_ctx, "s1", 4, 21, params, paths=6, progress=False)


def test_heuristics_feasible_on_generated_s1_and_never_better_than_exact(s1_set):
    from wta_jax.io import set_params
    p = set_params(s1_set)
    env_data = make_env_data(scenarios_from_set(s1_set), p)
    exact = solve("exact", p, env_data)
    assert exact.found.all()
    for method, kw in (("greedy", {}), ("local", {"steps": 400, "chains": 8}), ("ils", {"chains": 4, "kicks": 4}),
                       ("ga", {"population": 32, "generations": 40})):
        res = solve(method, p, env_data, **kw)
        f = cost_set(env_data.scen, env_data.der, p, jnp.asarray(res.target), jnp.asarray(res.path))
        assert np.asarray(f.feasible).all(), method
        assert np.all(np.asarray(f.J) >= exact.optimum - 1e-5), method


def test_move_figures_equal_a_full_evaluation_of_every_neighbour(zug_set, s1_set):
    """Every single-unit move's J and V from the incremental form equal cost() of the moved plan, on plans
    with units on paths that are not allowed, in a set padded in units and targets."""
    from wta_jax.io import set_params
    from wta_jax.model import cost, move_figures, pad_scenarios, slice_tree
    from wta_jax.solvers.search import decode, encode

    data = pad_scenarios([zug_set, s1_set])  # zug's 4 units, 3 targets padded to 7 and 4
    p = set_params(zug_set)
    env_data = make_env_data(scenarios_from_set(data), p)
    n, k, l = env_data.der.c.shape[1:]
    rng = np.random.default_rng(0)
    assert not np.asarray(env_data.scen.unit_mask)[:len(zug_set["day"])].any(axis=0).all()  # zug's are padded
    moves = jax.jit(lambda s, d, t, q: move_figures(s, d, p, t, q))
    full = jax.jit(jax.vmap(jax.vmap(lambda s, d, t, q: cost(s, d, p, t, q), (None, None, 0, 0)),
                            (None, None, 0, 0)))
    for i in range(env_data.num_scenarios):
        scen, der = slice_tree(env_data.scen, i), slice_tree(env_data.der, i)
        real = np.asarray(scen.unit_mask)
        for _ in range(2):
            action = np.where(real, rng.integers(0, 1 + k * l, n), 0)
            t, q = decode(jnp.asarray(action), l)
            J, V = moves(scen, der, t, q)
            cur = encode(t, q, l)
            every = jnp.arange(1 + k * l)
            tt, qq = jax.vmap(lambda u: jax.vmap(lambda a: decode(cur.at[u].set(a), l))(every))(jnp.arange(n))
            f = full(scen, der, tt, qq)
            np.testing.assert_allclose(np.asarray(J), np.asarray(f.J), rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(np.asarray(V), np.asarray(f.V), rtol=1e-5, atol=1e-6)


def test_iterated_descent_never_worsens_a_plan_and_repeats_with_its_key(zug_env):
    from wta_jax.solvers.search import iterated_set, random_set

    p, env_data = zug_env
    idx = jnp.arange(env_data.num_scenarios)
    t0, q0 = random_set(p, env_data, idx, jax.random.PRNGKey(1), 1)
    f0 = cost_set(env_data.scen, env_data.der, p, t0, q0)
    t, q = iterated_set(p, env_data, idx, t0, q0, jax.random.PRNGKey(2), 4, 6)
    f = cost_set(env_data.scen, env_data.der, p, t, q)
    assert np.all(np.asarray(f.feasible) >= np.asarray(f0.feasible))
    both = np.asarray(f.feasible) & np.asarray(f0.feasible)
    assert np.all(np.asarray(f.J)[both] <= np.asarray(f0.J)[both] + 1e-6)
    assigned = np.asarray(t) >= 0
    allowed = np.asarray(env_data.der.allowed)
    s_i, u_i = np.nonzero(assigned)
    assert allowed[s_i, u_i, np.asarray(t)[assigned], np.asarray(q)[assigned]].all()  # only legal moves
    t2, q2 = iterated_set(p, env_data, idx, t0, q0, jax.random.PRNGKey(2), 4, 6)
    np.testing.assert_array_equal(np.asarray(t), np.asarray(t2))
    np.testing.assert_array_equal(np.asarray(q), np.asarray(q2))


def test_heuristics_run_at_least_one_round_and_more_only_while_time_is_left(zug_env, monkeypatch):
    import wta_jax.rounds as rounds

    p, env_data = zug_env
    kw = {"chains": 4, "steps": 40}
    one = solve("local", p, env_data, **kw)
    # A budget shorter than a round: exactly the one round a run without a limit does (the same keys).
    short = solve("local", p, env_data, time_limit=1e-9, **kw)
    np.testing.assert_array_equal(one.target, short.target)
    np.testing.assert_array_equal(one.path, short.path)
    # The rounds' clock moves a second per reading: every round seems to take a second, so a batch given
    # 4.5 s runs 2 rounds (start 0; round 1 from 1 to 2; at 3, 1.5 s left > 1; round 2 from 4 to 5; at 6 none).
    clock = iter(range(10_000))
    monkeypatch.setattr(rounds, "time", types.SimpleNamespace(perf_counter=lambda: float(next(clock))))
    counted = []
    real = rounds.jax.block_until_ready
    monkeypatch.setattr(rounds.jax, "block_until_ready", lambda x: counted.append(1) or real(x))
    longer = solve("local", p, env_data, time_limit=4.5 / env_data.num_scenarios, **kw)
    assert len(counted) == 2
    j1 = cost_set(env_data.scen, env_data.der, p, jnp.asarray(one.target), jnp.asarray(one.path)).J
    j2 = cost_set(env_data.scen, env_data.der, p, jnp.asarray(longer.target), jnp.asarray(longer.path)).J
    assert np.all(np.asarray(j2) <= np.asarray(j1) + 1e-6)  # the second round starts from the first's plans


def test_a_wall_clock_limit_shorter_than_the_search_keeps_the_greedy_start(zug_env):
    """wall_clock=True: the time limit counts the greedy start and compilation, and a round of the search starts
    only where it is expected to end in time, so a limit far below one round gives the greedy start plan."""
    p, env_data = zug_env
    start = solve("greedy", p, env_data)
    for method in ("local", "ils", "ga"):
        res = solve(method, p, env_data, time_limit=1e-6, wall_clock=True, chains=4, steps=40, population=8,
                    generations=4, kicks=2)
        np.testing.assert_array_equal(res.target, start.target)
        np.testing.assert_array_equal(res.path, start.path)


def test_random_solver_obeys_masks(zug_env):
    p, env_data = zug_env
    res = solve("random", p, env_data, samples=4)
    allowed = np.asarray(env_data.der.allowed)
    for s in range(len(res.found)):
        for i, (t, q) in enumerate(zip(res.target[s], res.path[s])):
            if t >= 0:
                assert allowed[s, i, t, q]


def test_solve_and_eval_cli(tmp_path, zug_set, capsys):
    from wta_jax.preprocessing.scenarios import write_set
    set_path = tmp_path / "s.npz"
    write_set(str(set_path), zug_set)
    plans = tmp_path / "p.json"
    assert wta_main(["solve", "--set", str(set_path), "--method", "exact", "--out", str(plans)]) == 0
    capsys.readouterr()
    assert wta_main(["eval", "--set", str(set_path), "--plans", str(plans), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert len(doc["scenarios"]) == 3 and doc["summary"]["feasible_share"] == 1.0
    assert set(doc["scenarios"][0]) == {"J", "T", "M", "S", "De", "V", "feasible", "path_length", "makespan"}
    bad = json.loads(plans.read_text())
    bad[1]["target"][0] = 99
    plans.write_text(json.dumps(bad))
    assert wta_main(["eval", "--set", str(set_path), "--plans", str(plans)]) == 2
    assert "scenario 1, unit 0: target 99 out of range" in capsys.readouterr().err
