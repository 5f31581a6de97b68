"""Training over several processes on JAX's distributed runtime, tested on this CPU: two local processes of one
device each train what one process of two devices trains, and a two-process run interrupted and resumed ends
where an uninterrupted one ends."""
from __future__ import annotations

import csv
import json
import os
import socket
import subprocess
import sys

import chex
import numpy as np
import pytest

from tests.tiny import TINY

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY_ARGS = [f"--{k.replace('_', '-')}={v}" for k, v in TINY.items()]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def start(args: list[str], devices: int = 1) -> subprocess.Popen:
    """``wta ARGS`` in a fresh process on ``devices`` CPU devices."""
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["JAX_PLATFORMS"] = "cpu"
    if devices > 1:
        env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    return subprocess.Popen([sys.executable, "-m", "wta_jax.cli", *args], cwd=ROOT, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def finish(*procs: subprocess.Popen) -> list[str]:
    outs = []
    for p in procs:
        out, err = p.communicate(timeout=600)
        assert p.returncode == 0, err[-3000:]
        outs.append(out)
    return outs


def two_processes(args: list[str]) -> list[str]:
    """``wta ARGS`` as two processes of one device each, coordinated on a local port."""
    port = free_port()
    return finish(*(start([*args, "--coordinator", f"localhost:{port}", "--num-processes", "2",
                           "--process-id", str(i)]) for i in range(2)))


def metrics(folder) -> list[dict]:
    with open(os.path.join(folder, "metrics.csv")) as fh:
        return list(csv.DictReader(fh))


def assert_rows_close(a: list[dict], b: list[dict]) -> None:
    assert [(r["seed"], r["update"]) for r in a] == [(r["seed"], r["update"]) for r in b]
    for key in a[0]:
        x, y = np.array([float(r[key]) for r in a]), np.array([float(r[key]) for r in b])
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6, equal_nan=True, err_msg=key)


def params_of(path):
    from wta_jax.policy import load_policy

    return load_policy(str(path)).params


@pytest.fixture(scope="module")
def set_path(zug_set, tmp_path_factory):
    from wta_jax.preprocessing.scenarios import write_set

    path = str(tmp_path_factory.mktemp("distributed") / "set.npz")
    write_set(path, zug_set)
    return path


@pytest.mark.slow
def test_two_processes_train_what_one_process_of_two_devices_trains(set_path, tmp_path):
    """One seed, its environment batch split over the two processes' devices (the gradient summed across them):
    a two-process run stopped after its first chunk has the first chunk's metrics of the one-process run, and
    resumed (every process reads the checkpoint's shards of its device) ends with its parameters and metrics.
    (Several seeds lie a seed a device, with nothing to exchange: test_train's two-device test.)"""
    seeds, layout = 1, "env"
    run = ["train", "--set", set_path, "--seeds", str(seeds), "--updates", "4", "--chunk", "2", *TINY_ARGS,
           "--no-calibrate", "--optima", "off", "--no-diagnostics"]
    one, two = tmp_path / "one", tmp_path / "two"
    finish(start([*run, "--out", str(one)], devices=2))
    first = two_processes([*run, "--out", str(two), "--max-chunks", "1"])
    assert "stopped after 1 chunk(s) at update 2" in first[0] and "stopped" not in first[1]  # process 0 reports
    assert not (two / "params.msgpack").exists()
    assert_rows_close(metrics(two), [r for r in metrics(one) if int(r["update"]) <= 2])
    two_processes([*run, "--out", str(two), "--resume"])
    record = json.load(open(two / "config.json"))
    assert record["placement"] == {"processes": 2, "devices": 2, "layout": layout}
    assert record["resumed_at"] == [2]
    assert json.load(open(one / "config.json"))["placement"] == {"processes": 1, "devices": 2, "layout": layout}
    for s in range(seeds):
        chex.assert_trees_all_close(params_of(two / f"params_seed{s}.msgpack"),
                                    params_of(one / f"params_seed{s}.msgpack"), rtol=1e-5, atol=1e-6)
    assert_rows_close(metrics(two), metrics(one))


def test_the_multi_process_options_are_checked_before_any_work(tmp_path, capsys):
    from wta_jax.cli import main

    base = ["train", "--set", str(tmp_path / "none.npz"), "--out", str(tmp_path / "run")]
    for extra, message in ((["--num-processes", "2"], "go with --coordinator"),
                           (["--coordinator", "localhost:1234"], "needs --num-processes and --process-id"),
                           (["--coordinator", "localhost:1234", "--num-processes", "2", "--process-id", "2"],
                            "must be below --num-processes"),
                           (["--coordinator", "nohost", "--num-processes", "2", "--process-id", "0"],
                            "HOST:PORT")):
        assert main([*base, *extra]) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "run").exists()
