"""The plasticity study's pieces (shrink-and-perturb, ReDo, NPE's traced scale, layer normalisation, the
permuted option features) and a quick run of the study itself (``experiments/studies/plasticity.py``): its files, and
that the fresh-network condition draws a new network each round, the same one for the same key."""
from __future__ import annotations

import argparse
import json
import os

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.paper import suite  # noqa: E402
from experiments.studies import plasticity  # noqa: E402
from wta_jax.agents.npe import npe  # noqa: E402
from wta_jax.agents.diagnostics import dormant_layers  # noqa: E402
from wta_jax.agents.resets import PRODUCERS, redo, shrink_perturb  # noqa: E402
from wta_jax.env import OPTION_FEATURES, AssignmentEnv  # noqa: E402
from wta_jax.agents.gsppo import GsppoConfig  # noqa: E402


def _network(zug_env, layer_norm=False, key=0):
    """``(net, params, obs)``: a small network (jitted init: op by op, the orthogonal init is slow) and the
    first observations of three scenarios."""
    p, data = zug_env
    cfg = GsppoConfig(algo="gsppo", hidden=8, num_envs=4, num_steps=8, seq_len=4, num_minibatches=2,
                      layer_norm=layer_norm)
    net = cfg.network()
    env = AssignmentEnv(p, data)
    _, obs = jax.jit(jax.vmap(env.reset_to))(jnp.arange(3))
    params = jax.jit(net.init)(jax.random.PRNGKey(key), net.initial_carry(3), obs, jnp.ones((3,), bool))
    return net, params, obs


@pytest.fixture(scope="module")
def nets(zug_env):
    return {"plain": _network(zug_env), "other_draw": _network(zug_env, key=1),
            "layernorm": _network(zug_env, layer_norm=True)}


def _intermediates(net, params, obs):
    return jax.jit(lambda prm: net.apply(prm, net.initial_carry(3), obs, jnp.ones((3,), bool),
                                         mutable=["intermediates"])[1]["intermediates"])(params)


def test_shrink_perturb_and_npe_scale(nets):
    _, params, _ = nets["plain"]
    _, fresh, _ = nets["other_draw"]
    sp = shrink_perturb(params, fresh)
    for a, b, c in zip(*(jax.tree_util.tree_leaves(t) for t in (params, fresh, sp))):
        np.testing.assert_allclose(c, 0.4 * a + 0.1 * b, rtol=1e-6, atol=1e-7)
    betas = {"encoder": 1e-3, "policy": 1e-3, "value": 1e-3}
    same = npe(params, fresh, betas, jnp.float32(0.0))
    assert all(np.array_equal(a, b) for a, b in zip(jax.tree_util.tree_leaves(params), jax.tree_util.tree_leaves(same)))
    scaled = npe(params, fresh, betas, 10.0)
    direct = npe(params, fresh, {g: 1e-2 for g in betas})
    for a, b in zip(jax.tree_util.tree_leaves(scaled), jax.tree_util.tree_leaves(direct)):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)


def test_redo_redraws_exactly_the_dormant_units(nets):
    net, params, obs = nets["plain"]
    _, fresh, _ = nets["other_draw"]
    # Kill units 0 and 3 of the unit embedding: a large negative bias, so ReLU never fires.
    dense = params["params"]["encoder"]["unit"]["Dense_0"]
    killed = {**params, "params": {**params["params"], "encoder": {**params["params"]["encoder"], "unit": {
        "Dense_0": {"kernel": dense["kernel"], "bias": dense["bias"].at[jnp.array([0, 3])].set(-1e3)}}}}}
    inter = _intermediates(net, killed, obs)
    dormant = dormant_layers(inter, obs)
    assert dormant["unit"][0] and dormant["unit"][3]
    new, share = jax.jit(lambda k, f, i: redo(k, f, i, obs))(killed, fresh, inter)
    got = new["params"]["encoder"]["unit"]["Dense_0"]
    want = fresh["params"]["encoder"]["unit"]["Dense_0"]
    units = np.asarray(dormant["unit"])
    np.testing.assert_array_equal(np.asarray(got["kernel"])[:, units], np.asarray(want["kernel"])[:, units])
    np.testing.assert_array_equal(np.asarray(got["kernel"])[:, ~units], np.asarray(dense["kernel"])[:, ~units])
    np.testing.assert_array_equal(np.asarray(got["bias"])[units], np.asarray(want["bias"])[units])
    total = sum(int(v.size) for k, v in dormant.items() if k != "context")
    assert float(share) == pytest.approx(sum(int(v.sum()) for k, v in dormant.items() if k != "context") / total)
    # A layer with no dormant unit is left as it was; the GRU is never touched.
    for name, units in dormant.items():
        if name != "context" and not bool(units.any()):
            for path in PRODUCERS[name]:
                if _subtree(killed["params"], path) is not None:
                    chex.assert_trees_all_equal(_subtree(killed["params"], path), _subtree(new["params"], path))
    chex.assert_trees_all_equal(killed["params"]["encoder"]["ehr"], new["params"]["encoder"]["ehr"])


def _subtree(tree, path):
    for part in path:
        if part not in tree:
            return None
        tree = tree[part]
    return tree


def test_layer_norm_network_and_the_default_tree(nets):
    net, params, obs = nets["layernorm"]
    names = {"/".join(str(getattr(k, "key", k)) for k in path) for path, _ in
             jax.tree_util.tree_flatten_with_path(params)[0]}
    assert any("unit_norm" in n for n in names) and any("scorer_norm" in n for n in names)
    h, logits, value = jax.jit(net.apply)(params, net.initial_carry(3), obs, jnp.ones((3,), bool))
    chex.assert_shape(logits, (3, obs.action_mask.shape[-1]))
    chex.assert_tree_all_finite((h, logits, value))
    _, plain, _ = nets["plain"]
    plain_names = {"/".join(str(getattr(k, "key", k)) for k in path) for path, _ in
                   jax.tree_util.tree_flatten_with_path(plain)[0]}
    assert not any("norm" in n.lower() for n in plain_names), "the default network (and the shipped policy) has none"


def test_option_order_permutes_the_option_features(zug_env):
    p, data = zug_env
    order = np.random.default_rng(0).permutation(OPTION_FEATURES)
    first = jax.jit(lambda d: AssignmentEnv(p, d).reset_to(1)[1])
    plain, permuted = first(data), first(data.replace(option_order=jnp.asarray(order)))
    np.testing.assert_array_equal(np.asarray(permuted.options), np.asarray(plain.options)[..., order])
    np.testing.assert_array_equal(np.asarray(permuted.targets), np.asarray(plain.targets))
    np.testing.assert_array_equal(np.asarray(permuted.action_mask), np.asarray(plain.action_mask))


QUICK_CONDITIONS = ("warm", "npe", "shrink_perturb", "redo")  # one architecture: one set of programs to compile


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    base = tmp_path_factory.mktemp("plasticity")
    args = ["--budget", "quick", "--runs", str(base / "runs"), "--results", str(base / "results")]
    yield plasticity.main([*args, "--conditions", *QUICK_CONDITIONS]), base
    plasticity.programs.cache_clear()  # the compiled programs are not needed by later modules
    jax.clear_caches()


@pytest.mark.slow
def test_quick_study_files_and_schema(quick):
    doc, base = quick
    study = plasticity.STUDIES["quick"]
    for name in ("plasticity.json", "plasticity.md", "plasticity.png", "plasticity_diagnostics.png",
                 "plasticity_curves.png"):
        assert (base / "results" / name).stat().st_size > 0
    on_disk = json.loads((base / "results" / "plasticity.json").read_text())
    assert [r["kind"] for r in on_disk["rounds"]] == list(plasticity.KINDS)[:study.rounds]
    names = ["fresh", *QUICK_CONDITIONS]
    assert [c["name"] for c in on_disk["conditions"]] == names
    for r in on_disk["rounds"]:
        for n in names:
            c = r["conditions"][n]
            assert len(c["gap"]) == len(c["feasible"]) == study.seeds
            assert np.all(np.isfinite(c["gap"])) and min(c["gap"]) >= -1e-5, "no plan beats the exact optimum"
            assert len(c["curve"]) == study.updates
            assert all(np.isfinite(v) for k, v in c["end"].items() if not k.startswith("dormant_context"))
    an = on_disk["analysis"]
    np.testing.assert_allclose(an["fresh"]["difference"]["mean"], 0.0, atol=1e-12)
    for n in names:
        assert np.all(np.asarray(an[n]["difference"]["lo"]) <= np.asarray(an[n]["difference"]["hi"]) + 1e-12)
    assert on_disk["script_seconds"] > 0 and on_disk["versions"]["jax"]
    # A rerun after an interruption keeps the rounds done and repeats the rest from the networks kept: the
    # same results as the uninterrupted run.
    conditions = tuple(c for c in plasticity.CONDITIONS if c.name in names)
    kept = [json.loads((base / "runs" / "plasticity" / f"round_{r:02d}.json").read_text()) for r in range(study.rounds)]
    os.remove(base / "runs" / "plasticity" / f"round_{study.rounds - 1:02d}.json")
    again = plasticity.run(study, suite.budget_of(_args(base)), conditions, progress=False)
    assert again["rounds"][:-1] == kept[:-1]
    for n in names:
        for key in ("gap", "feasible", "curve"):
            np.testing.assert_allclose(again["rounds"][-1]["conditions"][n][key], kept[-1]["conditions"][n][key],
                                       rtol=1e-6, equal_nan=True)


def _args(base):
    return argparse.Namespace(budget="quick", runs=str(base / "runs"), results=str(base / "results"))


@pytest.mark.slow
def test_fresh_condition_draws_a_new_network_each_round(quick):
    _, base = quick
    from wta_jax.params import Params

    study = plasticity.STUDIES["quick"]
    budget = suite.budget_of(_args(base))
    rounds = plasticity.schedule(2)
    data0, _, _, beta0 = plasticity.load_task(rounds[0], study, os.path.join(suite.sets_folder(budget), "plasticity"))
    data1, _, _, beta1 = plasticity.load_task(rounds[1], study, os.path.join(suite.sets_folder(budget), "plasticity"))
    prog = plasticity.programs(study, False, Params())  # the quick run's, compiled for its instances
    n = 1 + len(QUICK_CONDITIONS)
    keys0, keys1 = plasticity.instance_keys(study.seeds, n, 0), plasticity.instance_keys(study.seeds, n, 1)
    last = prog.start(keys0, data0, jnp.asarray(beta0)).params
    action = jnp.asarray(np.repeat([plasticity.SWITCHES.index("fresh")] + [plasticity.SWITCHES.index("keep")] * (n - 1),
                                   study.seeds))
    a, _ = prog.switch(last, keys1, data1, jnp.asarray(beta1), action)
    b, _ = prog.switch(last, keys1, data1, jnp.asarray(beta1), action)
    chex.assert_trees_all_equal(a.params, b.params)  # the same key: the same draw
    leaves_new = jax.tree_util.tree_leaves(a.params)
    leaves_old = jax.tree_util.tree_leaves(last)
    fresh_rows = slice(0, study.seeds)
    kept_rows = slice(study.seeds, n * study.seeds)
    assert all(not np.allclose(n[fresh_rows], o[fresh_rows]) for n, o in zip(leaves_new, leaves_old)
               if np.asarray(o[fresh_rows]).std() > 0), "a fresh network differs from the last round's"
    assert all(np.array_equal(n[kept_rows], o[kept_rows]) for n, o in zip(leaves_new, leaves_old))
    # Seed s draws the same network in every condition of the round (paired), and seeds differ.
    first = jax.tree_util.tree_leaves(prog.start(keys1, data1, jnp.asarray(beta1)).params)
    assert all(np.array_equal(f[0], f[study.seeds]) for f in first)
    assert any(not np.array_equal(f[0], f[1]) for f in first)
