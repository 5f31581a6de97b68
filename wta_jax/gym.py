"""A gymnasium environment over a scenario set, for RL libraries outside JAX (``pip install "wta-jax[gym]"``).

The same decision process as :class:`wta_jax.env.AssignmentEnv` (docs/model.md section 5), step for step: one unit
a step in a fixed order, action ``0`` = reserve or ``1 + j * L + k`` = target ``j`` by path ``k``, reward
``J(before) - J(after)``, so an episode's return is ``lam * z_min * K - J`` of the final plan. The observation is
the JAX environment's (a ``Dict`` of its fields, ``action_mask`` among them); :meth:`WtaAssignmentEnv.action_masks`
returns the legal actions as maskable agents expect (sb3-contrib's ``MaskablePPO`` calls it). An illegal action
is taken as reserve, as in the JAX environment, and reported as ``info["illegal_action"]``.

:class:`WtaAssignmentEnv` runs one jitted JAX step a call, one environment: for interoperability. The vectorised
doors step all their environments in one jitted, vmapped call: :func:`make_vec_env` (a gymnasium ``VectorEnv``,
same-step autoreset) and :func:`make_sb3_vec_env` (a Stable-Baselines3 ``VecEnv`` whose
``env_method("action_masks")`` gives each environment's mask, so sb3-contrib's ``MaskablePPO`` runs on it
unchanged). Training at scale is still ``wta train``'s, whose environments run inside one compiled program.

Example:
    >>> env = WtaAssignmentEnv("s1.npz")                     # doctest: +SKIP
    >>> obs, info = env.reset(seed=0)                        # doctest: +SKIP
    >>> action = int(np.flatnonzero(env.action_masks())[0])  # doctest: +SKIP
    >>> obs, reward, terminated, truncated, info = env.step(action)  # doctest: +SKIP
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as exc:  # the optional extra
    raise ImportError("wta_jax.gym needs gymnasium: pip install \"wta-jax[gym]\"") from exc

import jax
import jax.numpy as jnp

from wta_jax.env import (LATER_FEATURES, OPTION_FEATURES, RESERVE_FEATURES, TARGET_FEATURES, UNIT_FEATURES,
                         AssignmentEnv, make_env_data)
from wta_jax.io import load_set, set_params
from wta_jax.model import figures_to_dicts, scenarios_from_set


F32_MAX = float(np.finfo(np.float32).max)  # the features are finite float32, not bounded by anything smaller
ENV_ID = "wta_jax/Assignment-v0"


def _box(*shape: int) -> spaces.Box:
    return spaces.Box(-F32_MAX, F32_MAX, shape=shape, dtype=np.float32)


class WtaAssignmentEnv(gymnasium.Env):
    """gymnasium ``Env`` over the scenarios of a set (a ``.npz`` path or a loaded set).

    Args:
        scenarios: a scenario set file (docs/model.md section 7) or its arrays (:func:`wta_jax.io.load_set`).
        cover_penalty: the training cost's ``kappa`` (see :mod:`wta_jax.env`); 0: the model's ``J`` exactly.

    ``reset(options={"index": i})`` starts scenario ``i``; otherwise a uniform one from the seeded generator.
    At the end of an episode ``info`` holds the final plan (``target``, ``path``) and its ``figures``
    (docs/model.md section 4: ``J``, ``feasible``, ...).
    """

    metadata = {"render_modes": []}

    def __init__(self, scenarios: str | Mapping[str, np.ndarray], cover_penalty: float = 0.0):
        data = load_set(scenarios) if isinstance(scenarios, str) else scenarios
        self.params = set_params(data)
        self.env = AssignmentEnv(self.params, make_env_data(scenarios_from_set(data), self.params), cover_penalty)
        self.num_scenarios = int(data["path_valid"].shape[0])
        n, k, l = self.env.N, self.env.K, self.env.L
        self.action_space = spaces.Discrete(self.env.num_actions)
        self.observation_space = spaces.Dict({
            "unit": _box(UNIT_FEATURES), "targets": _box(k, TARGET_FEATURES), "options": _box(k, l, OPTION_FEATURES),
            "later": _box(n, k, LATER_FEATURES), "reserve": _box(RESERVE_FEATURES),
            "action_mask": spaces.MultiBinary(self.env.num_actions), "J_now": _box(1)})
        self._reset_fn = jax.jit(self.env.reset_to)
        self._step_fn = jax.jit(self.env.step)
        self._state = None
        self._mask = np.zeros(self.env.num_actions, bool)
        self._done = True

    def _observation(self, obs) -> dict[str, np.ndarray]:
        out = {name: np.asarray(getattr(obs, name), np.float32) for name in
               ("unit", "targets", "options", "later", "reserve")}
        self._mask = np.asarray(obs.action_mask, bool)
        out["action_mask"] = self._mask.astype(np.int8)
        out["J_now"] = np.asarray(obs.J_now, np.float32).reshape(1)
        return out

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if options and "index" in options:
            index = int(options["index"])
            if not 0 <= index < self.num_scenarios:
                raise ValueError(f"scenario index {index} out of range 0..{self.num_scenarios - 1}")
        else:
            index = int(self.np_random.integers(self.num_scenarios))
        self._state, obs = self._reset_fn(jnp.int32(index))
        self._done = False
        return self._observation(obs), {"index": index}

    def step(self, action):
        if self._done:
            raise RuntimeError("the episode is over (or was never started): call reset() first")
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r} is not in {self.action_space}")
        action = int(action)
        illegal = not bool(self._mask[action])
        self._state, obs, reward, done, step_info = self._step_fn(self._state, jnp.int32(action))
        self._done = bool(done)
        info: dict[str, Any] = {"index": int(step_info.index), "illegal_action": illegal}
        if self._done:
            fig = jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None], step_info.figures)
            info.update(figures=figures_to_dicts(fig)[0], target=np.asarray(self._state.target).tolist(),
                        path=np.asarray(self._state.path).tolist())
        return self._observation(obs), float(reward), self._done, False, info

    def action_masks(self) -> np.ndarray:
        """``[1 + K L]`` bool: the legal actions of the current step."""
        return self._mask.copy()


FIELDS = ("unit", "targets", "options", "later", "reserve")


class WtaVectorEnv(gymnasium.vector.VectorEnv):
    """``num_envs`` environments over one scenario set, stepped together in one jitted call (the JAX
    environment vmapped), with same-step autoreset: the observation after a finished episode is the next
    episode's first, the finished one's figures are in ``info["J"]``, ``info["feasible"]`` (masked by
    ``info["_J"]``), its last observation in ``info["final_obs"]`` and the new episode's scenario in
    ``info["next_index"]``. Observations are :class:`WtaAssignmentEnv`'s, batched; ``flatten=True`` gives one float32
    vector per environment instead (every field but the mask, concatenated). Scenarios of new episodes are drawn
    uniformly from the seeded generator. :meth:`action_masks` gives ``[num_envs, 1 + K L]``.
    """

    metadata = {"render_modes": [], "autoreset_mode": gymnasium.vector.AutoresetMode.SAME_STEP}

    def __init__(self, scenarios: str | Mapping[str, np.ndarray], num_envs: int, cover_penalty: float = 0.0,
                 flatten: bool = False):
        if num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs}")
        single = WtaAssignmentEnv(scenarios, cover_penalty)
        self.env, self.num_envs, self.flatten = single.env, int(num_envs), flatten
        self.num_scenarios = single.num_scenarios
        self.single_action_space = single.action_space
        if flatten:
            size = sum(int(np.prod(single.observation_space[f].shape)) for f in (*FIELDS, "J_now"))
            self.single_observation_space = _box(size)
        else:
            self.single_observation_space = single.observation_space
        self.observation_space = gymnasium.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space, self.num_envs)
        env = self.env

        flat = flatten

        def pack(obs):  # the observation as the spaces say it, built on the device: one transfer a call
            n = obs.unit.shape[0]
            fields = [getattr(obs, f).astype(jnp.float32).reshape(n, -1) for f in FIELDS]
            if flat:
                return jnp.concatenate([*fields, obs.J_now.astype(jnp.float32).reshape(n, 1)], axis=1)
            out = {f: getattr(obs, f).astype(jnp.float32) for f in FIELDS}
            out["J_now"] = obs.J_now.astype(jnp.float32).reshape(n, 1)
            return out

        def reset_many(index):
            state, obs = jax.vmap(env.reset_to)(index)
            return state, (pack(obs), obs.action_mask)

        def step_many(state, action, next_index):
            state, obs, reward, done, info = jax.vmap(env.step)(state, action)
            fresh_state, fresh_obs = jax.vmap(env.reset_to)(next_index)
            pick = lambda a, b: jax.tree_util.tree_map(  # noqa: E731
                lambda x, y: jnp.where(done.reshape(done.shape + (1,) * (x.ndim - 1)), y, x), a, b)
            shown = pick(obs, fresh_obs)
            return pick(state, fresh_state), (pack(shown), shown.action_mask, pack(obs), obs.action_mask, reward,
                                              done, info.figures.J, info.figures.feasible, info.index)

        self._reset_many = jax.jit(reset_many)
        self._step_many = jax.jit(step_many)
        self._state = None
        self._mask = np.zeros((self.num_envs, env.num_actions), bool)

    def _shown(self, packed, mask):
        """The observation returned (``packed`` and the mask on the host) and the mask kept for the next step."""
        self._mask = np.asarray(mask, bool)
        if self.flatten:
            return packed
        return {**packed, "action_mask": self._mask.astype(np.int8)}

    def _draw(self) -> np.ndarray:
        return self.np_random.integers(self.num_scenarios, size=self.num_envs).astype(np.int32)

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._np_random, self._np_random_seed = gymnasium.utils.seeding.np_random(
                seed if isinstance(seed, int) else int(seed[0]))
        if options and "index" in options:
            index = np.asarray(options["index"], np.int32).reshape(self.num_envs)
            if (index < 0).any() or (index >= self.num_scenarios).any():
                raise ValueError(f"scenario indices must lie in 0..{self.num_scenarios - 1}")
        else:
            index = self._draw()
        self._state, out = self._reset_many(index)
        packed, mask = jax.device_get(out)
        return self._shown(packed, mask), {"index": index}

    def step(self, actions):
        if self._state is None:
            raise RuntimeError("call reset() first")
        actions = np.asarray(actions).reshape(self.num_envs)
        if not np.issubdtype(actions.dtype, np.integer) or (actions < 0).any() or \
                (actions >= self.env.num_actions).any():
            raise ValueError(f"actions must be integers in 0..{self.env.num_actions - 1}, one per environment")
        illegal = ~self._mask[np.arange(self.num_envs), actions]
        next_index = self._draw()
        self._state, out = self._step_many(self._state, actions.astype(np.int32), next_index)
        packed, mask, final, final_mask, reward, done, J, feasible, index = jax.device_get(out)
        done = np.asarray(done, bool)
        info = {"index": np.asarray(index), "illegal_action": illegal,
                "next_index": np.where(done, next_index, -1), "_next_index": done,
                "J": np.where(done, np.asarray(J, np.float64), np.nan), "_J": done,
                "feasible": np.asarray(feasible, bool) & done, "_feasible": done}
        if done.any():  # the finished episodes' last observations (the autoreset replaced them)
            info["final_obs"] = final if self.flatten else {**final, "action_mask": np.asarray(final_mask, np.int8)}
            info["_final_obs"] = done
        return self._shown(packed, mask), np.asarray(reward, np.float64), done, np.zeros(self.num_envs, bool), info

    def action_masks(self) -> np.ndarray:
        """``[num_envs, 1 + K L]`` bool: each environment's legal actions of its current step."""
        return self._mask.copy()


def make_vec_env(scenarios: str | Mapping[str, np.ndarray], num_envs: int, cover_penalty: float = 0.0,
                 flatten: bool = False) -> WtaVectorEnv:
    """A gymnasium ``VectorEnv`` of ``num_envs`` environments stepped in one jitted call (:class:`WtaVectorEnv`)."""
    return WtaVectorEnv(scenarios, num_envs, cover_penalty, flatten)


def make_sb3_vec_env(scenarios: str | Mapping[str, np.ndarray], num_envs: int, cover_penalty: float = 0.0):
    """A Stable-Baselines3 ``VecEnv`` over :class:`WtaVectorEnv` (flattened observations; needs
    ``stable-baselines3``): ``env_method("action_masks")`` returns each environment's mask, as sb3-contrib's
    ``MaskablePPO`` asks for them, and a finished episode's last observation is
    ``infos[i]["terminal_observation"]``, its figures ``infos[i]["J"]``, ``["feasible"]``."""
    try:
        from stable_baselines3.common.vec_env.base_vec_env import VecEnv
    except ImportError as exc:
        raise ImportError("make_sb3_vec_env needs stable-baselines3: pip install stable-baselines3") from exc

    class WtaSB3VecEnv(VecEnv):
        def __init__(self):
            self.venv = WtaVectorEnv(scenarios, num_envs, cover_penalty, flatten=True)
            super().__init__(num_envs, self.venv.single_observation_space, self.venv.single_action_space)
            self._actions = None
            self._seed = None

        def reset(self):
            obs, _ = self.venv.reset(seed=self._seed)
            self._seed = None
            return obs

        def step_async(self, actions):
            self._actions = actions

        def step_wait(self):
            obs, reward, done, _, info = self.venv.step(self._actions)
            infos = [{} for _ in range(self.num_envs)]
            for i in np.flatnonzero(done):
                infos[i] = {"J": float(info["J"][i]), "feasible": bool(info["feasible"][i]),
                            "terminal_observation": info["final_obs"][i], "TimeLimit.truncated": False}
            return obs, reward.astype(np.float32), done, infos

        def seed(self, seed=None):
            self._seed = seed
            return [seed] * self.num_envs

        def close(self):
            pass

        def get_attr(self, attr_name, indices=None):
            return [getattr(self.venv, attr_name)] * len(self._indices(indices))

        def set_attr(self, attr_name, value, indices=None):
            setattr(self.venv, attr_name, value)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            if method_name == "action_masks":
                masks = self.venv.action_masks()
                return [masks[i] for i in self._indices(indices)]
            raise AttributeError(f"the environments have no method {method_name!r} (only action_masks)")

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * len(self._indices(indices))

        def _indices(self, indices):
            if indices is None:
                return range(self.num_envs)
            return [indices] if isinstance(indices, int) else indices

    return WtaSB3VecEnv()


if ENV_ID not in gymnasium.registry:  # gymnasium.make("wta_jax/Assignment-v0", scenarios="s1.npz")
    gymnasium.register(id=ENV_ID, entry_point="wta_jax.gym:WtaAssignmentEnv")
