"""The training algorithms side by side, and what they share.

* ``registry.py`` -- the table of algorithms (``--algo`` name -> module) and the contract each module keeps;
  ``base.py`` -- :class:`~wta_jax.agents.base.CommonConfig`, what every algorithm's config shares.
* ``gsppo.py`` -- GSPPO and its ablations (``ppo``, ``ppo-ehr``, ``ppo-npe``): PPO with the EHR and NPE.
* ``rainbow.py`` -- Rainbow DQN; ``sac.py`` -- discrete SAC; ``crossq.py`` -- CrossQ adapted to discrete
  actions (feed-forward, like the paper's baselines).
* shared pieces: ``networks.py`` (the option encoder: a score per (target, path) option plus reserve,
  independent of ``N``, ``K``, ``L``; the GRU memory, the EHR; GSPPO's actor-critic), ``replay.py`` (what the
  off-policy ones share: whole-episode collection with n-step transitions, compact states, the flashbax
  buffer, masked maths), ``npe.py`` (shrink-and-perturb per parameter group), ``init.py`` (the orthogonal
  initialiser), ``resets.py``, ``diagnostics.py`` (plasticity diagnostics), ``imitation.py`` (cloning exact
  plans).

Nothing here reads or writes files: the driver (:mod:`wta_jax.training.driver`) scans an algorithm's update,
vmaps seeds, checkpoints and exports.
"""
