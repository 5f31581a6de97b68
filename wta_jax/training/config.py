"""The training configurations: one frozen dataclass per algorithm family, sharing :class:`CommonConfig`.

No JAX import, so the command line can read them cheaply. ``wta train`` offers the union of their fields;
each run takes the class of its ``--algo`` (:func:`config_class`) and its defaults.

* :class:`TrainConfig` -- GSPPO and its ablations (``gsppo``, ``ppo``, ``ppo-ehr``, ``ppo-npe``);
* :class:`RainbowConfig`, :class:`SACConfig`, :class:`CrossQConfig` -- the off-policy baselines, sharing
  :class:`ReplayConfig` (buffer, minibatches, learning rate) and, for the two soft actor-critics,
  :class:`SoftConfig`.
"""
from __future__ import annotations

import dataclasses

from wta_jax.config import _f

ON_POLICY = ("gsppo", "ppo", "ppo-ehr", "ppo-npe")
OFF_POLICY = ("rainbow", "sac", "crossq")
ALGOS = ON_POLICY + OFF_POLICY
ALGO_HELP = ("gsppo | ppo | ppo-ehr | ppo-npe (on-policy, wta_jax.agents.gsppo) | rainbow | sac | crossq "
             "(off-policy, feed-forward); each has its own defaults, listed per option")


@dataclasses.dataclass(frozen=True)
class CommonConfig:
    """What every algorithm shares: the problem it learns (the policy's own environment) and the budget."""

    algo: str = _f("gsppo", ALGO_HELP, list(ALGOS))
    num_envs: int = _f(512, "environments stepped in parallel")
    updates: int = _f(300, "updates (each: a rollout, then the algorithm's gradient steps)")
    env_steps: int = _f(0, "total environment steps per seed; > 0 sets --updates to reach at least this "
                           "many (rounded up to whole chunks)")
    gamma: float = _f(1.0, "discount (1: the return is minus the environment's final cost, up to a constant)")
    max_grad_norm: float = _f(0.5, "gradient clipping")
    hidden: int = _f(32, "width of every layer and of the GRU")
    train_lam: float = _f(0.0, "violation weight lam in the policy's own environment (training reward and "
                                 "planning observations); 0: the set's lam. Every reported J uses the set's "
                                 "lam, and a feasible plan's J does not depend on it")
    train_cover: float = _f(0.5, "cover penalty kappa of the policy's own environment: its cost is J + kappa * "
                                 "(targets short of coverage), see wta_jax.env; every reported J is MODEL.md's. "
                                 "100-update runs: kappa 0 / 0.5 / 1 gave greedy 97.3 / 99.2 / 99.2 % feasible "
                                 "at 3.97 / 4.08 / 4.71 % mean gap")
    diagnostics: bool = _f(True, "plasticity diagnostics every update (dormant units, effective ranks, norms; "
                                 "off: their columns hold NaN)")

    ALGOS = ALGOS

    def __post_init__(self):
        if self.algo not in type(self).ALGOS:
            raise ValueError(f"unknown algo {self.algo!r} for {type(self).__name__}; choose one of "
                             f"{', '.join(type(self).ALGOS)}")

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
    def stochastic(self) -> bool:
        """Whether the exported network is a stochastic policy (``wta plan --samples`` draws from it)."""
        return True

    def env_steps_per_update(self, n_units: int) -> int:
        raise NotImplementedError


@dataclasses.dataclass(frozen=True)
class TrainConfig(CommonConfig):
    """GSPPO and its ablations: PPO with the EHR (GRU) and NPE."""

    num_steps: int = _f(28, "rollout length per update (steps per environment)")
    seq_len: int = _f(14, "sequence length n_len of the recurrent minibatches (divides num_steps)")
    update_epochs: int = _f(4, "PPO epochs per update")
    num_minibatches: int = _f(4, "minibatches per epoch")
    gae_lambda: float = _f(0.95, "GAE lambda")
    clip_eps: float = _f(0.2, "PPO clip")
    vf_coef: float = _f(0.5, "value-loss weight")
    ent_start: float = _f(0.02, "entropy bonus at the first update")
    ent_end: float = _f(0.001, "entropy bonus at the last update")
    lr_start: float = _f(1e-3, "learning rate at the first update")
    lr_end: float = _f(1e-4, "learning rate at the last update")
    npe_encoder: float = _f(1e-3, "NPE beta of the encoder (EHR included). 1e-3 per group, kept after the task-switch "
                                  "study (experiments/REPORT.md): no effect on plans there or in the ablation, it "
                                  "stops the weight norm's growth; 1e-2 cost plans and collapsed the context's rank, "
                                  "1e-1 stopped learning")
    npe_policy: float = _f(1e-3, "NPE beta of the policy head")
    npe_value: float = _f(1e-3, "NPE beta of the value head")
    layer_norm: bool = _f(False, "layer normalisation before every ReLU of the network (not inside the GRU)")
    imitation_coef: float = _f(0.0, "weight of a behaviour-cloning term beside the PPO loss: the cross-entropy of "
                                    "the training sets' exact plans' actions (solved once and cached beside each "
                                    "set; wta_jax.agents.imitation), on one minibatch of plans per update; 0: "
                                    "pure RL")

    ALGOS = ON_POLICY

    def __post_init__(self):
        super().__post_init__()
        if self.num_steps % self.seq_len:
            raise ValueError(f"seq_len {self.seq_len} must divide num_steps {self.num_steps}")
        if (self.num_envs * (self.num_steps // self.seq_len)) % self.num_minibatches:
            raise ValueError("num_minibatches must divide the number of sequences (num_envs * num_steps / seq_len)")
        if self.imitation_coef < 0:
            raise ValueError(f"imitation_coef must be >= 0, not {self.imitation_coef}")

    def env_steps_per_update(self, n_units: int) -> int:
        return self.num_envs * self.num_steps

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

        return ActorCritic(hidden=self.hidden, recurrent=self.recurrent, layer_norm=self.layer_norm)


@dataclasses.dataclass(frozen=True)
class ReplayConfig(CommonConfig):
    """What the off-policy baselines share. One update runs one whole episode in each environment
    (``num_envs * N`` steps), stores its transitions, then takes ``grad_steps`` gradient steps."""

    num_envs: int = _f(256, "environments, one whole episode each per update")
    updates: int = _f(2000, "updates (each: one episode per environment, then grad_steps gradient steps)")
    max_grad_norm: float = _f(10.0, "gradient clipping")
    lr: float = _f(1e-3, "learning rate (Adam) of every network; with grad_steps 16 the replay tuning's winner for "
                         "all three baselines (experiments/results/tuning_replay_1000.md)")
    buffer_size: int = _f(100_000, "replay buffer capacity (transitions)")
    batch_size: int = _f(256, "minibatch size")
    grad_steps: int = _f(16, "gradient steps per update; 4 replayed each transition 0.57 times and left the networks "
                             "under-trained (1,000 updates at lr 1e-3, validation gap with 4 -> 16: Rainbow 8.29 -> "
                             "3.83 %, SAC 22.83 -> 11.02 %, CrossQ 28.28 -> 8.11 %; README: Tuning at the "
                             "comparison's budget)")
    learning_starts: int = _f(5_000, "environment steps before the first gradient step")

    ALGOS = OFF_POLICY

    def __post_init__(self):
        super().__post_init__()
        if self.buffer_size < self.batch_size:
            raise ValueError(f"buffer_size {self.buffer_size} must be at least batch_size {self.batch_size}")

    def env_steps_per_update(self, n_units: int) -> int:
        return self.num_envs * n_units


@dataclasses.dataclass(frozen=True)
class RainbowConfig(ReplayConfig):
    """Rainbow DQN (wta_jax.agents.rainbow)."""

    algo: str = _f("rainbow", ALGO_HELP, list(ALGOS))
    updates: int = _f(1000, "updates (each: one episode per environment, then grad_steps gradient steps); 1,000 "
                            "(1.79 M env steps): 17.5 min at the 1,711 env steps/s of wta bench --what train "
                            "--algo rainbow with 16 gradient steps an update on this 2-core CPU")
    adam_eps: float = _f(1.5e-4, "Adam epsilon (Rainbow's)")
    n_step: int = _f(3, "n of the n-step returns (cut at episode ends)")
    num_atoms: int = _f(133, "C51 atoms (the support is the final cost, see wta_jax.agents.rainbow)")
    v_min: float = _f(-2.0, "lowest atom, a final cost of the policy's environment")
    v_max: float = _f(64.0, "highest atom (costs above count as v_max); the all-reserve plan costs lam z_min K + "
                            "kappa K: 40 on s1, 60 on s2 with the default constants")
    noisy_sigma: float = _f(0.1, "sigma_0 of the factorised noisy layers (Rainbow's 0.5 won the 150-update tuning and "
                                 "lost at 1,000 updates)")
    per_alpha: float = _f(0.5, "priority exponent of the replay")
    per_beta: float = _f(0.4, "importance-weight exponent at the first update, annealed to 1")
    target_every: int = _f(25, "updates between copies of the online network to the target")

    ALGOS = ("rainbow",)

    @property
    def stochastic(self) -> bool:
        return False

    def network(self):
        from wta_jax.agents.rainbow import RainbowQ

        return RainbowQ(hidden=self.hidden, num_atoms=self.num_atoms, v_min=self.v_min, v_max=self.v_max,
                        sigma0=self.noisy_sigma)


@dataclasses.dataclass(frozen=True)
class SoftConfig(ReplayConfig):
    """What discrete SAC and CrossQ share: the actor, the twin critics and the temperature."""

    critic_hidden: int = _f(64, "width of the critics")
    init_alpha: float = _f(0.01, "initial temperature (in short runs it hardly moves from here; 1e-3, the "
                                 "150-update tuning's winner, lost at 1,000 updates)")
    target_entropy: float = _f(0.3, "target entropy of a state, as a share of log(number of legal actions)")
    entropy: str = _f("flat", "the entropy regularised: of the flattened action ('flat') or of the choice alone, "
                              "reserve or which target ('branch'; target: share of log(legal choices); 300-update "
                              "runs: no more units in reserve, gap 18.3 -> 19.4 % SAC, 28.7 -> 41.7 % CrossQ, "
                              "experiments/results/soft_entropy.md)", ["flat", "branch"])
    n_step: int = _f(1, "n of the critics' n-step soft targets (rewards of n steps, cut at episode ends, then the "
                        "soft value of the state n steps on; the entropy of the states between is left out; "
                        "300-update runs: gap 18.3 -> 74.2 / 33.0 % SAC at 3 / 7, 28.7 -> 25.1 / 18.3 % CrossQ, "
                        "experiments/results/soft_n_step.md)")
    actor_q: str = _f("min", "what the policy step reads of the twin critics: their minimum (SAC's) or their mean "
                             "(300-update runs: reserves unchanged, gap 18.3 -> 18.5 % SAC, 28.7 -> 23.3 % CrossQ "
                             "on one seed, experiments/results/soft_actor_q.md)", ["min", "mean"])
    actor_loss: str = _f("forward-kl", "the policy step: SAC's reverse KL to the critics' Boltzmann policy "
                                       "softmax(Q / alpha) ('reverse-kl'; its gradient vanishes on actions the "
                                       "actor has ruled out, and it lost the reserves the critics rate best) or "
                                       "the forward KL, the cross-entropy of that policy ('forward-kl'; 1,000 "
                                       "updates at the winning lr and grad_steps: 11.02 -> 4.35 % SAC, 8.11 -> "
                                       "7.17 % CrossQ, experiments/results/tuning_replay_1000.md)",
                         ["reverse-kl", "forward-kl"])
    explore: float = _f(0.0, "share of the rollout's actions drawn as a uniformly random legal choice (reserve or "
                             "a target, then one of its legal paths) instead of from the policy; the critics' "
                             "targets stay the policy's (300-update runs at 0.1 / 0.3: gap 18.3 -> 20.1 / 23.9 % "
                             "SAC, 28.7 -> 30.5 / 22.7 % CrossQ, experiments/results/soft_explore.md)")

    def __post_init__(self):
        super().__post_init__()
        if not 0.0 <= self.explore < 1.0:
            raise ValueError(f"explore must be in [0, 1), not {self.explore}")
        if self.actor_loss not in ("reverse-kl", "forward-kl"):
            raise ValueError(f"unknown actor_loss {self.actor_loss!r}; choose reverse-kl or forward-kl")

    def network(self):
        from wta_jax.agents.networks import Actor

        return Actor(hidden=self.hidden)


@dataclasses.dataclass(frozen=True)
class SACConfig(SoftConfig):
    """Discrete SAC (wta_jax.agents.sac)."""

    algo: str = _f("sac", ALGO_HELP, list(ALGOS))
    updates: int = _f(1000, "updates (each: one episode per environment, then grad_steps gradient steps); 1,000 "
                            "(1.79 M env steps, the tuning's budget): 11.1 min at the 2,690 env steps/s of "
                            "wta bench --what train --algo sac on this 2-core CPU")
    tau: float = _f(0.005, "Polyak step of the target critics")

    ALGOS = ("sac",)

    def __post_init__(self):
        super().__post_init__()
        if not 0.0 < self.tau <= 1.0:  # 0 would freeze the targets at their initial weights
            raise ValueError(f"tau must be in (0, 1], not {self.tau}")


@dataclasses.dataclass(frozen=True)
class CrossQConfig(SoftConfig):
    """CrossQ adapted to discrete actions (wta_jax.agents.crossq)."""

    algo: str = _f("crossq", ALGO_HELP, list(ALGOS))
    updates: int = _f(800, "updates (each: one episode per environment, then grad_steps gradient steps); 800 "
                           "(1.43 M env steps) fit 20 min: with 16 gradient steps an update, 1,397 env steps/s "
                           "on this 2-core CPU (wta bench --what train --algo crossq), 1,000 would take 21.4 min")
    adam_b1: float = _f(0.5, "Adam beta1 of every network (the authors' 0.5)")
    policy_delay: int = _f(1, "critic steps per policy and temperature step (the authors' 3 leaves a short run's "
                              "actor 1,333 steps: 24.45 % validation gap at 1,000 updates against 19.12 % with 1, "
                              "experiments/results/crossq_design_1000.md)")
    brn_warmup: float = _f(0.1, "share of the run's critic steps during which batch renormalisation is plain "
                                "batch normalisation")
    brn_momentum: float = _f(0.99, "momentum of the running statistics")
    critic_norm: str = _f("shared", "batch renormalisation in the critics: 'shared' (the reserve is one more option "
                                    "of the normalised hidden layer, one output layer), 'separate' (the reserve "
                                    "and option layers normalised apart: diverges to all-reserve plans, "
                                    "experiments/results/crossq_design.md) or 'none' (SAC without target "
                                    "networks, an ablation)", ["shared", "separate", "none"])
    norm_weights: bool = _f(False, "statistics of the normalised option layer over the actions of the loss, (s, a) "
                                   "and (s', a' ~ pi), as CrossQ's (s, a) batches, instead of over every legal "
                                   "action (150-update runs: learnt, then drifted further than without)")
    norm_terminal: bool = _f(False, "terminal next states count in the critics' normalisation statistics "
                                    "(off by default: their Q is never bootstrapped from, nothing anchors it, "
                                    "and counted they made every normalised critic diverge, "
                                    "experiments/results/crossq_design_300.md)")
    actor_stats: str = _f("batch", "statistics the policy step reads the critics with: 'batch' (the minibatch's "
                                   "own), 'joint' (the joint batch of current and next observations) or "
                                   "'running' (inference mode)", ["batch", "joint", "running"])
    target_tau: float = _f(0.0, "an ablation, not CrossQ: 0 bootstraps from the critics being trained (CrossQ's "
                                "way); above 0, from Polyak-averaged copies of them (this step), passed through "
                                "the same joint batch")

    ALGOS = ("crossq",)

    def __post_init__(self):
        super().__post_init__()
        if not 0.0 <= self.target_tau <= 1.0:
            raise ValueError(f"target_tau must be in [0, 1], not {self.target_tau}")


CONFIGS = (TrainConfig, RainbowConfig, SACConfig, CrossQConfig)


def config_class(algo: str) -> type:
    """The configuration class of an algorithm."""
    for cls in CONFIGS:
        if algo in cls.ALGOS:
            return cls
    raise ValueError(f"unknown algo {algo!r}; choose one of {', '.join(ALGOS)}")
