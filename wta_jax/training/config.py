"""The training configuration (a frozen dataclass; no JAX import, so the command line can read it cheaply)."""
from __future__ import annotations

import dataclasses

from wta_jax.config import _f

ALGOS = ("gsppo", "ppo", "ppo-ehr", "ppo-npe")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    algo: str = _f("gsppo", "gsppo | ppo | ppo-ehr | ppo-npe", list(ALGOS))
    num_envs: int = _f(512, "environments stepped in parallel")
    num_steps: int = _f(28, "rollout length per update (steps per environment)")
    seq_len: int = _f(14, "sequence length n_len of the recurrent minibatches (divides num_steps)")
    updates: int = _f(300, "PPO updates")
    update_epochs: int = _f(4, "PPO epochs per update")
    num_minibatches: int = _f(4, "minibatches per epoch")
    gamma: float = _f(1.0, "discount (1: the return is minus the environment's final cost, up to a constant)")
    gae_lambda: float = _f(0.95, "GAE lambda")
    clip_eps: float = _f(0.2, "PPO clip")
    vf_coef: float = _f(0.5, "value-loss weight")
    ent_start: float = _f(0.02, "entropy bonus at the first update")
    ent_end: float = _f(0.001, "entropy bonus at the last update")
    lr_start: float = _f(1e-3, "learning rate at the first update")
    lr_end: float = _f(1e-4, "learning rate at the last update")
    max_grad_norm: float = _f(0.5, "gradient clipping")
    hidden: int = _f(32, "width of every layer and of the GRU")
    npe_encoder: float = _f(1e-3, "NPE beta of the encoder (EHR included)")
    npe_policy: float = _f(1e-3, "NPE beta of the policy head")
    npe_value: float = _f(1e-3, "NPE beta of the value head")
    train_lam: float = _f(0.0, "violation weight lam in the policy's own environment (training reward and "
                                 "planning observations); 0: the set's lam. Every reported J uses the set's "
                                 "lam, and a feasible plan's J does not depend on it")
    train_cover: float = _f(0.5, "cover penalty kappa of the policy's own environment: its cost is J + kappa * "
                                 "(targets short of coverage), see wta_jax.env; every reported J is MODEL.md's. "
                                 "100-update runs: kappa 0 / 0.5 / 1 gave greedy 97.3 / 99.2 / 99.2 % feasible "
                                 "at 3.97 / 4.08 / 4.71 % mean gap")

    def __post_init__(self):
        if self.algo not in ALGOS:
            raise ValueError(f"unknown algo {self.algo!r}; choose one of {', '.join(ALGOS)}")
        if self.num_steps % self.seq_len:
            raise ValueError(f"seq_len {self.seq_len} must divide num_steps {self.num_steps}")
        if (self.num_envs * (self.num_steps // self.seq_len)) % self.num_minibatches:
            raise ValueError("num_minibatches must divide the number of sequences (num_envs * num_steps / seq_len)")

    def policy_env(self, params, data):
        """The policy's own environment on ``data``: :meth:`policy_params` and the cover penalty."""
        from wta_jax.env import AssignmentEnv

        return AssignmentEnv(self.policy_params(params), data, cover_penalty=self.train_cover)

    def policy_params(self, params):
        """The model parameters of the policy's own environment: ``params`` with ``lam = train_lam`` (> 0).

        A trade measured on the default run (256 held-out s1 scenarios, greedy plans): the set's ``lam = 10``
        gave 92.2 % feasible plans at a 4.49 % mean gap; ``train_lam = 50`` gave 97.3 % feasible at 8.97 %.
        The default keeps the set's ``lam``. For feasible plans (V = 0) the cost does not depend on it.
        """
        if self.train_lam <= 0:
            return params
        return dataclasses.replace(params, lam=float(self.train_lam))

    @property
    def recurrent(self) -> bool:
        return self.algo in ("gsppo", "ppo-ehr")

    @property
    def use_npe(self) -> bool:
        return self.algo in ("gsppo", "ppo-npe")

    @property
    def npe_betas(self) -> dict[str, float]:
        if not self.use_npe:
            return {}
        return {"encoder": self.npe_encoder, "policy": self.npe_policy, "value": self.npe_value}

    def network(self):
        from wta_jax.agents.networks import ActorCritic

        return ActorCritic(hidden=self.hidden, recurrent=self.recurrent)
