"""What the scripts of the paper's experiments (section 6; ``python -m experiments``) share: the two budgets, the
scenario sets of a budget, its training runs (skipped where they exist), learning curves read from
``metrics.csv`` and bootstrap bands.

Every script takes ``--budget quick|full``. ``full`` is what ``experiments/REPORT.md`` shows: 1,000-scenario
training sets on the bundled map, 5 seeds per algorithm vmapped in one ``wta train`` program, 573,440
environment steps per seed for every algorithm and every family (40 of GSPPO's default updates, 13 % of its
4.3 M), each algorithm at its current defaults; results in ``experiments/results`` and runs in
``checkpoints/paper`` (kept in git: each seed's policy, ``config.json`` and ``metrics.csv``).
:attr:`Budget.per_family` can give a family its own steps and seeds.
``quick`` runs each script in one to three minutes on tiny sets and writes under ``checkpoints/paper_quick``
(never over the committed results); the tests run it.
"""
from __future__ import annotations

import dataclasses
import os

import numpy as np

from experiments import common

ALGORITHMS = ("gsppo", "ppo", "rainbow", "sac", "crossq")  # Figs 5-7 and Table 3
ABLATION = ("gsppo", "ppo-ehr", "ppo-npe", "ppo")  # Figs 8-10
FIGURE_OF = {("comparison", "s1"): 5, ("comparison", "s2"): 6, ("comparison", "s3"): 7,
             ("ablation", "s1"): 8, ("ablation", "s2"): 9, ("ablation", "s3"): 10}
COLOURS = {"gsppo": "C3", "ppo": "C0", "rainbow": "C2", "sac": "C1", "crossq": "C4", "ppo-ehr": "C5",
           "ppo-npe": "C6"}


@dataclasses.dataclass(frozen=True)
class Budget:
    name: str
    train_count: int  # scenarios per training set
    heldout_count: int  # held-out scenarios scored per policy (Table 3: the paper's 100 Monte-Carlo runs)
    env_steps: int  # per seed, every algorithm
    seeds: int
    runs: str  # folder of the training runs
    results: str  # folder of the result files
    train_options: tuple[str, ...] = ()  # extra `wta train` options of every run
    off_policy_options: tuple[str, ...] = ()  # and of the replay-based ones
    timing_repeats: int = 10  # Tables 4-5: scenarios timed per path count
    timing_paths: tuple[int, ...] = (1, 5, 7, 10, 20, 30)
    timing_samples: int = 64
    per_family: tuple[tuple[str, int, int], ...] = ()  # (family, env_steps, seeds): a family's own budget

    def for_family(self, family: str) -> "Budget":
        """This budget with ``family``'s own env steps and seeds where :attr:`per_family` names it."""
        for name, env_steps, seeds in self.per_family:
            if name == family:
                return dataclasses.replace(self, env_steps=env_steps, seeds=seeds)
        return self

    def train_args(self, algo: str) -> list[str]:
        extra = self.off_policy_options if algo in ("rainbow", "sac", "crossq") else ()
        return [*self.train_options, *extra]

    def record(self) -> dict:
        return {"budget": self.name, "env_steps_per_seed": self.env_steps, "seeds": self.seeds,
                "train_scenarios": self.train_count, "heldout_scenarios": self.heldout_count}


BUDGETS = {
    "full": Budget("full", train_count=1000, heldout_count=100, env_steps=573_440, seeds=5,
                   runs=os.path.join(common.ROOT, "checkpoints", "paper"), results=common.RESULTS),
    "quick": Budget("quick", train_count=16, heldout_count=8, env_steps=1_792, seeds=2,
                    runs=os.path.join(common.ROOT, "checkpoints", "paper_quick"),
                    results=os.path.join(common.ROOT, "checkpoints", "paper_quick", "results"),
                    train_options=("--num-envs", "16", "--hidden", "16", "--chunk", "2", "--no-diagnostics"),
                    off_policy_options=("--learning-starts", "0", "--batch-size", "32", "--grad-steps", "1"),
                    timing_repeats=2, timing_paths=(3,), timing_samples=4),
}


def add_budget_args(ap) -> None:
    """``--budget`` and the folders it defaults."""
    ap.add_argument("--budget", choices=sorted(BUDGETS), default="full", help="quick: tiny sets, a minute or "
                    "two (the tests); full: what experiments/REPORT.md shows")
    ap.add_argument("--runs", default=None, help="folder of the training runs (default: the budget's)")
    ap.add_argument("--results", default=None, help="folder of the result files (default: the budget's)")


def budget_of(args) -> Budget:
    b = BUDGETS[args.budget]
    return dataclasses.replace(b, runs=args.runs or b.runs, results=args.results or b.results)


# --------------------------------------------------------------------------------------------- sets and runs
def sets_folder(budget: Budget) -> str:
    """Where a budget's sets are made: ``experiments/results/sets`` (full), ``<runs>/sets`` (quick)."""
    return common.SETS if budget.name == "full" else os.path.join(budget.runs, "sets")


def training_set(family: str, budget: Budget) -> str:
    """The training set of a family (seed 0 on the bundled map; the baselines' s1 set at the full budget)."""
    return common.training_set(family, budget.train_count, 0, sets_folder(budget))


def heldout_set(family: str, budget: Budget, zug: bool = False) -> str:
    """Held-out scenarios: the bundled map at seed 999 (never trained on), or Zug, a map never trained on."""
    return common.held_out_set(family, "zug" if zug else "helsinki", budget.heldout_count, 999, sets_folder(budget))


def run_folder(budget: Budget, family: str, algo: str, tag: str = "") -> str:
    return os.path.join(budget.runs, f"{family}{tag}_{algo}_{budget.env_steps}")


def train(algo: str, set_path: str, out: str, budget: Budget, extra: tuple[str, ...] = ()) -> str:
    """``wta train`` of ``budget.seeds`` seeds in one program into ``out`` (:func:`experiments.common.train_run`:
    reused where it finished, resumed where it has a checkpoint)."""
    options = ["--env-steps", str(budget.env_steps), "--seeds", str(budget.seeds), *budget.train_args(algo), *extra]
    return common.train_run(out, algo, set_path, options)


def read_metrics(out: str, name: str = "metrics.csv") -> list[dict]:
    """The rows of a run's ``metrics.csv`` (or of another of its tables, ``name``: ``curve.csv``) as numbers,
    an empty cell as NaN (:func:`wta_jax.training.driver.read_metrics`)."""
    from wta_jax.training.driver import read_metrics as read

    return read(os.path.join(out, name))


def curve(rows: list[dict], key: str, seeds: int, rng_seed: int = 0) -> dict:
    """Per update: env steps, the mean of ``key`` over seeds and its 95 % bootstrap interval over seeds."""
    updates = sorted({int(r["update"]) for r in rows})
    table = np.full((len(updates), seeds), np.nan)
    steps = np.zeros(len(updates))
    pos = {u: i for i, u in enumerate(updates)}
    for r in rows:
        i = pos[int(r["update"])]
        table[i, int(r["seed"])] = r[key]
        steps[i] = r["env_steps"]
    lo, hi = bootstrap_interval(table, rng_seed)
    return {"env_steps": steps.tolist(), "mean": np.nanmean(table, 1).tolist(), "lo": lo.tolist(),
            "hi": hi.tolist(), "per_seed": table.T.tolist()}


def draw_reward_curves(series: dict, out: str, title: str, linear_ylim: tuple[float, float], linear_title: str,
                       ylabel: str = "normalised reward -(J / J* - 1)", suptitle: str | None = None) -> None:
    """Learning curves in two panels against env steps per seed, a symmetric log scale and a linear one (its
    y range ``linear_ylim``): ``series`` maps an algorithm to ``(label, x, mean, lo, hi)``, the band between
    ``lo`` and ``hi`` shaded in the algorithm's colour."""
    from wta_jax.render import plt, save_figure

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax in axes:
        for algo, (label, x, mean, lo, hi) in series.items():
            ax.plot(x, mean, lw=1.4, label=label, color=COLOURS.get(algo))
            ax.fill_between(x, lo, hi, alpha=0.2, color=COLOURS.get(algo), lw=0)
        ax.axhline(0.0, color="k", lw=0.6, ls=":")
        ax.set_xlabel("environment steps per seed")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_yscale("symlog", linthresh=0.1)
    axes[0].set_ylim(top=0.05)
    axes[0].set_ylabel(ylabel)
    axes[0].set_title(title, fontsize=9)
    axes[1].set_ylim(*linear_ylim)
    axes[1].set_title(linear_title, fontsize=9)
    axes[1].legend(fontsize=8, loc="lower right")
    if suptitle:
        fig.suptitle(suptitle, fontsize=9)
    fig.tight_layout()
    save_figure(fig, out, dpi=120)


def bootstrap_interval(table: np.ndarray, rng_seed: int = 0, draws: int = 2000, level: float = 0.95):
    """The ``level`` percentile interval of the mean over the columns (seeds) of ``table [rows, seeds]``,
    resampling the seeds with replacement (the same draws for every row)."""
    rng = np.random.default_rng(rng_seed)
    n = table.shape[1]
    pick = rng.integers(0, n, size=(draws, n))
    means = np.nanmean(table[:, pick], axis=2)  # [rows, draws]
    q = (1 - level) / 2
    return np.nanquantile(means, q, axis=1), np.nanquantile(means, 1 - q, axis=1)


def greedy_scores(policy_path: str, p, data, exact) -> dict:
    """Greedy plans of one exported policy (cover guard on, and off): feasible share and mean gap."""
    from wta_jax.evaluate import gap_to_exact
    from wta_jax.plan import plan_set
    from wta_jax.policy import load_policy

    pol = load_policy(policy_path)
    out = {}
    for guard in (True, False):
        g = gap_to_exact(data, p, *plan_set(pol, p, data, 0, guard=guard), exact)
        out["guarded" if guard else "unguarded"] = {"feasible": g["feasible"], "mean_gap": g["mean_gap"]}
    return out


def myopic_scores(p, data, exact) -> dict:
    """The myopic greedy heuristic's plans of a set (``wta solve --method greedy``): feasible share and mean
    gap, the yardstick of no learning."""
    from wta_jax.evaluate import gap_to_exact
    from wta_jax.solvers import solve

    g = solve("greedy", p, data)
    out = gap_to_exact(data, p, g.target, g.path, exact)
    return {"feasible": out["feasible"], "mean_gap": out["mean_gap"]}


# --------------------------------------------------------------------------------------------- tables
def pct(x: float | None, digits: int = 2) -> str:
    """A share as a percentage, ``n/a`` for None or NaN, no ``-0.00`` from rounding noise."""
    if x is None or not np.isfinite(x):
        return "n/a"
    v = round(100.0 * x, digits)
    return f"{(v if v != 0 else 0.0):.{digits}f}"


def pm(values, scale: float = 1.0, digits: int = 2) -> str:
    """``mean +- sample std`` of finite values (``ddof = 1``; the mean alone for one value, ``n/a`` for none)."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], float) * scale
    if v.size == 0:
        return "n/a"
    if v.size == 1:
        return f"{v.mean():.{digits}f}"
    return f"{v.mean():.{digits}f} +- {v.std(ddof=1):.{digits}f}"
