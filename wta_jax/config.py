"""Frozen configuration dataclasses turned into command-line options, and back.

Every field of a config dataclass becomes ``--field-name`` with the field's default; ``bool`` fields become
``--flag`` / ``--no-flag``; tuples take several values. Model constants (:class:`wta_jax.params.Params`) are
overridden with ``--param name=value`` (value in JSON: ``--param lam=20 --param beta=[0.7,0.1,0.1,0.1]``).

Example:
    >>> @dataclasses.dataclass(frozen=True)
    ... class C:
    ...     count: int = 3
    ...     name: str = "a"
    >>> p = argparse.ArgumentParser(); add_config_args(p, C)
    >>> config_from_args(C, p.parse_args(["--count", "5"]))
    C(count=5, name='a')
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import typing
from typing import Any, Sequence

from wta_jax.params import Params


def _f(default, help: str = "", choices=None, low: float | None = None, above: float | None = None,
       high: float | None = None, aliases: tuple[str, ...] = (), repeat: bool = False):
    """A config field with its ``--help`` text (and choices), read by :func:`add_config_args`; ``low`` (at
    least), ``above`` (more than) and ``high`` (at most) bound a number, checked by :func:`check_bounds`
    before any work; ``aliases``: other spellings of the option (earlier names that keep working); ``repeat``: a
    tuple option given several times collects every value (``--grid a=1,2 --grid b=3``)."""
    return dataclasses.field(default=default, metadata={"help": help, "choices": choices, "low": low,
                                                        "above": above, "high": high, "aliases": aliases,
                                                        "repeat": repeat})


def check_bounds(cfg: Any) -> None:
    """Every bounded field of a config dataclass in its range (``None``, "not given", passes): a ``ValueError``
    naming the option otherwise. NaN is out of every range."""
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        low, above, high = f.metadata.get("low"), f.metadata.get("above"), f.metadata.get("high")
        if value is None or isinstance(value, (bool, str, tuple)) or (low, above, high) == (None, None, None):
            continue
        option = "--" + f.name.replace("_", "-")
        if low is not None and not value >= low:
            raise ValueError(f"{option} must be at least {low:g}, got {value}")
        if above is not None and not value > above:
            raise ValueError(f"{option} must be {'positive' if above == 0 else f'more than {above:g}'}, got {value}")
        if high is not None and not value <= high:
            raise ValueError(f"{option} must be at most {high:g}, got {value}")


def _base_type(tp: Any) -> tuple[Any, bool]:
    """(scalar type, optional?) of an annotation such as ``int | None``."""
    args = typing.get_args(tp)
    if args and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return rest[0], True
    return tp, False


def with_default(helptext: str, default: Any) -> str:
    """A field's help with its default appended, unless the help already says what ``None`` stands for; ``%``
    escaped (argparse formats help texts)."""
    if not (default is None and "default" in helptext):
        helptext += f" (default: {default})"
    return helptext.replace("%", "%%")


def add_config_args(parser: argparse.ArgumentParser, cls: type, skip: Sequence[str] = ()) -> None:
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        opt = ["--" + f.name.replace("_", "-"), *f.metadata.get("aliases", ())]
        tp, optional = _base_type(hints[f.name])
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore
        helptext = with_default(f.metadata.get("help", ""), default)
        if tp is bool:
            parser.add_argument(*opt, dest=f.name, action=argparse.BooleanOptionalAction, default=default,
                                help=helptext)
        elif typing.get_origin(tp) is tuple:
            inner = typing.get_args(tp)[0]
            repeat = {"action": "extend", "default": list(default)} if f.metadata.get("repeat") else {}
            parser.add_argument(*opt, dest=f.name, type=inner, nargs="+", help=helptext,
                                **{"default": default, **repeat})
        else:
            parser.add_argument(*opt, dest=f.name, type=tp, default=default, help=helptext,
                                choices=f.metadata.get("choices"))


def add_union_config_args(parser: argparse.ArgumentParser, classes: Sequence[type]) -> None:
    """The fields of several config classes as one set of options (a field shared by several appears once).

    Options left out of the command line are left out of the namespace (``argparse.SUPPRESS``), so
    :func:`config_from_args` gives each class its own defaults; the help lists the defaults per class where
    they differ (by the class's first ``ALGOS`` entry where it has one).
    """
    seen: dict[str, list[tuple[type, dataclasses.Field]]] = {}
    for cls in classes:
        for f in dataclasses.fields(cls):
            seen.setdefault(f.name, []).append((cls, f))
    for name, owners in seen.items():
        cls, f = owners[0]
        tp, _ = _base_type(typing.get_type_hints(cls)[name])
        label = lambda c: getattr(c, "ALGOS", (c.__name__,))[0]  # noqa: E731
        defaults = {label(c): g.default for c, g in owners}
        if len(set(map(repr, defaults.values()))) == 1 or name == "algo":
            dflt = f"default: {f.default}"
        else:
            dflt = "defaults: " + ", ".join(f"{k} {v}" for k, v in defaults.items())
        users = "" if len(owners) == len(classes) else " [" + ", ".join(defaults) + " only]"
        helptext = (f.metadata.get("help", "") + f"{users} ({dflt})").replace("%", "%%")
        opt = "--" + name.replace("_", "-")
        kw = dict(dest=name, default=argparse.SUPPRESS, help=helptext)
        if tp is bool:
            parser.add_argument(opt, action=argparse.BooleanOptionalAction, **kw)
        elif typing.get_origin(tp) is tuple:
            parser.add_argument(opt, type=typing.get_args(tp)[0], nargs="+", **kw)
        else:
            parser.add_argument(opt, type=tp, choices=f.metadata.get("choices"), **kw)


def config_from_args(cls: type, args: argparse.Namespace, **override: Any) -> Any:
    kwargs = {f.name: getattr(args, f.name) for f in dataclasses.fields(cls) if hasattr(args, f.name)}
    for k, v in kwargs.items():
        if isinstance(v, list):
            kwargs[k] = tuple(v)
    kwargs.update(override)
    cfg = cls(**kwargs)
    check_bounds(cfg)
    return cfg


def add_param_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                        help="override a model constant of docs/model.md section 1 (value in JSON), repeatable")


def params_from_args(args: argparse.Namespace, base: Params | None = None) -> Params:
    d = (base or Params()).to_dict()
    names = set(d)
    for item in getattr(args, "param", []) or []:
        if "=" not in item:
            raise ValueError(f"--param needs NAME=VALUE, got {item!r}")
        name, value = item.split("=", 1)
        if name not in names:
            raise ValueError(f"--param: unknown constant {name!r}; known: {', '.join(sorted(names))}")
        try:
            d[name] = json.loads(value)
        except ValueError:
            raise ValueError(f"--param {name}: value {value!r} is not JSON (numbers, lists like [1,2,3,4])") from None
    return Params.from_dict(d)


def config_to_dict(cfg: Any) -> dict[str, Any]:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(cfg).items()}
