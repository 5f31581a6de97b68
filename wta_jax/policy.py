"""Exported policies: a trained network's parameters with its training config, in one file (``params.msgpack``).

Training writes them (:func:`export_policy`) and planning reads them (:func:`load_policy`); neither needs the
other's code. The shipped policy travels inside the package (:data:`DEFAULT_POLICY`).

Example:
    >>> policy = load_policy()                 # the shipped policy  # doctest: +SKIP
    >>> net = policy.network                   # its flax module     # doctest: +SKIP
"""
from __future__ import annotations

import dataclasses
import json
import os
from typing import Any

import jax
import jax.numpy as jnp
from flax import serialization

from wta_jax.agents.base import CommonConfig
from wta_jax.agents.registry import config_class
from wta_jax.io import WtaFileError, atomic_write_bytes

# The shipped policy travels inside the package (a byte-identical copy of checkpoints/shipped/params.msgpack;
# a test keeps the two equal), so `wta plan` finds it from any folder.
DEFAULT_POLICY = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "policy", "params.msgpack")
FORMAT = "wta-jax-policy-v3"  # v2: the later-units set; v3: the targets' short-of-coverage flag
OLD_FORMATS = ("wta-jax-policy-v1", "wta-jax-policy-v2")


@dataclasses.dataclass(frozen=True)
class Policy:
    """A trained network: its algorithm's training config and its parameters."""

    config: CommonConfig  # the training config of its algorithm (its network() decodes)
    params: Any  # the network's parameter tree

    @property
    def network(self):
        return self.config.network()


def export_policy(path: str, config: CommonConfig, params: Any, extra: dict | None = None) -> None:
    """Write ``params.msgpack``: parameters, training config and provenance, readable without training code."""
    blob = {"format": FORMAT, "train_config": json.dumps(dataclasses.asdict(config)),
            "extra": json.dumps(extra or {}), "params": serialization.to_state_dict(jax.device_get(params))}
    atomic_write_bytes(path, serialization.msgpack_serialize(blob))


def load_policy(path: str | None = None) -> Policy:
    """Exported parameters from ``path``; ``None``: the shipped policy (:data:`DEFAULT_POLICY`)."""
    path = DEFAULT_POLICY if path is None else path
    if not os.path.exists(path):
        raise WtaFileError(f"parameter file {path} does not exist")
    try:
        with open(path, "rb") as fh:
            blob = serialization.msgpack_restore(fh.read())
    except Exception as exc:  # msgpack raises several kinds for damaged files
        raise WtaFileError(f"cannot read parameter file {path}: {exc}") from exc
    if isinstance(blob, dict) and blob.get("format") in OLD_FORMATS:
        raise WtaFileError(f"{path} was written by an earlier wta-jax ({blob['format']}) whose network reads "
                           f"another observation; retrain it with this version ({FORMAT})")
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise WtaFileError(f"{path} is not a wta-jax parameter file (format {FORMAT})")
    fields = json.loads(blob["train_config"])  # v3 files carry every field of their algorithm's config
    try:
        cfg = config_class(fields.get("algo", "gsppo"))(**fields)
    except (TypeError, ValueError) as exc:
        raise WtaFileError(f"{path}: its training config does not fit this wta-jax: {exc}") from exc
    return Policy(config=cfg, params=jax.tree_util.tree_map(jnp.asarray, blob["params"]))
