"""The report's first table: one row per claim of the paper, its verdict and the evidence, computed from the result
files (never typed in), so that rerunning or re-scoring an artefact updates its rows.

A verdict follows a fixed rule. Where the paper says one method does better than another, each of two measures
of :mod:`experiments.paper.curves` is compared paired by seed (:mod:`experiments.stats`, 95 % t interval):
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

from experiments import common, stats
from experiments.paper import suite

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


def config_differs(algo: str, cfg: dict) -> list[str]:
    """The fields of a run's training config other than ``algo``'s current defaults (a field the run's record
    lacks is one added since, and counts as its default)."""
    want = defaults(algo)
    return sorted(k for k in cfg if k not in BUDGET_KEYS and k in want and cfg[k] != want[k])


def stale(doc: dict | None, algos) -> str | None:
    """Why ``doc`` cannot stand for ``algos`` at their current defaults (None: it can)."""
    if doc is None:
        return "not run"
    algos = sorted(algos)
    missing = [a for a in algos if a not in doc.get("runs", {})]
    if missing:
        return f"no run of {', '.join(missing)}"
    for a in algos:
        cfg = doc["runs"][a].get("train_config")
        if cfg is None:
            return "no recorded config"
        diff = config_differs(a, cfg)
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


def compare(x, y, higher_is_better: bool, scale: float, digits: int) -> tuple[int, str]:
    """``(sign, "-0.15 [-0.78, +0.48]")`` of ``x - y`` paired by seed: -1 where ``x`` is ahead, +1 behind, 0 where
    the interval holds zero, or where there is no interval (fewer than two seeds on both sides, or unequal seeds:
    then the text says so)."""
    if len(x) != len(y):
        return 0, f"seeds differ ({len(x)} v {len(y)})"
    d = stats.paired(x, y)
    if d.n < 2:
        return 0, "fewer than two seeds"
    f = lambda v: f"{v * scale:+.{digits}f}"  # noqa: E731
    return (-d.sign() if higher_is_better else d.sign()), f"{f(d.mean)} [{f(d.lo)}, {f(d.hi)}]"


def better(doc: dict, a: str, b: str, measure: str = "plans") -> tuple[int, str]:
    """``(sign, text)`` of ``a`` against ``b`` in a figure, paired by seed: -1 where ``a`` is ahead, +1 behind, 0
    neither. ``measure``: ``"plans"``, the greedy held-out gap in points (lower is ahead), or ``"curves"``, the
    final training reward, the paper's measure in Figs 5-10 (higher is ahead)."""
    if measure == "plans":
        return compare(gaps(doc, a), gaps(doc, b), False, 100.0, 2)
    return compare(final_rewards(doc, a), final_rewards(doc, b), True, 1.0, 4)


def word(sign: int) -> str:
    """The verdict of "the paper's side is ahead" from the sign of :func:`better`."""
    return {-1: "confirmed", 1: "refuted", 0: "not shown"}[sign]


def judge(doc: dict, pairs: list[tuple[str, str]], label: str) -> tuple[str, list[str]]:
    """The verdict of "each ``a`` does better than its ``b``" on one figure-like record, both measures."""
    parts, evidence = [], []
    for measure in ("plans", "curves"):
        signs, texts = [], []
        for a, b in pairs:
            sign, text = better(doc, a, b, measure)
            signs.append(sign)
            texts.append(f"{a} - {b} {text}")
        parts.append(f"{measure} **{combine(signs)}**")
        evidence.append(f"{label} {measure}: {'; '.join(texts)}")
    return f"{label}: {', '.join(parts)}", evidence


def per_family(results: str, figure: str, pairs: list[tuple[str, str]], longer: bool = False) -> tuple[str, str]:
    """A claim "each ``a`` does better than its ``b``" on ``figure``'s families at the equal budget (and, with
    ``longer``, on s1 at the 4.3 M-step study's): (verdict, evidence)."""
    verdicts, evidence, pending = [], [], {}
    algos = {x for p in pairs for x in p}
    for fam in FAMILIES:
        doc = load(results, f"fig{suite.FIGURE_OF[figure, fam]}_{figure}_{fam}")
        why = stale(doc, algos)
        if why:
            pending.setdefault(why, []).append(fam)
            continue
        v, e = judge(doc, pairs, f"{fam} ({doc['seeds']} x {doc['env_steps_per_seed'] // 1000} k)")
        verdicts.append(v)
        evidence += e
    if longer:
        doc = study_4300k(results, algos)
        if doc is not None:
            v, e = judge(doc, pairs, f"s1 ({doc['seeds']} x {doc['env_steps_per_seed'] / 1e6:.1f} M)")
            verdicts.append(v)
            evidence += e
    steps = suite.BUDGETS["full"].env_steps // 1000
    verdicts += [f"{', '.join(fams)} ({steps} k): pending ({why})" for why, fams in pending.items()]
    return "; ".join(verdicts), "; ".join(evidence) or "none yet"


def study_4300k(results: str, algos) -> dict | None:
    """The baselines study's 4.3 M-step s1 runs as a figure-like record (held-out gaps of the Helsinki set, the
    final training reward of each run's ``curve.csv``), where every run of ``algos`` was trained at its current
    defaults; None otherwise."""
    long = load(results, "baselines_4300k")
    if long is None:
        return None
    doc = {"seeds": long["seeds"], "env_steps_per_seed": long["env_steps_per_seed"], "heldout": {}, "final": {}}
    for a in sorted(algos):
        labels = [f"{a} seed {s}" for s in range(long["seeds"])]
        runs = [long["runs"].get(x) for x in labels]
        if any(r is None for r in runs) or any(x not in long["sets"]["helsinki"] for x in labels):
            return None
        finals = []
        for r in runs:
            folder = os.path.join(common.ROOT, r["folder"])
            with open(os.path.join(folder, "config.json"), encoding="utf-8") as fh:
                if config_differs(a, json.load(fh)["train_config"]):
                    return None
            curve = [row["normalised_reward"] for row in suite.read_metrics(folder, "curve.csv")]
            finals.append(float(np.mean(curve[-max(1, round(0.1 * len(curve))):])))
        doc["heldout"][a] = [{"guarded": {"mean_gap": long["sets"]["helsinki"][x]["mean_gap"]}} for x in labels]
        doc["final"][a] = {"normalised_reward": finals}
    return doc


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
        v, e = per_family(results, "comparison", [("gsppo", b)], longer=True)
        rows.append(Row(f"GSPPO beats {NAMES[b]}", "§6.1, Figs 5-7", v, e, "figs-5-7"))
    v, e = per_family(results, "ablation", [("gsppo", "ppo-ehr"), ("gsppo", "ppo-npe"), ("gsppo", "ppo")])
    rows.append(Row("the full GSPPO is the best of the four variants", "§6.2, Figs 8-10", v, e, "figs-8-10"))
    v, e = per_family(results, "ablation", [("gsppo", "ppo-npe"), ("ppo-ehr", "ppo")])
    rows.append(Row("EHR helps (with it v without it, NPE on and off)", "§6.2", v, e, "figs-8-10"))
    v, e = per_family(results, "ablation", [("gsppo", "ppo-ehr"), ("ppo-npe", "ppo")])
    rows.append(Row("NPE helps (with it v without it, EHR on and off)", "§6.2", v, e, "figs-8-10"))
    v, _ = per_family(results, "ablation", [("ppo-ehr", "ppo"), ("ppo-npe", "ppo")])
    rows.append(Row("each partial variant beats PPO", "§6.2", v, "ppo-ehr - ppo and ppo-npe - ppo: in the two rows "
                    "above", "figs-8-10"))
    rows.append(synergy_row(results))
    return rows


def synergy_row(results: str) -> Row:
    """"EHR and NPE collaborate synergistically": the interaction (gsppo - ppo-ehr) - (ppo-npe - ppo), NPE's
    effect with the GRU minus without it, paired by seed; positive on the curves / negative on the plans is
    synergy."""
    claim, verdicts, evidence = "EHR and NPE work together (synergy)", [], []
    for fam in FAMILIES:
        doc = load(results, f"fig{suite.FIGURE_OF['ablation', fam]}_ablation_{fam}")
        why = stale(doc, ("gsppo", "ppo-ehr", "ppo-npe", "ppo"))
        if why:
            verdicts.append(f"{fam}: pending ({why})")
            continue
        parts = []
        for measure, get, higher, scale, digits in (("plans", gaps, False, 100.0, 2),
                                                    ("curves", final_rewards, True, 1.0, 4)):
            x = np.subtract(get(doc, "gsppo"), get(doc, "ppo-ehr"))
            y = np.subtract(get(doc, "ppo-npe"), get(doc, "ppo"))
            sign, text = compare(list(x), list(y), higher, scale, digits)
            parts.append(f"{measure} **{word(sign)}**")
            evidence.append(f"{fam} {measure}: interaction {text}")
        verdicts.append(f"{fam}: {', '.join(parts)}")
    return Row(claim, "§6.2", "; ".join(verdicts), "; ".join(evidence) + " (NPE's effect with the GRU minus "
               "without it)", "figs-8-10")


def generalisation_row(results: str) -> Row:
    """"The model can still be directly invoked ... without the need for replanning": a trained policy's greedy
    plans of scenarios it never trained on, and of a map it never trained on, against the myopic heuristic."""
    claim = "a trained policy plans unseen scenarios and maps without retraining"
    doc = load(results, "fig8_ablation_s1")
    why = stale(doc, ("gsppo",))
    if why:
        return Row(claim, "§6.3", f"pending ({why})", "", "figs-8-10")
    g, z = gaps(doc, "gsppo"), gaps(doc, "gsppo", "heldout_zug")
    mg, mz = doc["myopic"]["heldout"]["mean_gap"], doc["myopic"]["heldout_zug"]["mean_gap"]
    ok = stats.against(g, mg).sign() < 0 and stats.against(z, mz).sign() < 0
    return Row(claim, "§6.3", f"**{'confirmed' if ok else 'not shown'}** (s1, {budget_text(doc)})",
               f"GSPPO's greedy gap on unseen Helsinki scenarios {suite.pm(g, 100)} %, on Zug (a map never trained "
               f"on) {suite.pm(z, 100)} %; the myopic heuristic {100 * mg:.2f} / {100 * mz:.2f} %", "figs-8-10")


def plateau_row(results: str) -> Row:
    """"GSPPO's average reward ... plateaus near zero": the final training reward at each budget."""
    claim = "GSPPO's training reward plateaus near zero (the optimum)"
    doc, long = load(results, "fig5_comparison_s1"), study_4300k(results, ("gsppo",))
    parts = []
    if not stale(doc, ("gsppo",)):
        parts.append(f"{budget_text(doc)}: {suite.pm(final_rewards(doc, 'gsppo'), digits=3)}")
    if long is not None:
        parts.append(f"{budget_text(long)}: {suite.pm(final_rewards(long, 'gsppo'), digits=3)}")
    if not parts:
        return Row(claim, "§6.1, Fig. 5", "pending (not run)", "", "figs-5-7")
    return Row(claim, "§6.1, Fig. 5", "**not reached at these budgets**",
               "s1 final training reward (0 is the optimum; sampled episodes), " + "; ".join(parts), "figs-5-7")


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
    v = "confirmed" if all(grows) else "not shown" if not any(grows) else "partly confirmed"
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
                  f"gap to the optimum on {doc['heldout_scenarios']} held-out s1 scenarios: gsppo {suite.pm(g, 100)} % v "
                  f"AGA {100 * doc['rows']['aga']['mean_gap']:.2f} %, {100 * d.mean:+.2f} [{100 * d.lo:+.2f}, "
                  f"{100 * d.hi:+.2f}] points; on total time alone AGA's plans are "
                  f"ahead ({doc['rows']['aga']['T']:.3f} v {np.mean([doc['rows'][x]['T'] for x in doc['per_seed']['gsppo']]):.3f} "
                  f"times the optimum's)", "table-3")
    else:
        aga = Row("GSPPO plans better than AGA", "§6.3, Table 3", f"pending ({why})", "", "table-3")
    return [aga, headline_row(doc, stale(doc, ("gsppo", "rainbow", "sac")))]


def headline_row(doc: dict | None, why: str | None) -> Row:
    """The abstract's 33.54 / 51.96 / 40.71 %: GSPPO's reduction against the mean of Rainbow DQN and SAC in
    Table 3 (the one comparison that reproduces all three from the paper's own table); ours the same way."""
    claim = "abstract: 33.54 % shorter paths, 51.96 % lower threat, 40.71 % faster (against 'the benchmark')"
    derived = "the paper's figures are (mean(Rainbow, SAC) - GSPPO) / mean(Rainbow, SAC) of its own Table 3"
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
                f"pair; the paper's own Table 4 measures at most about 3,100 times (10 paths: 6,254 s v 2 s; at 20 "
                f"paths only a bound, more than 3,800 times)",
                "tables-4-5")
    lower = all(p < a for p, a in cpu.values())
    use = Row("lower CPU use than AGA", "Table 5", f"**{'confirmed' if lower else 'refuted'}**",
              ", ".join(f"{k} path{'' if k == '1' else 's'} {100 * p:.0f} % v {100 * a:.0f} %"
                        for k, (p, a) in cpu.items())
              + f" of {doc['cores']} cores", "tables-4-5")
    return [speed, use]


def weights_row(results: str) -> Row:
    """The paper's four statements of §6.4: at 0.7 on ``beta1`` / ``beta2`` / ``beta4`` the plans lower time /
    threat / dynamic impact, at ``beta3`` more units stay in reserve; tested on each setting's mean over the
    held-out scenarios against the other settings, for the exact optimum (a property of the cost ``J``) and for
    the policies trained at each setting."""
    doc = load(results, "fig11_14_weights")
    claim = "the cost weights shift the plans towards the weighted term"
    if doc is None:
        return Row(claim, "§6.4, Figs 11-14", "pending (not run)", "", "figs-11-14")
    settings = sorted(doc["settings"], key=lambda s: s["setting"])

    def holds(planner: str) -> list[bool]:
        parts = np.array([s["planners"][planner]["parts"] for s in settings])  # [setting, part]
        reserve = np.array([s["planners"][planner]["reserve"] for s in settings])
        return [int(np.argmax(reserve)) == b if b == 2 else int(np.argmin(parts[:, b])) == b
                for b in range(len(settings))]

    exact, trained = holds("exact"), holds("policy trained at this setting")
    default = np.array([s["planners"]["default-weight policy"]["parts"] for s in settings])
    moved = float(np.ptp(default, axis=0).max())
    which = lambda ok: ", ".join(f"beta{b + 1}" for b, x in enumerate(ok) if x) or "none"  # noqa: E731
    recorded = all("train_config" in s["run"] for s in settings)
    policy = (f"policies trained at each setting: {which(trained)}" if recorded else
              "the trained policies' part pending (no recorded config)")
    return Row(claim, "§6.4, Figs 11-14", f"**confirmed for the exact optimum at {sum(exact)} of {len(exact)}**; "
               f"{policy}",
               f"the statement of each weight (time, threat, reserve, dynamic impact) holds for the optimum at "
               f"{which(exact)}, for the trained policies at {which(trained)}; the default-weight policy's terms move "
               f"by at most {moved:.3f} across the settings", "figs-11-14")


def plasticity_row(results: str) -> Row:
    doc = load(results, "plasticity")
    claim = "NPE keeps plasticity when the task shifts"
    if doc is None:
        return Row(claim, "§5.2, §6.2", "pending (not run)", "", "plasticity")
    a = doc["analysis"]
    warm, npe = a["warm"]["summary"]["after_first"], a["npe"]["summary"]["minus_warm"]
    lost = warm["lo"] > 0  # a warm-started network worse than a fresh one: plasticity lost
    v = "not testable here: no plasticity loss arose" if not lost else (
        "confirmed" if npe["hi"] < 0 else "refuted" if npe["lo"] > 0 else "not shown")
    return Row(claim, "§5.2, §6.2", f"**{v}**",
               f"{len(doc['rounds']) - 1} task switches, held-out gap: warm-started minus fresh network "
               f"{100 * warm['mean']:+.2f} points (95 % bootstrap interval {100 * warm['lo']:+.2f} to "
               f"{100 * warm['hi']:+.2f}); NPE minus warm {100 * npe['mean']:+.2f} ({100 * npe['lo']:+.2f} to "
               f"{100 * npe['hi']:+.2f})",
               "plasticity")


def rows(results: str) -> list[Row]:
    return [plateau_row(results), *rl_rows(results), scale_row(results), generalisation_row(results),
            *table3_rows(results), *timing_rows(results),
            weights_row(results), plasticity_row(results),
            Row("abstract: 94.16 % higher convergence performance", "abstract; §7",
                "**not testable**: the paper defines neither the measure nor its baseline, and no table of it "
                "gives it", "the learning curves' final normalised rewards are compared in Figs 5-10 instead",
                "headline-figures")]


def table(results: str) -> list[str]:
    lines = ["| the paper's claim | where | verdict | evidence: paired difference by seed [95 % interval]; plans in "
             "points of held-out gap (lower is better), curves in final training reward (higher is better) |",
             "| --- | --- | --- | --- |"]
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
    head = [f"| algorithm | {fig5['env_steps_per_seed']:,} steps x {fig5['seeds']} seeds: gap % | minus GSPPO [95 % "
            f"interval] |"
            if short else "| algorithm | 573,440 steps: gap % | minus GSPPO |",
            f" {long['env_steps_per_seed']:,} steps x {long['seeds']} seeds: gap % | minus GSPPO [95 % interval] |"
            if long else
            " 4.3 M steps | |"]
    lines = ["".join(head), "| --- | --- | --- | --- | --- |"]

    def cells(table: dict, a: str) -> str:
        if a not in table:
            return "pending | "
        if a == "gsppo":
            return f"{suite.pm(table[a], 100)} | "
        return f"{suite.pm(table[a], 100)} | {compare(table[a], table['gsppo'], False, 100.0, 2)[1]}"

    for a in algos:
        lines.append(f"| {a} | {cells(short, a)} | {cells(longer, a)} |")
    orders = [f"{name}: {' < '.join(sorted(table, key=lambda a: np.mean(table[a])))}"
              for name, table in (("573 k steps", short), ("4.3 M steps", longer)) if table]
    return [*lines, "", "Mean held-out gap, lowest first: " + "; ".join(orders) + "."]
