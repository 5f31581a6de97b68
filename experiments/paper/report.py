"""``experiments/REPORT.md`` from its template: each ``<!-- include: NAME -->`` line of
``experiments/paper/report_template.md`` is replaced by the artefact's Markdown table (``results/NAME.md``, its
figure links made relative to ``experiments/``), or by a line saying it has not been run and how to run it;
``<!-- verdicts -->`` by the claims' verdicts (:mod:`experiments.paper.verdicts`), ``<!-- budgets -->`` by s1's
RL algorithms at both budgets, and ``<!-- wall-times -->`` by each artefact's budget and wall time.
The commentary around the tables is the template's own; the tables always are the results on disk.

    python -m experiments report
"""
from __future__ import annotations

import argparse
import os
import re

from experiments import common
from experiments.paper import verdicts

TEMPLATE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "report_template.md")
INCLUDE = re.compile(r"^<!-- include: (?P<name>[\w.-]+) -->$")


ARTEFACTS = ("fig5_comparison_s1", "fig6_comparison_s2", "fig7_comparison_s3", "fig8_ablation_s1",
             "fig9_ablation_s2", "fig10_ablation_s3", "table3", "table4_5", "fig11_14_weights", "plasticity")


def wall_times(results: str) -> list[str]:
    """A table of each artefact's budget and wall time, from its JSON."""
    import json

    lines = ["| artefact | budget | training runs (their wall time, all seeds of a run in one program) | script "
             "wall time |", "| --- | --- | --- | --- |"]
    for name in ARTEFACTS:
        path = os.path.join(results, name + ".json")
        if not os.path.exists(path):
            lines.append(f"| {name} | not run | | |")
            continue
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
        if "study" in doc:  # the plasticity study: every network in one program per architecture
            st = doc["study"]
            budget = (f"{len(doc['rounds'])} rounds x {st['updates']} updates, {len(doc['conditions'])} conditions x "
                      f"{st['seeds']} seeds")
            trained = "every network in one program per architecture"
            script = f"{doc['study_seconds'] / 60:.1f} min (the rounds)"
        else:
            runs = dict(doc.get("runs", {}))
            for i, row in enumerate(doc.get("settings", [])):
                runs[f"beta{row.get('setting', i + 1)}"] = row["run"]
            trained = ", ".join(f"{k} {r['seconds'] / 60:.1f} min" for k, r in runs.items()) or "none"
            script = f"{doc['script_seconds'] / 60:.1f} min" if "script_seconds" in doc else "not recorded"
            if runs and set(doc.get("reused_runs", ())) >= set(runs):  # this script's run only scored them
                script += " (scoring only: every run reused)"
            seeds = doc.get("weights_seeds", doc.get("seeds"))  # the cost-weight runs train fewer seeds
            budget = (f"{seeds} seeds x {doc.get('env_steps_per_seed', 0):,} steps" if runs else
                      f"{doc.get('repeats', '')} repeats")
        lines.append(f"| {name} | {budget} | {trained} | {script} |")
    return lines


def render(template: str, results: str, prefix: str = "results/") -> str:
    out = []
    for line in template.splitlines():
        if line.strip() == "<!-- wall-times -->":
            out.extend(wall_times(results))
            continue
        if line.strip() == "<!-- verdicts -->":
            out.extend(verdicts.table(results))
            continue
        if line.strip() == "<!-- budgets -->":
            out.extend(verdicts.budgets(results))
            continue
        m = INCLUDE.match(line.strip())
        if not m:
            out.append(line)
            continue
        path = os.path.join(results, m["name"] + ".md")
        if not os.path.exists(path):
            out.append(f"*`{m['name']}` has not been run yet (see the commands above).*")
            continue
        with open(path, encoding="utf-8") as fh:
            text = fh.read().rstrip()
        out.append(re.sub(r"\]\((?!https?:|/)([^)]+\.png)\)", rf"]({prefix}\1)", text))
    return "\n".join(out) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--template", default=TEMPLATE)
    ap.add_argument("--results", default=common.RESULTS)
    ap.add_argument("--out", default=os.path.join(common.HERE, "REPORT.md"))
    args = ap.parse_args(argv)
    from wta_jax.io import atomic_write_text

    with open(args.template, encoding="utf-8") as fh:
        text = render(fh.read(), args.results, os.path.relpath(args.results, os.path.dirname(args.out)) + "/")
    atomic_write_text(args.out, text)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
