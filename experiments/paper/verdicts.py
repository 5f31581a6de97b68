"""The report's first table: one row per claim of the paper, its verdict and the evidence, computed from the result
files (never typed in), so that rerunning or re-scoring an artefact updates its rows.

A verdict follows a fixed rule. Where the paper says one method does better than another, each of two measures
of :mod:`experiments.paper.curves` is compared paired by seed (:mod:`experiments.paper.stats`, 95 % t interval):
**plans**, the greedy gap on the bundled map's held-out scenarios (lower is better), and **curves**, the final
training reward of the learning curves, the paper's own measure in Figs 5-10 (higher is better). **Confirmed**
where the whole interval favours the paper's side, **refuted** where it favours the other, **not shown** where it
holds zero (a claim of several comparisons: **partly confirmed** / **partly refuted** where some are and the
rest not shown, **mixed** where they disagree). A figure counts only when every run in it was trained at its
algorithm's current defaults (its ``config.json`` equal to ``wta train --algo A --print-config`` but for the
budget); one trained at earlier defaults, or not run, leaves its part of the row **pending**.
"""
from __future__ import annotations

import dataclasses
import json
import os

import numpy as np

from experiments.paper import stats, suite

BUDGET_KEYS = ("env_steps", "updates", "diagnostics", "algo")  # what a budget sets, not the algorithm
FAMILIES = ("s1", "s2", "s3")
BASELINES = ("rainbow", "sac", "crossq")
NAMES = {"rainbow": "Rainbow DQN", "sac": "SAC", "crossq": "CrossQ"}


@dataclasses.dataclass(frozen=True)
class Row:
    claim: str
    where: str  # in the paper
    verdict: str
    evidence: str
    section: str  # anchor of the report's section


def load(results: str, name: str) -> dict | None:
    path = os.path.join(results, name + ".json")
    if not os.path.exists(path):
        return None
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


def defaults(algo: str) -> dict:
    from wta_jax.agents.registry import config_class

    return dataclasses.asdict(config_class(algo)())


def stale(doc: dict | None, algos) -> str | None:
    """Why ``doc`` cannot stand for ``algos`` at their current defaults (None: it can)."""
    if doc is None:
        return "not run"
    missing = [a for a in algos if a not in doc.get("runs", {})]
    if missing:
        return f"no run of {', '.join(missing)}"
    for a in algos:
        cfg = doc["runs"][a].get("train_config")
        if cfg is None:
            return "trained at earlier defaults"
        want = defaults(a)
        diff = sorted(k for k in set(cfg) | set(want) if k not in BUDGET_KEYS and cfg.get(k) != want.get(k))
        if diff:
            return f"{a} trained with {', '.join(diff)} other than its defaults"
    return None


def gaps(doc: dict, algo: str, key: str = "heldout") -> list[float]:
    """Each seed's greedy held-out gap (cover guard on) of ``algo`` in a figure."""
    return [s["guarded"]["mean_gap"] for s in doc[key][algo]]


def budget_text(doc: dict) -> str:
    return f"{doc['seeds']} seeds x {doc['env_steps_per_seed']:,} steps"


def final_rewards(doc: dict, algo: str) -> list[float]:
    """Each seed's final training reward of ``algo`` in a figure (its curve's last tenth of updates)."""
    return list(doc["final"][algo]["normalised_reward"])


def better(doc: dict, a: str, b: str, measure: str = "plans") -> tuple[int, str]:
    """``(sign, text)``: -1 where ``a`` is ahead of ``b`` (paired by seed), +1 behind, 0 neither. ``measure``:
    ``"plans"``, the greedy held-out gap (lower is ahead), or ``"curves"``, the final training reward, the
    paper's measure in Figs 5-10 (higher is ahead)."""
    if measure == "plans":
        x, y, scale, unit, fmt = gaps(doc, a), gaps(doc, b), 100.0, " points", lambda v: f"{suite.pm(v, 100)} %"
        d = stats.paired(x, y)
        return d.sign(), f"{a} {fmt(x)} v {b} {fmt(y)}, {d.text(scale, unit)}"
    x, y = final_rewards(doc, a), final_rewards(doc, b)
    d = stats.paired(x, y)
    return -d.sign(), (f"{a} {suite.pm(x, digits=4)} v {b} {suite.pm(y, digits=4)}, "
                       f"{d.text(1.0, '', 4)}")


def word(sign: int) -> str:
    """The verdict of "the paper's side is ahead" from the sign of :func:`better`."""
    return {-1: "confirmed", 1: "refuted", 0: "not shown"}[sign]


def per_family(results: str, figure: str, pairs: list[tuple[str, str]]) -> tuple[str, str]:
    """A claim "each ``a`` does better than its ``b``" over the families of ``figure``, on both measures (the
    held-out plans and the training curves): (verdict, evidence)."""
    verdicts, evidence = [], []
    for fam in FAMILIES:
        doc = load(results, f"fig{suite.FIGURE_OF[figure, fam]}_{figure}_{fam}")
        why = stale(doc, {x for p in pairs for x in p})
        if why:
            verdicts.append(f"{fam}: pending ({why})")
            continue
        parts = []
        for measure in ("plans", "curves"):
            signs = []
            for a, b in pairs:
                sign, text = better(doc, a, b, measure)
                signs.append(sign)
                evidence.append(f"{fam} {'held-out gap' if measure == 'plans' else 'final training reward'}: {text}")
            parts.append(f"{measure} **{combine(signs)}**")
        verdicts.append(f"{fam}: {', '.join(parts)} ({budget_text(doc)})")
    return "; ".join(verdicts), "; ".join(evidence) or "none yet"


def combine(signs: list[int]) -> str:
    """One verdict of several comparisons: each ``-1`` (the paper's side ahead), ``+1`` (behind) or ``0``."""
    if all(s < 0 for s in signs):
        return "confirmed"
    if all(s > 0 for s in signs):
        return "refuted"
    if -1 in signs and 1 in signs:
        return "mixed"
    return "partly confirmed" if -1 in signs else "partly refuted" if 1 in signs else "not shown"


def rl_rows(results: str) -> list[Row]:
    rows = []
    for b in BASELINES:
        v, e = per_family(results, "comparison", [("gsppo", b)])
        rows.append(Row(f"GSPPO beats {NAMES[b]}", "§6.1, Figs 5-7", v, e, "figs-5-7"))
    v, e = per_family(results, "ablation", [("gsppo", "ppo")])
    rows.append(Row("the full GSPPO beats plain PPO", "§6.2, Figs 8-10", v, e, "figs-8-10"))
    v, e = per_family(results, "ablation", [("gsppo", "ppo-npe"), ("ppo-ehr", "ppo")])
    rows.append(Row("EHR helps (with it v without it, NPE on and off)", "§6.2", v, e, "figs-8-10"))
    v, e = per_family(results, "ablation", [("gsppo", "ppo-ehr"), ("ppo-npe", "ppo")])
    rows.append(Row("NPE helps (with it v without it, EHR on and off)", "§6.2", v, e, "figs-8-10"))
    v, e = per_family(results, "ablation", [("ppo-ehr", "ppo"), ("ppo-npe", "ppo")])
    rows.append(Row("each partial variant beats PPO", "§6.2", v, e, "figs-8-10"))
    return rows


def scale_row(results: str) -> Row:
    """"Baselines degrade with scale": each baseline's gap over GSPPO's, s1 against s2 and s3."""
    docs = {f: load(results, f"fig{suite.FIGURE_OF['comparison', f]}_comparison_{f}") for f in FAMILIES}
    why = {f: stale(d, ("gsppo", *BASELINES)) for f, d in docs.items()}
    if any(why.values()):
        return Row("the baselines degrade with scale (s2, s3) while GSPPO holds", "§6.1, Figs 6-7",
                   "pending (" + "; ".join(f"{f}: {w}" for f, w in why.items() if w) + ")", "", "figs-5-7")
    budgets = {budget_text(d) for d in docs.values()}
    evidence, grows = [], []
    for b in BASELINES:
        excess = {f: stats.paired(gaps(d, b), gaps(d, "gsppo")) for f, d in docs.items()}
        evidence.append(f"{b} minus gsppo: " + ", ".join(f"{f} {100 * x.mean:+.2f}" for f, x in excess.items())
                        + " points")
        grows.append(all(excess[f].mean > excess["s1"].mean and excess[f].sign() > 0 for f in ("s2", "s3")))
    v = "confirmed" if all(grows) else "refuted" if not any(grows) else "mixed"
    if len(budgets) > 1:
        v += " (families at different budgets)"
    return Row("the baselines degrade with scale (s2, s3) while GSPPO holds", "§6.1, Figs 6-7", f"**{v}**",
               "; ".join(evidence), "figs-5-7")


def table3_rows(results: str) -> list[Row]:
    doc = load(results, "table3")
    why = stale(doc, ("gsppo",))
    if not why:
        g = [doc["rows"][x]["mean_gap"] for x in doc["per_seed"]["gsppo"]]
        d = stats.against(g, doc["rows"]["aga"]["mean_gap"])
        aga = Row("GSPPO plans better than AGA", "§6.3, Table 3", f"**{word(d.sign())}** ({budget_text(doc)})",
                  f"gsppo {suite.pm(g, 100)} % v AGA {100 * doc['rows']['aga']['mean_gap']:.2f} % above the "
                  f"optimum on {doc['heldout_scenarios']} held-out s1 scenarios; difference {d.text()}", "table-3")
    else:
        aga = Row("GSPPO plans better than AGA", "§6.3, Table 3", f"pending ({why})", "", "table-3")
    return [aga, headline_row(doc, stale(doc, ("gsppo", "rainbow", "sac")))]


def headline_row(doc: dict | None, why: str | None) -> Row:
    """The abstract's 33.54 / 51.96 / 40.71 %: GSPPO's reduction against the mean of Rainbow DQN and SAC in
    Table 3 (the one comparison that reproduces all three from the paper's own table); ours the same way."""
    claim = "abstract: 33.54 % shorter paths, 51.96 % lower threat, 40.71 % faster (against 'the benchmark')"
    derived = ("the paper's three figures are (mean(Rainbow, SAC) - GSPPO) / mean(Rainbow, SAC) of its Table 3, "
               "the only combination of its rows that gives all three")
    if why:
        return Row(claim, "abstract; §7", f"pending ({why})", derived, "headline-figures")
    mean = lambda algo, k: float(np.mean([doc["rows"][x][k] for x in doc["per_seed"][algo]]))  # noqa: E731
    ours = []
    for k, name in (("path_length", "path length"), ("M", "threat"), ("T", "total time")):
        ref = (mean("rainbow", k) + mean("sac", k)) / 2
        ours.append(f"{name} {100 * (ref - mean('gsppo', k)) / ref:.1f} %")
    lower = all(mean("gsppo", k) < (mean("rainbow", k) + mean("sac", k)) / 2 for k in ("path_length", "M", "T"))
    return Row(claim, "abstract; §7", f"**{'direction confirmed' if lower else 'refuted'}**; sizes not "
               "comparable (the paper's normalisation is unstated)",
               f"{derived}; ours, on ratios to the exact optimum: " + ", ".join(ours), "headline-figures")


def timing_rows(results: str) -> list[Row]:
    doc = load(results, "table4_5")
    if doc is None:
        return [Row("planning four orders of magnitude faster than online planning", "abstract; Table 4",
                    "pending (not run)", "", "tables-4-5")]
    by = doc["by_paths"]
    ratio = {k: np.median(v["methods"]["aga"]["wall_s"]) / np.median(v["methods"]["policy greedy"]["wall_s"])
             for k, v in by.items()}
    cpu = {k: (v["methods"]["policy greedy"]["cpu_utilisation"], v["methods"]["aga"]["cpu_utilisation"])
           for k, v in by.items()}
    lo, hi = min(ratio.values()), max(ratio.values())
    speed = Row("planning four orders of magnitude faster than online planning (AGA)", "abstract; Table 4",
                f"**{'confirmed' if lo >= 1e4 else 'refuted'}**: {lo:.0f}-{hi:.0f} times faster here",
                f"median wall time of one scenario, AGA over the policy's greedy plan, at {', '.join(by)} paths per "
                f"pair; the paper's own Table 4 gives at most about 3,100 times (10 paths: 6,254 s v 2 s)",
                "tables-4-5")
    lower = all(p < a for p, a in cpu.values())
    use = Row("lower CPU use than AGA", "Table 5", f"**{'confirmed' if lower else 'refuted'}**",
              ", ".join(f"{k} paths {100 * p:.0f} % v {100 * a:.0f} %" for k, (p, a) in cpu.items())
              + f" of {doc['cores']} cores", "tables-4-5")
    return [speed, use]


def weights_row(results: str) -> Row:
    """The paper's four statements of §6.4: at 0.7 on ``beta1`` / ``beta2`` / ``beta4`` the plans lower time /
    threat / dynamic impact, at ``beta3`` more units stay in reserve; tested on each setting's mean over the
    held-out scenarios against the other settings."""
    doc = load(results, "fig11_14_weights")
    claim = "the cost weights shift the plans towards the weighted term"
    if doc is None:
        return Row(claim, "§6.4, Figs 11-14", "pending (not run)", "", "figs-11-14")
    settings = doc["settings"]

    def holds(planner: str) -> list[bool]:
        parts = np.array([s["planners"][planner]["parts"] for s in settings])  # [setting, part]
        reserve = np.array([s["planners"][planner]["reserve"] for s in settings])
        return [int(np.argmax(reserve)) == b if b == 2 else int(np.argmin(parts[:, b])) == b
                for b in range(len(settings))]

    exact, trained = holds("exact"), holds("policy trained at this setting")
    default = np.array([s["planners"]["default-weight policy"]["parts"] for s in settings])
    moved = float(np.abs(default - default[0]).max())
    which = lambda ok: ", ".join(f"beta{b + 1}" for b, x in enumerate(ok) if x) or "none"  # noqa: E731
    v = (f"**confirmed for the optimum at {sum(exact)} of {len(exact)} weights**; a policy follows them only "
         f"where it is trained at them")
    return Row(claim, "§6.4, Figs 11-14", v,
               f"statement holds (time, threat, reserve, dynamic impact at beta1..beta4) for the exact optimum at "
               f"{which(exact)}, for the policies trained at each setting at {which(trained)}; the default-weight "
               f"policy (it does not observe beta) moves its terms by at most {moved:.3f}; its policies were "
               f"trained before runs recorded their config", "figs-11-14")


def plasticity_row(results: str) -> Row:
    doc = load(results, "plasticity")
    claim = "NPE keeps plasticity when the task shifts"
    if doc is None:
        return Row(claim, "§5.2, §6.2", "pending (not run)", "", "plasticity")
    a = doc["analysis"]
    warm, npe = a["warm"]["summary"]["after_first"], a["npe"]["summary"]["minus_warm"]
    lost = warm["lo"] > 0  # a warm-started network worse than a fresh one: plasticity lost
    v = "not testable here: no plasticity loss arose" if not lost else (
        "confirmed" if npe["hi"] < 0 else "not shown")
    return Row(claim, "§5.2, §6.2", f"**{v}**",
               f"{len(doc['rounds'])} task switches: warm-started minus fresh network "
               f"{100 * warm['mean']:+.2f} points (95 % interval {100 * warm['lo']:+.2f} to {100 * warm['hi']:+.2f}); "
               f"NPE minus warm {100 * npe['mean']:+.2f} ({100 * npe['lo']:+.2f} to {100 * npe['hi']:+.2f})",
               "plasticity")


def rows(results: str) -> list[Row]:
    return [*rl_rows(results), scale_row(results), *table3_rows(results), *timing_rows(results),
            weights_row(results), plasticity_row(results),
            Row("abstract: 94.16 % higher convergence performance", "abstract; §7",
                "**not testable**: the paper defines neither the measure nor its baseline, and no table of it "
                "gives it", "the learning curves' final normalised rewards are compared in Figs 5-10 instead",
                "headline-figures")]


def table(results: str) -> list[str]:
    lines = ["| the paper's claim | where | verdict | evidence (mean +- sample std over seeds; paired difference "
             "with its 95 % interval) |", "| --- | --- | --- | --- |"]
    for r in rows(results):
        lines.append(f"| [{r.claim}](#{r.section}) | {r.where} | {r.verdict} | {r.evidence} |")
    return lines


def budgets(results: str) -> list[str]:
    """The RL algorithms on s1 at the two budgets: the equal-steps comparison of Fig. 5 (573,440 steps) and the
    baselines study's 4.3 M steps (``baselines_4300k.json``), each algorithm's held-out gap and its paired
    difference from GSPPO's, the order at each budget."""
    fig5, long = load(results, "fig5_comparison_s1"), load(results, "baselines_4300k")
    algos = ("gsppo", "ppo", *BASELINES)
    short = {a: gaps(fig5, a) for a in algos if not stale(fig5, ("gsppo", a))}
    longer = {}
    if long is not None:
        for a in algos:
            seeds = sorted(k for k in long["sets"]["helsinki"] if k.startswith(f"{a} seed ") and
                           not k.endswith("unguarded"))
            longer[a] = [long["sets"]["helsinki"][k]["mean_gap"] for k in seeds]
    head = [f"| algorithm | {fig5['env_steps_per_seed']:,} steps x {fig5['seeds']} seeds: gap % | minus GSPPO |"
            if short else "| algorithm | 573,440 steps: gap % | minus GSPPO |",
            f" {long['env_steps_per_seed']:,} steps x {long['seeds']} seeds: gap % | minus GSPPO |" if long else
            " 4.3 M steps | |"]
    lines = ["".join(head), "| --- | --- | --- | --- | --- |"]

    def cells(table: dict, a: str) -> str:
        if a not in table:
            return "pending | "
        if a == "gsppo":
            return f"{suite.pm(table[a], 100)} | "
        return f"{suite.pm(table[a], 100)} | {stats.paired(table[a], table['gsppo']).text()}"

    for a in algos:
        lines.append(f"| {a} | {cells(short, a)} | {cells(longer, a)} |")
    orders = [f"{name}: {' < '.join(sorted(table, key=lambda a: np.mean(table[a])))}"
              for name, table in (("573 k steps", short), ("4.3 M steps", longer)) if table]
    return [*lines, "", "Mean held-out gap, lowest first: " + "; ".join(orders) + "."]
