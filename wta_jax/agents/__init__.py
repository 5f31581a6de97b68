"""The training algorithms side by side, and what they share.

* ``gsppo.py`` -- GSPPO and its ablations (``ppo``, ``ppo-ehr``, ``ppo-npe``): PPO with the EHR and NPE.
* ``networks.py`` -- the option encoder (a score per (target, path) option plus reserve, independent of
  ``N``, ``K``, ``L``), the GRU memory (EHR) and GSPPO's actor-critic.
* ``npe.py`` -- shrink-and-perturb per parameter group; ``init.py`` -- the orthogonal initialiser.

Each algorithm module offers ``make_parts(config, params) -> (init, update)``: ``init(key, data)`` gives the
runner state, ``update(runner, data) -> (runner, metrics)`` one update; the driver
(:mod:`wta_jax.training.driver`) scans it, vmaps seeds, checkpoints and exports.
"""
