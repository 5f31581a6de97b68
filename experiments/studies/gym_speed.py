"""The gymnasium doors' speed: env steps per second of the single environment (one jitted step a call) against
the vectorised door (every environment in one jitted call), raw and under sb3-contrib's ``MaskablePPO``.

    python -m experiments gym-speed                  # the bundled map's s1, 64 scenarios
    python -m experiments gym-speed --ppo-steps 0    # without MaskablePPO (no stable-baselines3 needed)

Raw steps take a uniformly random legal action of each environment (drawn with NumPy from the masks, as an
agent outside JAX would). ``MaskablePPO`` (``MlpPolicy``, flattened observations, ``n_steps`` 256, one CPU
thread for torch) trains ``--ppo-steps`` env steps on the single environment (through SB3's ``DummyVecEnv``)
and on ``make_sb3_vec_env`` with 8 environments. Writes ``experiments/results/gym_speed.json`` and ``.md``.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from experiments import common


def random_legal(rng: np.random.Generator, masks: np.ndarray) -> np.ndarray:
    """One uniformly random legal action per row of ``masks [B, A]``."""
    return np.argmax(np.where(masks, rng.random(masks.shape), -1.0), axis=1)


def raw_single(set_path: str, steps: int) -> float:
    from wta_jax.gym import WtaAssignmentEnv

    env = WtaAssignmentEnv(set_path)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    for _ in range(env.env.N):  # compile
        _, _, done, _, _ = env.step(int(random_legal(rng, env.action_masks()[None])[0]))
    env.reset(seed=1)
    t = time.perf_counter()
    for _ in range(steps):
        _, _, done, _, _ = env.step(int(random_legal(rng, env.action_masks()[None])[0]))
        if done:
            env.reset()
    return steps / (time.perf_counter() - t)


def raw_vector(set_path: str, num_envs: int, calls: int) -> float:
    from wta_jax.gym import make_vec_env

    venv = make_vec_env(set_path, num_envs, flatten=True)
    rng = np.random.default_rng(0)
    venv.reset(seed=0)
    for _ in range(3):  # compile
        venv.step(random_legal(rng, venv.action_masks()))
    t = time.perf_counter()
    for _ in range(calls):
        venv.step(random_legal(rng, venv.action_masks()))
    return calls * num_envs / (time.perf_counter() - t)


def ppo(set_path: str, steps: int, vectorised: bool) -> float:
    import torch
    from sb3_contrib import MaskablePPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from gymnasium.wrappers import FlattenObservation

    from wta_jax.gym import WtaAssignmentEnv, make_sb3_vec_env

    torch.set_num_threads(1)
    if vectorised:
        env = make_sb3_vec_env(set_path, 8)
    else:
        class Flat(FlattenObservation):
            def action_masks(self):
                return self.env.unwrapped.action_masks()

        env = DummyVecEnv([lambda: Flat(WtaAssignmentEnv(set_path))])
    model = MaskablePPO("MlpPolicy", env, n_steps=256, batch_size=256, seed=0, verbose=0, device="cpu")
    model.learn(512)  # compile the steps, warm torch
    t = time.perf_counter()
    model.learn(steps)
    return steps / (time.perf_counter() - t)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments gym-speed", description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=64, help="s1 scenarios of the bundled map")
    ap.add_argument("--single-steps", type=int, default=1000)
    ap.add_argument("--vector-calls", type=int, default=200)
    ap.add_argument("--envs", type=int, nargs="+", default=[8, 1024])
    ap.add_argument("--ppo-steps", type=int, default=8192, help="MaskablePPO env steps per door (0: skip)")
    ap.add_argument("--name", default="gym_speed")
    args = ap.parse_args(argv)
    started = time.perf_counter()
    set_path = common.make_set("s1", args.count, 7, prefix="gym")
    rows = [{"door": "single (WtaAssignmentEnv)", "envs": 1, "what": "raw, random legal actions",
             "steps_per_s": raw_single(set_path, args.single_steps)}]
    for n in args.envs:
        rows.append({"door": "vector (make_vec_env)", "envs": n, "what": "raw, random legal actions",
                     "steps_per_s": raw_vector(set_path, n, max(10, args.vector_calls if n <= 64 else 40))})
    if args.ppo_steps:
        rows.append({"door": "single (DummyVecEnv of WtaAssignmentEnv)", "envs": 1, "what": "MaskablePPO",
                     "steps_per_s": ppo(set_path, args.ppo_steps, False)})
        rows.append({"door": "vector (make_sb3_vec_env)", "envs": 8, "what": "MaskablePPO",
                     "steps_per_s": ppo(set_path, args.ppo_steps, True)})
    md = "\n".join([f"# The gymnasium doors' speed\n\n`{common.command('gym-speed', argv)}` (s1, the bundled map, "
                    f"{args.count} scenarios; one process, this CPU):\n",
                    "| door | environments | what | env steps/s |", "| --- | --- | --- | --- |",
                    *[f"| {r['door']} | {r['envs']:,} | {r['what']} | {r['steps_per_s']:,.0f} |" for r in rows]])
    common.write_result(common.RESULTS, args.name, {"command": common.command("gym-speed", argv), "rows": rows},
                        md, started)
    return 0


if __name__ == "__main__":
    sys.exit(main())
