"""``wta sweep``: the grid's parsing and grouping, and a cell of a one-program sweep equal to a plain ``wta train``
of its values."""
from __future__ import annotations

import csv
import json
import os

import chex
import jax
import numpy as np
import pytest

from tests.tiny import TINY
from wta_jax.agents.gsppo import GsppoConfig
from wta_jax.agents.registry import config_class
from wta_jax.training import sweep


def test_grid_parses_numeric_options_into_every_combination():
    grid = sweep.parse_grid(GsppoConfig, ["lr-start=3e-4,1e-3", "--update-epochs=2,4", "npe_encoder=0"])
    assert grid == {"lr_start": (3e-4, 1e-3), "update_epochs": (2, 4), "npe_encoder": (0.0,)}
    cells = sweep.cells(grid)
    assert cells[:2] == [{"lr_start": 3e-4, "update_epochs": 2, "npe_encoder": 0.0},
                         {"lr_start": 3e-4, "update_epochs": 4, "npe_encoder": 0.0}]
    assert len(cells) == 4 and isinstance(cells[0]["update_epochs"], int)
    assert sweep.cell_name(3, cells[3]) == "cell03_lr-start=0.001_update-epochs=4_npe-encoder=0"
    # Integer options change the program: one program per value, the floats traced inside each.
    groups = sweep.programs_of(cells, traced=("lr_start", "npe_encoder"))
    assert groups == [({"update_epochs": 2}, [0, 2]), ({"update_epochs": 4}, [1, 3])]
    assert sweep.programs_of(cells, traced=()) == [(c, [i]) for i, c in enumerate(
        [{k: v for k, v in c.items()} for c in cells])]


@pytest.mark.parametrize("items, message", [
    (["lr-start"], "NAME=V1,V2"), (["lr-start="], "NAME=V1,V2"), (["no-such=1,2"], "no option --no-such"),
    (["algo=1,2"], "not a numeric option"), (["layer-norm=0,1"], "not a numeric option"),
    (["update-epochs=1.5,2"], "not int values"), (["lr-start=a,b"], "not float values"),
    (["lr-start=1e-3,1e-3"], "repeated"), (["lr-start=1e-3", "lr_start=2e-3"], "given twice"), ([], "at least one"),
])
def test_a_bad_grid_is_a_clear_error(items, message):
    with pytest.raises(ValueError, match=message):
        sweep.parse_grid(GsppoConfig, items)


def test_an_option_of_another_algorithm_is_refused():
    with pytest.raises(ValueError, match="no option --lr-start"):
        sweep.parse_grid(config_class("sac"), ["lr-start=1e-3,2e-3"])


def test_summary_rows_use_sample_standard_deviations(tmp_path):
    grid = {"lr_start": (1e-3, 2e-3)}
    figures = [{"final_normalised_reward": [-0.2, -0.4], "final_J": [1.0, 2.0], "validation_gap": [0.1, 0.3]},
               {"final_normalised_reward": [-0.1, float("nan")], "final_J": [1.0, 1.0], "validation_gap": [0.15, 0.15]}]
    rows = sweep.summary_rows(grid, sweep.cells(grid), [str(tmp_path / "a"), str(tmp_path / "b")], figures)
    assert rows[0]["validation_gap_mean"] == pytest.approx(0.2)
    assert rows[0]["validation_gap_std"] == pytest.approx(np.std([0.1, 0.3], ddof=1))
    assert rows[1]["final_normalised_reward_mean"] == -0.1 and np.isnan(rows[1]["final_normalised_reward_std"])
    assert np.isnan(rows[0]["validation_feasible_mean"])  # a figure not given
    csv_path, png_path = sweep.write_summary(str(tmp_path), grid, rows, figures)
    assert len(list(csv.DictReader(open(csv_path)))) == 2 and open(png_path, "rb").read(4) == b"\x89PNG"
    assert sweep.format_table(grid, rows).splitlines()[1].startswith("0.002")  # the best validation gap first


def _metrics(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


@pytest.mark.slow
def test_a_cell_of_a_one_program_sweep_equals_a_plain_training_run(zug_set, tmp_path, capsys):
    """Learning rate and NPE beta traced, vmapped with the seeds: cell (3e-3, 0) gives the parameters and
    metrics of ``wta train --lr-start 3e-3 --npe-encoder 0`` (same seeds) to float tolerance."""
    from wta_jax.cli import main
    from wta_jax.preprocessing.scenarios import write_set
    from wta_jax.policy import load_policy

    set_path = str(tmp_path / "set.npz")
    write_set(set_path, zug_set)
    tiny = [f"--{k.replace('_', '-')}={v}" for k, v in TINY.items()]
    common = ["--set", set_path, "--seeds", "2", "--updates", "4", "--chunk", "2", "--no-diagnostics", *tiny]
    out = tmp_path / "sweep"
    assert main(["sweep", *common, "--grid", "lr-start=1e-3,3e-3", "--grid", "npe-encoder=0,1e-3",
                 "--validation", set_path, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    plan = json.load(open(out / "sweep.json"))
    assert plan["traced"] == ["lr_start", "npe_encoder"] and len(plan["programs"]) == 1  # one program
    assert "4 cells x 2 seeds in 1 program(s)" in printed
    rows = list(csv.DictReader(open(out / "summary.csv")))
    assert [r["folder"] for r in rows] == plan["cells"] and len(rows) == 4
    assert all(np.isfinite(float(r["validation_gap_mean"])) for r in rows)
    cell = out / "cell02_lr-start=0.003_npe-encoder=0"
    recorded = json.load(open(cell / "config.json"))
    assert recorded["train_config"]["lr_start"] == 3e-3 and recorded["train_config"]["npe_encoder"] == 0.0
    assert load_policy(str(cell / "params.msgpack")).config.lr_start == 3e-3

    plain = tmp_path / "plain"
    assert main(["train", *common, "--lr-start", "3e-3", "--npe-encoder", "0", "--no-calibrate",
                 "--out", str(plain)]) == 0
    for s in range(2):
        a = load_policy(str(cell / f"params_seed{s}.msgpack")).params
        b = load_policy(str(plain / f"params_seed{s}.msgpack")).params
        chex.assert_trees_all_close(a, b, atol=1e-5, rtol=1e-5)
    ma, mb = _metrics(cell / "metrics.csv"), _metrics(plain / "metrics.csv")
    assert [(r["seed"], r["update"]) for r in ma] == [(r["seed"], r["update"]) for r in mb]
    for key in ("mean_return", "mean_final_J", "entropy", "lr"):
        np.testing.assert_allclose([float(r[key]) for r in ma], [float(r[key]) for r in mb], rtol=1e-4, atol=1e-6)
    # Another cell's run differs (the values reached the program).
    flat = lambda params: np.concatenate([np.ravel(x) for x in jax.tree_util.tree_leaves(params)])  # noqa: E731
    other = load_policy(str(out / "cell00_lr-start=0.001_npe-encoder=0" / "params_seed0.msgpack")).params
    assert not np.allclose(flat(other), flat(load_policy(str(plain / "params_seed0.msgpack")).params))
    # A finished sweep run again trains nothing and rewrites the summary.
    assert main(["sweep", *common, "--grid", "lr-start=1e-3,3e-3", "--grid", "npe-encoder=0,1e-3",
                 "--validation-count", "0", "--out", str(out)]) == 0
    assert "already trained" in capsys.readouterr().out
    assert os.path.exists(out / "summary.png")
    # ... but never cells trained with other options.
    assert main(["sweep", *common, "--grid", "lr-start=1e-3,3e-3", "--grid", "npe-encoder=0,1e-3", "--lr-end",
                 "2e-4", "--validation-count", "0", "--out", str(out)]) == 2
    assert "was trained with another --lr-end" in capsys.readouterr().err


def test_divergences_name_every_run_that_went_non_finite():
    """A grid's runs are independent: every non-finite run is named (its loss, or its parameters), not only the
    first, and a plain run's message names its first."""
    import jax.numpy as jnp

    from wta_jax.training.driver import divergence, divergences

    metrics = {"update": np.array([[1, 2]] * 3), "value_loss": np.array([[0.1, 0.2], [0.1, np.nan], [0.3, 0.1]])}
    params = {"w": jnp.array([[1.0, 2.0], [1.0, 1.0], [jnp.inf, 0.0]])}
    bad = divergences(metrics, params, ("value_loss",))
    assert bad == {1: "value_loss is nan at update 2 of {run}", 2: "the parameters of {run} are non-finite after update 2"}
    assert divergence(metrics, params, ("value_loss",)) == "value_loss is nan at update 2 of seed 1"
    assert divergences({"update": np.ones((1, 1))}, {"w": jnp.ones((1, 3))}, ("value_loss",)) == {}


def test_a_float_the_code_branches_on_is_not_traced(zug_env):
    """``imitation_coef > 0`` decides the program's structure: it cannot be an input, the sweep compiles a
    program per value; the learning rate can."""
    from wta_jax.training.driver import traceable

    p, data = zug_env
    cfg = GsppoConfig(updates=2, **TINY)
    assert traceable(cfg, p, data, ("lr_start", "imitation_coef")) == ("lr_start",)
