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
