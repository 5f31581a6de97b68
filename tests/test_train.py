"""GSPPO training: learning, NPE, EHR resets, masks, resume, export, variants, a seed a device."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wta_jax.env import AssignmentEnv, make_env_data
from wta_jax.io import set_params
from wta_jax.model import cost_set, scenarios_from_set
from wta_jax.agents.networks import sequence_pass
from wta_jax.agents.npe import npe
from wta_jax.plan import SAMPLING, plan_set, sample_action
from wta_jax.policy import Policy, export_policy, load_policy
from wta_jax.training.driver import Trainer, resolve_updates, train_run
from wta_jax.agents.gsppo import GsppoConfig, make_parts

from tiny import CHUNK, SEEDS, SHARED, TINY  # one program for learning, resume, a given start, seeds


@pytest.fixture(scope="module")
def small(zug_set):
    p = set_params(zug_set)
    return p, make_env_data(scenarios_from_set(zug_set), p)


def greedy_mean_J(cfg, params, p, data):
    t, q = plan_set(Policy(cfg, params), p, data, samples=0, guard=False)  # the policy's own choices
    return float(np.mean(cost_set(data.scen, data.der, p, jnp.asarray(t), jnp.asarray(q)).J))


def seed_params(runner, s: int):
    return jax.tree_util.tree_map(lambda x: x[s], runner.params)


@pytest.mark.slow
def test_tiny_training_improves_mean_return(small):
    p, data = small
    trainer = Trainer(SHARED, p, data, seeds=SEEDS, chunk=CHUNK)
    runner = trainer.init()
    before = [greedy_mean_J(SHARED, seed_params(runner, s), p, data) for s in range(SEEDS)]
    chunks = []
    for _ in range(SHARED.updates // CHUNK):
        runner, m = trainer.run_chunk(runner)
        chunks.append(m)
    metrics = {k: np.concatenate([np.asarray(m[k]) for m in chunks], 1) for k in chunks[0]}
    chex.assert_shape(metrics["mean_return"], (SEEDS, SHARED.updates))  # per-update summaries only
    assert np.all(np.isfinite(metrics["value_loss"]))
    assert np.all(np.isnan(metrics["imitation_ce"]))  # no imitation term
    for s in range(SEEDS):
        after = greedy_mean_J(SHARED, seed_params(runner, s), p, data)
        assert after < before[s] - 0.01, (s, before[s], after)
        rets = metrics["mean_return"][s]
        assert rets[-10:].mean() > rets[:10].mean(), s


@pytest.mark.slow
def test_imitation_term_pulls_ppo_towards_the_exact_plans(small):
    from wta_jax.agents.imitation import expert_actions, expert_trajectories, imitation_loss
    from wta_jax.solvers import solve

    p, data = small
    res = solve("exact", p, data)
    cfg = GsppoConfig(updates=20, lr_start=3e-3, lr_end=3e-3, imitation_coef=5.0, **TINY)
    init, update = make_parts(cfg, p)
    with pytest.raises(ValueError, match="exact plans"):  # the set holds none
        jax.eval_shape(update, jax.eval_shape(init, jax.random.PRNGKey(0), data), data)
    env = cfg.policy_env(p, data)
    actions = expert_actions(res.target, res.path, env.L)
    expert = data.replace(expert_action=jnp.asarray(actions))
    traj = expert_trajectories(env, jnp.arange(actions.shape[0]), jnp.asarray(actions))
    runner = jax.jit(init)(jax.random.PRNGKey(0), expert)
    net = cfg.network()
    clone_loss = jax.jit(lambda prm: imitation_loss(net, prm, traj)[1])  # one compile for both calls
    before = float(clone_loss(runner.params)[0])
    runner, metrics = jax.jit(lambda r, d: jax.lax.scan(lambda rr, _: update(rr, d), r, None, cfg.updates))(
        runner, expert)
    after, _, accuracy = clone_loss(runner.params)
    ce = np.asarray(metrics["imitation_ce"])
    assert np.all(np.isfinite(ce)) and ce[-1] < ce[0]
    # Cross-entropy 2.88 -> 1.61, the expert's action greedy at 7 of 12 steps; the same run without the term
    # (imitation_coef 0, checked once) ends at 2.18 and 3 of 12.
    assert float(after) < 0.6 * before and float(accuracy) > 0.5, (before, float(after), float(accuracy))


_INITS = {}


def _params(cfg, key, data, p):
    """``(params, net, obs)``: a new network of ``cfg`` and the first observation of scenario 0. Jitted, one
    program per configuration (op by op, the orthogonal init and the observation took 10-25 s a call)."""
    net = cfg.network()
    if repr((net, p)) not in _INITS:  # the same network for every config that differs in training only
        def first(k, d):
            env = AssignmentEnv(p, d)
            obs = jax.vmap(env.observe)(jax.vmap(env.reset_state)(jnp.arange(1)))
            return net.init(k, net.initial_carry(1), obs, jnp.ones((1,), bool)), obs
        _INITS[repr((net, p))] = jax.jit(first)
    params, obs = _INITS[repr((net, p))](key, data)
    return params, net, obs


def test_npe_beta_zero_is_identity_and_one_is_fresh(small):
    p, data = small
    cfg = GsppoConfig(**TINY)
    params, _, _ = _params(cfg, jax.random.PRNGKey(0), data, p)
    fresh, _, _ = _params(cfg, jax.random.PRNGKey(1), data, p)
    same = npe(params, fresh, {"encoder": 0.0, "policy": 0.0, "value": 0.0})
    chex.assert_trees_all_equal(same, params)
    new = npe(params, fresh, {"encoder": 1.0, "policy": 1.0, "value": 1.0})
    chex.assert_trees_all_close(new, fresh)
    half = npe(params, fresh, {"encoder": 0.0, "policy": 1.0, "value": 0.0})
    chex.assert_trees_all_equal(half["params"]["encoder"], params["params"]["encoder"])
    chex.assert_trees_all_close(half["params"]["policy"], fresh["params"]["policy"])


def test_ehr_state_resets_at_episode_start(small):
    p, data = small
    cfg = GsppoConfig(**TINY)
    params, net, obs = _params(cfg, jax.random.PRNGKey(0), data, p)
    h_random = jax.random.normal(jax.random.PRNGKey(3), (1, cfg.hidden))
    apply = jax.jit(net.apply)
    h1, logits1, v1 = apply(params, h_random, obs, jnp.ones((1,), bool))
    h0, logits0, v0 = apply(params, jnp.zeros((1, cfg.hidden)), obs, jnp.ones((1,), bool))
    chex.assert_trees_all_close((h1, logits1, v1), (h0, logits0, v0))
    h2, logits2, _ = apply(params, h_random, obs, jnp.zeros((1,), bool))
    assert not np.allclose(np.asarray(h2), np.asarray(h0))  # without a reset the history matters


@pytest.mark.parametrize("algo", ["gsppo", "ppo"])
def test_sequence_pass_equals_step_by_step(small, algo):
    """The loss's pass over a sequence (embeddings and heads of all steps at once, only the GRU scanned; no scan
    without the GRU) gives the logits and values of applying the network one step at a time, resets included,
    with the steps stored time-major or one sequence after another."""
    p, data = small
    cfg = GsppoConfig(algo=algo, **TINY)
    env = AssignmentEnv(p, data)
    reset = jax.jit(lambda: jax.vmap(env.reset_state)(jnp.arange(2) % data.num_scenarios))  # jitted: op by op,
    observe = jax.jit(jax.vmap(env.observe))  # these loops took half a minute

    @jax.jit
    def step(states):
        states, _, done, _ = jax.vmap(env.step_state)(states, jnp.ones((2,), jnp.int32))
        return jax.tree_util.tree_map(lambda f, o: jnp.where(done.reshape((-1,) + (1,) * (o.ndim - 1)), f, o),
                                      reset(), states)

    states = reset()
    obs_seq, resets = [], []
    for t in range(2 * env.N):  # two episodes per environment: a reset inside the sequence
        obs_seq.append(observe(states))
        resets.append(jnp.full((2,), t % env.N == 0))
        states = step(states)
    seq = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *obs_seq)
    resets = jnp.stack(resets)
    params, net, _ = _params(cfg, jax.random.PRNGKey(0), data, p)
    h0 = jax.random.normal(jax.random.PRNGKey(4), (2, cfg.hidden))
    h, want_l, want_v = h0, [], []
    apply = jax.jit(net.apply)
    for t in range(resets.shape[0]):
        h, lg, v = apply(params, h, jax.tree_util.tree_map(lambda x: x[t], seq), resets[t])
        want_l.append(lg)
        want_v.append(v)
    logits, value = sequence_pass(net, params, h0, seq, resets)  # the pass imitation uses
    np.testing.assert_allclose(np.asarray(logits), np.asarray(jnp.stack(want_l)), rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(np.asarray(value), np.asarray(jnp.stack(want_v)), rtol=1e-4, atol=1e-4)
    swap = lambda x: jnp.swapaxes(x, 0, 1)  # noqa: E731
    logits_b, value_b = sequence_pass(net, params, h0, jax.tree_util.tree_map(swap, seq), swap(resets),
                                      time_major=False)  # the pass GSPPO's loss uses
    np.testing.assert_allclose(np.asarray(swap(logits_b)), np.asarray(logits), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(swap(value_b)), np.asarray(value), rtol=1e-5, atol=1e-5)


def test_masked_actions_are_never_sampled(small):
    p, data = small
    cfg = GsppoConfig(**TINY)
    params, net, obs = _params(cfg, jax.random.PRNGKey(0), data, p)
    mask = np.array(jax.random.bernoulli(jax.random.PRNGKey(1), 0.3, obs.action_mask.shape))
    mask[:, 0] = True
    obs = obs._replace(action_mask=jnp.asarray(mask))
    _, logits, _ = net.apply(params, net.initial_carry(1), obs, jnp.ones((1,), bool))
    samples = jax.random.categorical(jax.random.PRNGKey(0), logits[0], shape=(20000,))
    assert mask[0][np.asarray(samples)].all() and (~mask[0]).sum() > 5
    many = jnp.repeat(logits, 4000, 0)
    L = obs.options.shape[-2]
    draws = {}
    for sampling in SAMPLING:
        for temperature in (3.0, 1e12):  # even where every legal logit / T is ~0
            drawn = draws[sampling, temperature] = np.asarray(
                sample_action(jax.random.PRNGKey(2), many, L, temperature, sampling))
            assert mask[0][drawn].all(), (sampling, temperature)
            assert len(np.unique(drawn)) > 1
    # "target" sampling: each drawn target by its most likely path; reserve and every target with a legal path
    # get drawn at a high temperature.
    drawn = draws["target", 3.0]
    opt = np.asarray(logits[0, 1:]).reshape(-1, L)
    legal_targets = np.flatnonzero(mask[0, 1:].reshape(-1, L).any(-1))
    assert set(np.unique(np.where(drawn == 0, -1, (drawn - 1) // L))) == {-1, *legal_targets}
    for a in drawn[drawn > 0]:
        assert (a - 1) % L == int(np.argmax(opt[(a - 1) // L]))
    with pytest.raises(ValueError, match="sampling"):
        sample_action(jax.random.PRNGKey(2), many, L, 1.0, "nucleus")
    for sampling in SAMPLING:
        t, q = plan_set(Policy(cfg, params), p, data, samples=32, sampling=sampling)
        allowed = np.asarray(data.der.allowed)
        for s in range(t.shape[0]):
            for i in range(t.shape[1]):
                if t[s, i] >= 0:
                    assert allowed[s, i, t[s, i], q[s, i]]


@pytest.mark.slow
def test_resume_equals_uninterrupted(small, tmp_path):
    p, data = small
    cfg = SHARED
    a, b = str(tmp_path / "a"), str(tmp_path / "b")
    run = dict(seeds=SEEDS, chunk=CHUNK, stream=open(os.devnull, "w"))
    train_run(cfg, p, data, a, **run)
    train_run(cfg, p, data, b, max_chunks=1, **run)  # interrupted
    assert not os.path.exists(os.path.join(b, "params.msgpack"))
    # A run recorded before a configuration field existed resumes (the field counts as its default) ...
    recorded = json.load(open(os.path.join(b, "config.json")))
    del recorded["train_config"]["layer_norm"]
    json.dump(recorded, open(os.path.join(b, "config.json"), "w"))
    interrupted = recorded["elapsed"]  # the wall time up to the checkpoint, kept for the resumed total
    assert interrupted["update"] == CHUNK and interrupted["seconds"] > 0
    train_run(cfg, p, data, b, resume=True, **run)
    resumed = json.load(open(os.path.join(b, "config.json")))
    assert resumed["resumed_at"] == [CHUNK] and "seconds_before_resume_unknown" not in resumed
    assert resumed["summary"]["seconds"] > interrupted["seconds"]  # both calls' time, not the last one's
    pa, pb = load_policy(os.path.join(a, "params.msgpack")), load_policy(os.path.join(b, "params.msgpack"))
    chex.assert_trees_all_equal(pa.params, pb.params)
    with open(os.path.join(a, "metrics.csv")) as fa, open(os.path.join(b, "metrics.csv")) as fb:
        assert fa.read() == fb.read()
    # ... and one recorded with another value of it does not.
    recorded = json.load(open(os.path.join(b, "config.json")))
    recorded["train_config"]["layer_norm"] = True
    json.dump(recorded, open(os.path.join(b, "config.json"), "w"))
    with pytest.raises(ValueError, match="another train_config"):
        train_run(cfg, p, data, b, resume=True, **run)
    meta = json.load(open(os.path.join(a, "config.json")))
    assert meta["train_config"]["updates"] == SHARED.updates and "jax" in meta["versions"]
    assert open(os.path.join(a, "learning_curve.png"), "rb").read(4) == b"\x89PNG"


@pytest.mark.slow
def test_training_starts_from_given_parameters(small, tmp_path, monkeypatch):
    from wta_jax.training import driver

    p, data = small
    cfg = SHARED  # its programs are cached
    start, _, _ = _params(cfg, jax.random.PRNGKey(77), data, p)  # not what seed 0 would draw
    seen = []

    class Stop(Exception):
        pass

    def first_chunk(self, runner):  # what the first chunk would train from, then stop
        seen.append(runner.params)
        raise Stop

    monkeypatch.setattr(driver.Trainer, "run_chunk", first_chunk)
    with pytest.raises(Stop):
        train_run(cfg, p, data, str(tmp_path / "b"), seeds=SEEDS, chunk=CHUNK, stream=open(os.devnull, "w"),
                  init_params=start)
    for s in range(SEEDS):  # every seed starts from it
        chex.assert_trees_all_equal(jax.tree_util.tree_map(lambda x: x[s], seen[0]), start)
    with pytest.raises(Stop):
        train_run(cfg, p, data, str(tmp_path / "c"), seeds=SEEDS, chunk=CHUNK, stream=open(os.devnull, "w"))
    fresh = jax.tree_util.tree_map(lambda x: x[0], seen[1])  # without --init: the config's own new network
    assert not all(np.allclose(a, b) for a, b in zip(jax.tree_util.tree_leaves(fresh), jax.tree_util.tree_leaves(start)))
    # Two seeds get the same start; another network is refused.
    two = jax.tree_util.tree_map(lambda x: jnp.stack([x, 2 * x]), start)
    for s in range(2):
        chex.assert_trees_all_equal(jax.tree_util.tree_map(lambda x: x[s], driver.with_params(two, start)), start)
    wider = jax.tree_util.tree_map(lambda x: jnp.concatenate([x, x], -1), start)
    with pytest.raises(ValueError, match="another network"):
        driver.with_params(two, wider)


def test_resume_without_checkpoint_is_a_clear_error(small, tmp_path):
    p, data = small
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        train_run(GsppoConfig(updates=2, **TINY), p, data, str(tmp_path / "none"), chunk=2, resume=True)
    assert not (tmp_path / "none").exists()  # refused before anything is compiled or written


def test_exported_parameters_reload_and_plan_identically(small, tmp_path):
    p, data = small
    cfg = GsppoConfig(**TINY)
    params, _, _ = _params(cfg, jax.random.PRNGKey(5), data, p)
    f = str(tmp_path / "params.msgpack")
    export_policy(f, cfg, params)
    loaded = load_policy(f)
    assert loaded.config == cfg
    key = jax.random.PRNGKey(9)
    for samples in (0, 8):
        t1, q1 = plan_set(Policy(cfg, params), p, data, samples, key)
        t2, q2 = plan_set(loaded, p, data, samples, key)
        np.testing.assert_array_equal(t1, t2)
        np.testing.assert_array_equal(q1, q2)
    (tmp_path / "junk.msgpack").write_bytes(b"not a policy")
    with pytest.raises(ValueError, match="parameter file"):
        load_policy(str(tmp_path / "junk.msgpack"))
    with pytest.raises(ValueError, match="does not exist"):
        load_policy(str(tmp_path / "missing.msgpack"))
    # A file of an earlier format (its network read another observation) is named as such, not mis-loaded.
    from flax import serialization

    blob = serialization.msgpack_restore(open(f, "rb").read())
    for old in ("v1", "v2"):
        (tmp_path / f"{old}.msgpack").write_bytes(
            serialization.msgpack_serialize({**blob, "format": f"wta-jax-policy-{old}"}))
        with pytest.raises(ValueError, match=f"earlier wta-jax \\(wta-jax-policy-{old}\\).*retrain"):
            load_policy(str(tmp_path / f"{old}.msgpack"))


def test_variants_differ_only_in_configuration(small):
    p, data = small
    trees = {}
    _, _, obs = _params(GsppoConfig(**TINY), jax.random.PRNGKey(0), data, p)
    for algo in ("gsppo", "ppo", "ppo-ehr", "ppo-npe"):
        cfg = GsppoConfig(algo=algo, **TINY)
        net = cfg.network()
        params = jax.eval_shape(net.init, jax.random.PRNGKey(0), net.initial_carry(1), obs, jnp.ones((1,), bool))
        trees[algo] = params["params"]
        assert set(params["params"]) == {"encoder", "policy", "value"}
        assert ("ehr" in params["params"]["encoder"]) == cfg.recurrent
        assert bool(cfg.npe_betas) == (algo in ("gsppo", "ppo-npe"))
    chex.assert_trees_all_equal_shapes(trees["gsppo"], trees["ppo-ehr"])
    chex.assert_trees_all_equal_shapes(trees["ppo"], trees["ppo-npe"])
    chex.assert_trees_all_equal_shapes(trees["gsppo"]["policy"], trees["ppo"]["policy"])


@pytest.mark.slow
def test_seeds_are_vmapped_and_independent(small):
    p, data = small
    trainer = Trainer(SHARED, p, data, seeds=SEEDS, chunk=CHUNK)
    runner, metrics = trainer.run_chunk(trainer.init())
    chex.assert_shape(metrics["mean_return"], (SEEDS, CHUNK))
    leaf = jax.tree_util.tree_leaves(runner.params)[0]
    assert not np.allclose(np.asarray(leaf[0]), np.asarray(leaf[1]))


SHARD_SCRIPT = r"""
import sys, numpy as np, jax
sys.path.insert(0, sys.argv[1])
from reference import random_scenario_arrays, stack
from wta_jax.env import make_env_data
from wta_jax.model import scenarios_from_set
from wta_jax.params import Params
from wta_jax.training.driver import Trainer
from wta_jax.agents.gsppo import GsppoConfig
assert len(jax.devices()) == 2, jax.devices()
rng = np.random.default_rng(0)
data = stack([random_scenario_arrays(rng, 4, 2, 3) for _ in range(4)])
p = Params()
env_data = make_env_data(scenarios_from_set(data), p)
t = Trainer(GsppoConfig(updates=1, num_envs=16, num_steps=8, seq_len=4, update_epochs=1, num_minibatches=2,
                        hidden=16, diagnostics=False), p, env_data, seeds=2, chunk=1)
assert t.layout == "runs"  # two seeds, two devices: a seed a device
runner = t.init()
for leaf in jax.tree_util.tree_leaves(runner):
    assert leaf.sharding.spec == jax.sharding.PartitionSpec("d"), leaf.sharding
    assert [s.data.shape[0] for s in leaf.addressable_shards] == [1, 1]
runner, m = t.run_chunk(runner)
assert all(x.sharding.spec == jax.sharding.PartitionSpec("d") for x in jax.tree_util.tree_leaves(runner.params))
assert m["value_loss"].shape == (2, 1) and np.isfinite(m["value_loss"]).all() and np.isfinite(m["actor_loss"]).all()
print("OK", runner.h.shape)
"""


@pytest.mark.slow
def test_two_cpu_devices_train_a_seed_each():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    here = os.path.dirname(os.path.abspath(__file__))
    out = subprocess.run([sys.executable, "-c", SHARD_SCRIPT, here], env=env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "OK (2, 16, 16)" in out.stdout


def test_shipped_default_policy_loads_and_plans_legal_assignments(small):
    """checkpoints/default/params.msgpack (the default run, kept in git) plans a set of other sizes and map."""
    p, data = small
    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "checkpoints", "default",
                        "params.msgpack")
    policy = load_policy(path)
    assert policy.config.train_lam == 0.0  # trained with the set's lam
    assert policy.config.train_cover == GsppoConfig().train_cover  # and the default cover penalty
    t, q = plan_set(policy, p, data, samples=0)
    chex.assert_shape(t, (data.num_scenarios, data.scen.path_valid.shape[1]))
    allowed = np.asarray(data.der.allowed)
    for s in range(data.num_scenarios):
        for i in range(t.shape[1]):
            if t[s, i] >= 0:
                assert allowed[s, i, t[s, i], q[s, i]], (s, i)
    f = cost_set(data.scen, data.der, p, jnp.asarray(t), jnp.asarray(q))
    assert np.all(np.isfinite(np.asarray(f.J)))


def test_plan_cli_with_the_shipped_policy_and_temperature(zug_set, tmp_path, capsys):
    from wta_jax.preprocessing.scenarios import write_set
    from wta_jax.cli import main as wta_main

    set_path = tmp_path / "z.npz"
    write_set(str(set_path), zug_set)
    out = tmp_path / "plans.json"
    assert wta_main(["plan", "--set", str(set_path), "--samples", "4", "--temperature", "5.0",
                     "--out", str(out)]) == 0
    assert len(json.loads(out.read_text())) == zug_set["unit_type"].shape[0]
    assert wta_main(["plan", "--set", str(set_path), "--samples", "4", "--sampling", "joint",
                     "--out", str(out)]) == 0
    capsys.readouterr()
    assert wta_main(["plan", "--set", str(set_path), "--samples", "2", "--starts", "2", "--sample-seconds", "0.01",
                     "--out", str(out)]) == 0
    assert "rounds for 0.01 s per scenario" in capsys.readouterr().out
    from wta_jax.cli.plan import Config as PlanConfig
    from wta_jax.plan import SAMPLE_TEMPERATURE

    # The command line's default is the policy's own calibrated temperature, else the library's.
    assert PlanConfig().temperature is None
    assert wta_main(["plan", "--set", str(set_path), "--samples", "2", "--out", str(out)]) == 0
    own = load_policy().temperature or SAMPLE_TEMPERATURE
    assert f"best of 2 samples at T = {own:g}" in capsys.readouterr().out
    import dataclasses

    choices = {f.name: f.metadata["choices"] for f in dataclasses.fields(PlanConfig)}["sampling"]
    assert tuple(choices) == SAMPLING and PlanConfig().sampling == SAMPLING[0]  # and so are its choices
    bad = tmp_path / "bad.json"
    assert wta_main(["plan", "--set", str(set_path), "--temperature", "0", "--out", str(bad)]) == 2
    assert "--temperature must be positive" in capsys.readouterr().err
    with pytest.raises(ValueError, match="temperature must be positive"):  # the library refuses it too
        plan_set(load_policy(os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                          "checkpoints", "default", "params.msgpack")),
                 set_params(zug_set), make_env_data(scenarios_from_set(zug_set), set_params(zug_set)), 4,
                 temperature=-1.0)
    assert not bad.exists()


def test_env_steps_resolve_to_equal_steps_where_a_chunk_length_allows():
    from wta_jax.agents.rainbow import RainbowConfig

    def resolved(env_steps, n_units, chunk=10):
        cfg, length = resolve_updates(RainbowConfig(num_envs=256, env_steps=env_steps), n_units, chunk)
        return cfg.updates, length, cfg.updates * 256 * n_units

    assert resolved(286_720, 10) == (112, 8, 286_720)  # s2: 14 chunks of 8, not 12 of 10 (307,200 steps)
    assert resolved(573_440, 7) == (320, 10, 573_440)  # a multiple of the chunk: unchanged
    assert resolved(256 * 10 * 113, 10) == (120, 10, 256 * 10 * 120)  # 113 updates: no divisor from 5 to 10
    assert resolved(256 * 7 * 3, 7) == (3, 3, 256 * 7 * 3)  # fewer updates than a chunk: one chunk of them
    cfg = RainbowConfig(updates=40)
    assert resolve_updates(cfg, 7, 10) == (cfg, 10)  # no env_steps: the updates as given


@pytest.mark.slow
def test_training_stops_on_non_finite_values_and_keeps_nothing_of_them(small, tmp_path):
    import jax

    from wta_jax.agents.gsppo import make_parts
    from wta_jax.training.driver import TrainingDiverged

    p, data = small
    init, _ = make_parts(SHARED, p)
    fresh = init(jax.random.PRNGKey(0), data).params
    poisoned = jax.tree_util.tree_map(lambda x: x * np.nan, fresh)
    out = tmp_path / "run"
    with pytest.raises(TrainingDiverged, match=r"(loss is nan at update \d+ of seed \d|seed \d are non-finite)"):
        train_run(SHARED, p, data, str(out), seeds=SEEDS, chunk=CHUNK, init_params=poisoned,
                  stream=open(os.devnull, "w"))  # the program of this file's other SHARED runs
    assert not (out / "params.msgpack").exists() and not (out / "ckpt").exists()
    assert "non-finite" in json.loads((out / "config.json").read_text())["stopped"]


@pytest.mark.slow
def test_resume_falls_back_from_a_damaged_checkpoint(small, tmp_path, capsys):
    p, data = small
    run = dict(seeds=SEEDS, chunk=CHUNK, stream=sys.stderr)
    a, b = tmp_path / "a", tmp_path / "b"
    train_run(SHARED, p, data, str(a), **run)
    train_run(SHARED, p, data, str(b), **run)
    last = b / "ckpt" / str(SHARED.updates)
    for folder, _, files in os.walk(last):  # the newest checkpoint damaged on disk
        for name in files:
            with open(os.path.join(folder, name), "wb") as fh:
                fh.write(b"\0garbage")
    capsys.readouterr()
    train_run(SHARED, p, data, str(b), resume=True, **run)
    err = capsys.readouterr().err
    assert f"update {SHARED.updates}" in err and f"going on from the one at update {SHARED.updates - CHUNK}" in err
    chex.assert_trees_all_equal(load_policy(str(a / "params.msgpack")).params,
                                load_policy(str(b / "params.msgpack")).params)
