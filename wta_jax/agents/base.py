"""What every training algorithm's configuration shares: :class:`CommonConfig`.

No JAX import at module level. Each algorithm's module derives its own frozen config from it
(:mod:`wta_jax.agents.registry`); ``wta train`` offers the union of their fields as options, and a run takes
the class of its ``--algo`` and its defaults.
"""
from __future__ import annotations

import dataclasses

from wta_jax.agents.registry import ALGOS
from wta_jax.config import _f, check_bounds

ALGO_HELP = ("gsppo | ppo | ppo-ehr | ppo-npe (on-policy, PPO with or without the EHR and NPE) | rainbow | sac | "
             "crossq (off-policy, feed-forward); each has its own defaults, listed per option")


@dataclasses.dataclass(frozen=True)
class CommonConfig:
    """What every algorithm shares: the problem it learns (the policy's own environment) and the budget."""

    algo: str = _f("gsppo", ALGO_HELP, list(ALGOS))
    num_envs: int = _f(512, "environments stepped in parallel", low=1)
    updates: int = _f(300, "updates (each: a rollout, then the algorithm's gradient steps)", low=1)
    env_steps: int = _f(0, "total environment steps per seed; > 0 sets --updates to reach at least this "
                           "many (rounded up to whole chunks)", low=0)
    gamma: float = _f(1.0, "discount (1: the return is minus the environment's final cost, up to a constant)", low=0)
    max_grad_norm: float = _f(0.5, "gradient clipping", above=0)
    hidden: int = _f(32, "width of every layer and of the GRU", low=1)
    train_lam: float = _f(0.0, "violation weight lam in the policy's own environment (training reward and "
                                 "planning observations); 0: the set's lam. Every reported J uses the set's "
                                 "lam, and a feasible plan's J does not depend on it", low=0)
    train_cover: float = _f(0.5, "cover penalty kappa of the policy's own environment: its cost is J + kappa * "
                                 "(targets short of coverage), a shaping that steers the policy towards feasible "
                                 "plans (docs/design.md); every reported J is the model's (docs/model.md section 4)",
                         low=0)
    diagnostics: bool = _f(True, "plasticity diagnostics every update (dormant units, effective ranks, norms; "
                                 "off: their columns hold NaN)")

    ALGOS = ALGOS  # the --algo names this class trains (a subclass narrows it)

    def __post_init__(self):
        check_bounds(self)
        if self.algo not in type(self).ALGOS:
            raise ValueError(f"unknown algo {self.algo!r} for {type(self).__name__}; choose one of "
                             f"{', '.join(type(self).ALGOS)}")

    def policy_env(self, params, data):
        """The policy's own environment on ``data``: :meth:`policy_params` and the cover penalty."""
        from wta_jax.env import AssignmentEnv

        return AssignmentEnv(self.policy_params(params), data, cover_penalty=self.train_cover)

    def policy_params(self, params):
        """The model parameters of the policy's own environment: ``params`` with ``lam = train_lam`` (> 0).

        A larger ``lam`` trades plan quality for feasibility (docs/design.md); the default keeps the set's
        ``lam``. For feasible plans (``V = 0``) the cost does not depend on it.
        """
        if self.train_lam <= 0:
            return params
        return dataclasses.replace(params, lam=float(self.train_lam))

    @property
    def stochastic(self) -> bool:
        """Whether the exported network is a stochastic policy (``wta plan --samples`` draws from it)."""
        return True

    def env_steps_per_update(self, n_units: int) -> int:
        raise NotImplementedError

    def network(self):
        """The flax module of the exported network (what planning decodes with)."""
        raise NotImplementedError
