"""The ``wta`` command: one module a subcommand, in one fixed table (:data:`COMMANDS`).

Each subcommand's module offers ``Config`` (a frozen dataclass whose fields are its options, see
:mod:`wta_jax.config`), ``run(cfg, args) -> exit status``, and ``PARAMS`` (whether it takes ``--param``). A
module is imported only when its command runs, so ``wta prep`` never loads JAX. Errors in the user's input end
the command with ``error: <what is wrong>`` and exit status 2, never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from wta_jax.compile_cache import enable_compile_cache
from wta_jax.config import add_config_args, add_param_args, add_union_config_args, config_from_args

# name -> (module of wta_jax.cli, one line of help)
COMMANDS: dict[str, tuple[str, str]] = {
    "prep": ("prep", "draw scenarios on a map and compute their path tensors"),
    "train": ("train", "train GSPPO, an ablation or an RL baseline on scenario sets"),
    "sweep": ("sweep", "train a grid of training options x seeds as one program; a folder and a score per cell"),
    "plan": ("plan", "plan a scenario set with a trained policy (greedy, sampled, multi-start, polished)"),
    "assign": ("assign", "plan a user's own forces on a map: plan.json, plan.geojson, plan.png, plan.md"),
    "solve": ("solve", "plan a scenario set with a solver: exact, ga, greedy, ils, local or random"),
    "eval": ("evaluate", "score plans: J, T, M, S, De, V, feasibility, path length, makespan"),
    "render": ("render", "draw a scenario (and a plan) as a PNG"),
    "export": ("export", "write a plan of a set as GeoJSON (longitude/latitude)"),
    "calibrate": ("calibrate", "pick a policy's sampling temperature on validation scenarios, stored in its file"),
    "bench": ("bench", "print speed and memory figures"),
    "demo": ("demo", "the main job in miniature: prep, train, plan, compare with exact, render"),
}
DESCRIPTION = ("Target assignment in cities without road networks: building footprints to candidate paths, a "
               "trained policy and exact solvers to plans. Run `wta COMMAND --help` for a command's options.")


def command_module(name: str):
    """The module of a subcommand (its ``Config``, ``run`` and ``PARAMS``)."""
    return importlib.import_module(f"wta_jax.cli.{COMMANDS[name][0]}")


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser: every command listed, the options of the one ``argv`` names (all of them when ``None``)."""
    parser = argparse.ArgumentParser(prog="wta", description=DESCRIPTION)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                title="commands")
    named = next((a for a in (argv or []) if not a.startswith("-")), None)
    for name, (_, helptext) in COMMANDS.items():
        p = sub.add_parser(name, help=helptext, description=helptext)
        if argv is not None and name != named:
            continue  # listed only: its options are read when it is the command
        module = command_module(name)
        add_config_args(p, module.Config)
        if getattr(module.Config, "union_configs", None):
            add_union_config_args(p, module.Config.union_configs())
        if module.PARAMS:
            add_param_args(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser(argv).parse_args(argv)
    enable_compile_cache()  # wta_jax.compile_cache: programs compiled once on this machine are loaded later
    module = command_module(args.command)
    try:
        return module.run(config_from_args(module.Config, args), args)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
