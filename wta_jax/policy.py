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
    extra: dict = dataclasses.field(default_factory=dict)  # provenance; "sample_temperature" once calibrated

    @property
    def temperature(self) -> float | None:
        """The sampling temperature calibrated for this policy (:mod:`wta_jax.calibrate`), or ``None``."""
        value = self.extra.get("sample_temperature")
        return float(value) if isinstance(value, (int, float)) and value > 0 else None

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
    try:
        fields = json.loads(blob["train_config"])  # v3 files carry every field of their algorithm's config
        if not isinstance(fields, dict):
            raise ValueError("it is not a JSON object")
        cfg = config_class(fields.get("algo", "gsppo"))(**fields)
    except (TypeError, ValueError, KeyError) as exc:
        raise WtaFileError(f"{path}: its training config does not fit this wta-jax: {exc}") from exc
    params = blob.get("params")
    check_params(cfg, params, path)
    try:
        extra = json.loads(blob.get("extra") or "{}")
    except (TypeError, ValueError) as exc:
        raise WtaFileError(f"{path}: its provenance record (extra) is not JSON: {exc}") from exc
    return Policy(config=cfg, params=jax.tree_util.tree_map(jnp.asarray, params),
                  extra=extra if isinstance(extra, dict) else {})


def update_extra(path: str, **fields: Any) -> None:
    """Add ``fields`` to the provenance record of the exported policy at ``path`` (rewritten atomically; the
    parameters and config are kept byte for byte as they were decoded)."""
    load_policy(path)  # the file must be a valid policy first
    with open(path, "rb") as fh:
        blob = serialization.msgpack_restore(fh.read())
    extra = json.loads(blob.get("extra") or "{}")
    extra.update(fields)
    blob["extra"] = json.dumps(extra)
    atomic_write_bytes(path, serialization.msgpack_serialize(blob))


def expected_shapes(config: CommonConfig) -> Any:
    """The parameter tree (shapes and dtypes, nothing computed) of ``config``'s network; the networks are
    independent of ``N``, ``K`` and ``L``, so a one-unit, one-target, one-path observation defines it."""
    from wta_jax.env import (LATER_FEATURES, OPTION_FEATURES, RESERVE_FEATURES, TARGET_FEATURES, UNIT_FEATURES,
                             Observation)

    obs = Observation(unit=jnp.zeros((1, UNIT_FEATURES)), targets=jnp.zeros((1, 1, TARGET_FEATURES)),
                      options=jnp.zeros((1, 1, 1, OPTION_FEATURES)), later=jnp.zeros((1, 1, 1, LATER_FEATURES)),
                      reserve=jnp.zeros((1, RESERVE_FEATURES)), action_mask=jnp.ones((1, 2), bool),
                      J_now=jnp.zeros((1,)))
    net = config.network()
    rngs = {"params": jax.random.PRNGKey(0), "noise": jax.random.PRNGKey(1)}
    return jax.eval_shape(lambda: net.init(rngs, net.initial_carry(1), obs, jnp.ones((1,), bool)))


def check_params(config: CommonConfig, params: Any, path: str) -> None:
    """``params`` fit ``config``'s network (same tree, same shapes) and are finite; else a :class:`WtaFileError`
    naming the file and the first parameter at fault."""
    import numpy as np

    want = jax.tree_util.tree_flatten_with_path(expected_shapes(config))[0]
    try:
        have = dict(jax.tree_util.tree_flatten_with_path(params)[0])
    except Exception as exc:  # not a tree of arrays
        raise WtaFileError(f"{path}: its parameters are not a tree of arrays ({exc})") from exc
    names = {jax.tree_util.keystr(k): k for k in have}
    for key, leaf in want:
        name = jax.tree_util.keystr(key)
        if name not in names:
            raise WtaFileError(f"{path}: parameter {name} of the {config.algo} network (hidden {config.hidden}) is "
                               f"missing: the file holds another network's parameters")
        value = np.asarray(have[names[name]])
        if value.shape != leaf.shape:
            raise WtaFileError(f"{path}: parameter {name} has shape {value.shape}, but the {config.algo} network of "
                               f"its config takes {leaf.shape}")
        if value.dtype.kind != "f" or not np.isfinite(value).all():
            raise WtaFileError(f"{path}: parameter {name} holds non-finite or non-float values")
    extra = sorted(set(names) - {jax.tree_util.keystr(k) for k, _ in want})
    if extra:
        raise WtaFileError(f"{path}: parameters {extra[:3]} belong to no part of the {config.algo} network")
