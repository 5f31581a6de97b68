"""Why the soft actor-critics (discrete SAC, CrossQ) keep too few units in reserve: short runs of each suspect.

    python experiments/soft_entropy.py                       # the entropy: 300 updates a run (537,600 env steps)
    python experiments/soft_entropy.py --variants 'sac, flat' 'sac, actor mean' 'crossq, flat' \
        'crossq, actor mean' --name soft_actor_q              # the twin critics' minimum

At 1.79 M env steps both algorithms kept 0.8 units a plan in reserve on the validation set, the exact optimum
about twice as many. Suspects:

* **the entropy** (``--entropy branch``): with the flat entropy, a target reached by ``L`` near-equal paths
  offers up to ``log L`` more entropy than the reserve (one action), so the soft value of sending a unit
  exceeds that of keeping it by up to ``alpha log L``;
* **the twins' minimum** (``--actor-q mean``): the policy reads ``min(Q_1, Q_2)``, the more pessimistic the
  more the twins disagree, which they do most on actions rarely taken -- and the reserve is one action in
  about 60;
* **credit assignment** (``--n-step 3`` or ``7``): the units they never keep are the zh and hq, the first two
  decisions, whose worth shows only in the final ``J``; one-step soft targets carry it back one step per
  bootstrap (``--name soft_n_step``);
* **exploration** (``--explore 0.1`` or ``0.3``): at a temperature near 0.01 the actor is almost greedy in ``Q``;
  once keeping the zh looks bad it is hardly tried again, and nothing corrects the estimate. A share of the
  rollout's actions is a uniformly random legal choice, reserve or a target (``--name soft_explore``);
* **the actor's loss** (``--actor-loss forward-kl``): ``experiments/soft_reserve_probe.py`` found the critics
  rating the zh's reserve best while the actor gives it ``e^-20``, where SAC's reverse-KL gradient vanishes;
  the forward KL's does not (``--name soft_actor_loss``).

Each run is ``wta train --algo A`` at A's defaults but for the variant's option; the table is :mod:`screen`'s
(validation set, never the held-out ones), written to ``experiments/results/<name>.json`` and ``.md``.
"""
from __future__ import annotations

import argparse
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)

import screen  # noqa: E402

# name -> (algorithm, wta train options, what it is)
VARIANTS = {
    "sac, flat": ("sac", ["--entropy", "flat"], "the flattened action's entropy (Christodoulou 2019)"),
    "sac, branch": ("sac", ["--entropy", "branch"], "the choice's entropy: reserve or which target"),
    "crossq, flat": ("crossq", ["--entropy", "flat"], ""),
    "crossq, branch": ("crossq", ["--entropy", "branch"], ""),
    "sac, actor mean": ("sac", ["--actor-q", "mean"], "the policy reads the twins' mean, not their minimum"),
    "crossq, actor mean": ("crossq", ["--actor-q", "mean"], ""),
    "sac, 3-step": ("sac", ["--n-step", "3"], "n-step soft targets (Rainbow's n)"),
    "sac, 7-step": ("sac", ["--n-step", "7"], "... over the whole s1 episode (7 units)"),
    "crossq, 3-step": ("crossq", ["--n-step", "3"], ""),
    "crossq, 7-step": ("crossq", ["--n-step", "7"], ""),
    "sac, explore 0.1": ("sac", ["--explore", "0.1"], "a tenth of the actions a uniformly random legal choice"),
    "sac, explore 0.3": ("sac", ["--explore", "0.3"], "... three tenths"),
    "crossq, explore 0.1": ("crossq", ["--explore", "0.1"], ""),
    "crossq, explore 0.3": ("crossq", ["--explore", "0.3"], ""),
    "sac, forward kl": ("sac", ["--actor-loss", "forward-kl"], "the actor fits softmax(Q / alpha) (forward KL)"),
    "crossq, forward kl": ("crossq", ["--actor-loss", "forward-kl"], ""),
    "sac, forward kl, explore 0.3": ("sac", ["--actor-loss", "forward-kl", "--explore", "0.3"],
                                     "both: the critics see the reserve taken, the actor follows them"),
    "crossq, forward kl, explore 0.3": ("crossq", ["--actor-loss", "forward-kl", "--explore", "0.3"], ""),
}
FIRST_SCREEN = list(VARIANTS)[:4]  # the entropy screen of soft_entropy.md


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=300)
    ap.add_argument("--runs", default=None, help="where the runs live (default checkpoints/soft_entropy_UPDATES)")
    ap.add_argument("--variants", nargs="+", default=FIRST_SCREEN, choices=list(VARIANTS))
    ap.add_argument("--name", default="soft_entropy", help="results file name in experiments/results/")
    args = ap.parse_args(argv)
    runs = args.runs or os.path.join(ROOT, "checkpoints", f"soft_entropy_{args.updates}")
    chosen = {name: VARIANTS[name] for name in args.variants}
    screen.train_variants(runs, args.updates, {name: (algo, opts) for name, (algo, opts, _) in chosen.items()})
    rows, (exact_reserve, exact_gain) = screen.evaluate_variants(runs, {name: (opts, what) for name, (_, opts, what)
                                                          in chosen.items()})
    command = screen.command("soft_entropy.py", args, 300, FIRST_SCREEN, "soft_entropy")
    print(screen.write_results(
        args.name, args.updates, rows,
        f"Soft actor-critics' reserves, {args.updates} updates each (`{command}`): mean training final J of the "
        "stochastic episodes, and the greedy plans on the validation set (256 Helsinki s1 scenarios, seed 555); "
        f"the exact optimum keeps {exact_reserve:.2f} units a plan in reserve there, {exact_gain:.2f} of them zh "
        "or hq."))


if __name__ == "__main__":
    main()
