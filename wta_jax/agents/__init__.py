"""The training algorithms side by side, and what they share.

* ``gsppo.py`` -- GSPPO and its ablations (``ppo``, ``ppo-ehr``, ``ppo-npe``): PPO with the EHR and NPE.
* ``networks.py`` -- the option encoder (a score per (target, path) option plus reserve, independent of
  ``N``, ``K``, ``L``), the GRU memory (EHR) and GSPPO's actor-critic.
* ``rainbow.py`` -- Rainbow DQN; ``sac.py`` -- discrete SAC; ``crossq.py`` -- CrossQ adapted to discrete
  actions (feed-forward, like the paper's baselines).
* ``replay.py`` -- what the off-policy ones share: whole-episode collection with n-step transitions, compact
  states, the flashbax buffer, masked maths.
* ``npe.py`` -- shrink-and-perturb per parameter group; ``init.py`` -- the orthogonal initialiser.

Each algorithm module offers ``make_parts(config, params) -> (init, update)``: ``init(key, data)`` gives the
runner state (its ``params`` are what is exported), ``update(runner, data) -> (runner, metrics)`` one update,
and ``METRICS`` (its own columns of ``metrics.csv``) and ``CURVES`` (what its learning curve draws); the driver
(:mod:`wta_jax.training.driver`) scans it, vmaps seeds, checkpoints and exports.
"""


def get(algo: str):
    """The module of an algorithm."""
    from wta_jax.training.config import ON_POLICY

    if algo in ON_POLICY:
        from wta_jax.agents import gsppo as module
    elif algo == "rainbow":
        from wta_jax.agents import rainbow as module
    elif algo == "sac":
        from wta_jax.agents import sac as module
    elif algo == "crossq":
        from wta_jax.agents import crossq as module
    else:
        raise ValueError(f"unknown algo {algo!r}")
    return module
