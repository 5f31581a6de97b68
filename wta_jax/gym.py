"""A gymnasium environment over a scenario set, for RL libraries outside JAX (``pip install "wta-jax[gym]"``).

The same decision process as :class:`wta_jax.env.AssignmentEnv` (docs/model.md section 5), step for step: one unit
a step in a fixed order, action ``0`` = reserve or ``1 + j * L + k`` = target ``j`` by path ``k``, reward
``J(before) - J(after)``, so an episode's return is ``lam * z_min * K - J`` of the final plan. The observation is
the JAX environment's (a ``Dict`` of its fields, ``action_mask`` among them); :meth:`WtaAssignmentEnv.action_masks`
returns the legal actions as maskable agents expect (sb3-contrib's ``MaskablePPO`` calls it). An illegal action
is taken as reserve, as in the JAX environment, and reported as ``info["illegal_action"]``.

Each call runs one jitted JAX step (compiled once per environment), so this is for interoperability, not speed:
train at scale with ``wta train``, whose environments run inside one compiled program.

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


if ENV_ID not in gymnasium.registry:  # gymnasium.make("wta_jax/Assignment-v0", scenarios="s1.npz")
    gymnasium.register(id=ENV_ID, entry_point="wta_jax.gym:WtaAssignmentEnv")
