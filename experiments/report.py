"""``experiments/REPORT.md`` from its template: each ``<!-- include: NAME -->`` line of
``experiments/report_template.md`` is replaced by the artefact's Markdown table (``results/NAME.md``, its
figure links made relative to ``experiments/``), or by a line saying it has not been run and how to run it.
The commentary around the tables is the template's own; the tables always are the results on disk.

    python -m experiments report
"""
from __future__ import annotations

import argparse
import os
import re
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from experiments import suite  # noqa: E402

TEMPLATE = os.path.join(suite.HERE, "report_template.md")
INCLUDE = re.compile(r"^<!-- include: (?P<name>[\w.-]+) -->$")


def render(template: str, results: str, prefix: str = "results/") -> str:
    out = []
    for line in template.splitlines():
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
    ap.add_argument("--results", default=os.path.join(suite.HERE, "results"))
    ap.add_argument("--out", default=os.path.join(suite.HERE, "REPORT.md"))
    args = ap.parse_args(argv)
    from wta_jax.io import atomic_write_text

    with open(args.template, encoding="utf-8") as fh:
        text = render(fh.read(), args.results, os.path.relpath(args.results, os.path.dirname(args.out)) + "/")
    atomic_write_text(args.out, text)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
