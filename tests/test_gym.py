"""The gymnasium environment: the checker passes, and a masked random rollout is the JAX environment's, step for
step (rewards, masks, final plan and J)."""
from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from wta_jax.env import AssignmentEnv, make_env_data  # noqa: E402
from wta_jax.gym import ENV_ID, WtaAssignmentEnv  # noqa: E402
from wta_jax.io import set_params  # noqa: E402
from wta_jax.model import cost, scenarios_from_set, slice_tree  # noqa: E402


def test_env_checker_passes_without_warnings(zug_set):
    env = gymnasium.make(ENV_ID, scenarios=zug_set)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any checker warning fails the test
        check_env(env.unwrapped)


@pytest.mark.parametrize("cover_penalty", [0.0, 0.5])
def test_masked_random_rollout_equals_the_jax_environment(zug_set, cover_penalty):
    genv = WtaAssignmentEnv(zug_set, cover_penalty=cover_penalty)
    p = set_params(zug_set)
    data = make_env_data(scenarios_from_set(zug_set), p)
    jenv = AssignmentEnv(p, data, cover_penalty=cover_penalty)
    reset_to, step = jax.jit(jenv.reset_to), jax.jit(jenv.step)  # compiled, as every other caller runs it
    rng = np.random.default_rng(3)
    for index in range(data.num_scenarios):
        obs, info = genv.reset(seed=11, options={"index": index})
        assert info["index"] == index
        state, jobs = reset_to(jnp.int32(index))
        done, total, steps = False, 0.0, 0
        while not done:
            mask = genv.action_masks()
            np.testing.assert_array_equal(mask, np.asarray(jobs.action_mask))
            np.testing.assert_array_equal(obs["options"], np.asarray(jobs.options))
            assert obs["J_now"][0] == np.float32(jobs.J_now)
            a = int(rng.choice(np.flatnonzero(mask)))
            obs, r, done, truncated, ginfo = genv.step(a)
            state, jobs, jr, jdone, _ = step(state, jnp.int32(a))
            assert r == float(jr) and done == bool(jdone) and not truncated
            assert not ginfo["illegal_action"]
            total += r
            steps += 1
        assert steps == jenv.N
        assert ginfo["target"] == np.asarray(state.target).tolist() and ginfo["path"] == np.asarray(state.path).tolist()
        scen, der = slice_tree(data.scen, index), slice_tree(data.der, index)
        J = float(cost(scen, der, p, jnp.asarray(ginfo["target"]), jnp.asarray(ginfo["path"])).J)
        assert ginfo["figures"]["J"] == pytest.approx(J, rel=1e-5)
        if cover_penalty == 0.0:  # the return is lam * z_min * K - J (docs/model.md section 5)
            assert total == pytest.approx(p.lam * p.z_min * jenv.K - J, abs=1e-4)


def test_bad_actions_and_steps_after_the_end(zug_set):
    env = WtaAssignmentEnv(zug_set)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="not in Discrete"):
        env.step(env.action_space.n)
    illegal = np.flatnonzero(~env.action_masks())
    if illegal.size:  # taken as reserve, as in the JAX environment, and reported
        _, _, _, _, info = env.step(int(illegal[0]))
        assert info["illegal_action"]
    with pytest.raises(ValueError, match="out of range"):
        env.reset(options={"index": 99})
    # Same seed, same scenario and observation.
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    jax.tree_util.tree_map(np.testing.assert_array_equal, a, b)


def _flat(obs: dict) -> np.ndarray:
    return np.concatenate([np.asarray(obs[f], np.float32).ravel() for f in ("unit", "targets", "options", "later",
                                                                           "reserve", "J_now")])


@pytest.mark.parametrize("flatten", [False, True])
def test_the_vector_door_steps_as_its_single_environments(zug_set, flatten):
    """make_vec_env: every environment of the batch, step for step, is a WtaAssignmentEnv given the same
    scenario and actions (observations, masks, rewards, ends, final figures), across same-step autoresets."""
    from wta_jax.gym import make_vec_env

    n = 3
    venv = make_vec_env(zug_set, n, flatten=flatten)
    singles = [WtaAssignmentEnv(zug_set) for _ in range(n)]
    start = np.array([0, 1, 2]) % venv.num_scenarios
    obs, info = venv.reset(seed=5, options={"index": start})
    sobs = [e.reset(options={"index": int(i)})[0] for e, i in zip(singles, start)]
    rng = np.random.default_rng(1)
    episodes = 0
    for _ in range(3 * singles[0].env.N):
        masks = venv.action_masks()
        for i in range(n):
            np.testing.assert_array_equal(masks[i], singles[i].action_masks())
            got = obs[i] if flatten else _flat({k: v[i] for k, v in obs.items()})
            np.testing.assert_allclose(got, _flat(sobs[i]), rtol=1e-6, atol=1e-6)
        actions = np.array([rng.choice(np.flatnonzero(m)) for m in masks])
        obs, reward, done, truncated, info = venv.step(actions)
        assert not truncated.any()
        for i in range(n):
            o, r, d, _, si = singles[i].step(int(actions[i]))
            assert reward[i] == pytest.approx(r, rel=1e-6, abs=1e-6) and done[i] == d
            if d:
                episodes += 1
                assert info["J"][i] == pytest.approx(si["figures"]["J"], rel=1e-6)
                assert info["feasible"][i] == si["figures"]["feasible"]
                final = info["final_obs"][i] if flatten else _flat({k: v[i] for k, v in info["final_obs"].items()})
                np.testing.assert_allclose(final, _flat(o), rtol=1e-6, atol=1e-6)
                if not flatten:
                    np.testing.assert_array_equal(info["final_obs"]["action_mask"][i], o["action_mask"])
                o, _ = singles[i].reset(options={"index": int(info["next_index"][i])})
            sobs[i] = o
    assert episodes == 3 * n


def test_the_vector_door_refuses_bad_actions(zug_set):
    from wta_jax.gym import make_vec_env

    venv = make_vec_env(zug_set, 2)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros(2, int))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="one per environment"):
        venv.step(np.array([0, venv.single_action_space.n]))
    with pytest.raises(ValueError, match="num_envs"):
        make_vec_env(zug_set, 0)


def test_the_sb3_door_gives_masks_and_terminal_observations(zug_set):
    """make_sb3_vec_env (where stable-baselines3 is installed; it is not a dependency): the VecEnv interface
    MaskablePPO uses -- masks through env_method, autoreset with the terminal observation in infos."""
    pytest.importorskip("stable_baselines3")
    from wta_jax.gym import make_sb3_vec_env

    venv = make_sb3_vec_env(zug_set, 2)
    venv.seed(3)
    obs = venv.reset()
    assert obs.shape == (2,) + venv.observation_space.shape
    rng = np.random.default_rng(0)
    finished = 0
    for _ in range(2 * zug_set["unit_type"].shape[1]):
        masks = np.stack(venv.env_method("action_masks"))
        assert masks.shape == (2, venv.action_space.n) and masks.any(axis=1).all()
        venv.step_async(np.array([rng.choice(np.flatnonzero(m)) for m in masks]))
        obs, reward, done, infos = venv.step_wait()
        for i in np.flatnonzero(done):
            finished += 1
            assert infos[i]["terminal_observation"].shape == venv.observation_space.shape
            assert np.isfinite(infos[i]["J"])
    assert finished == 4
