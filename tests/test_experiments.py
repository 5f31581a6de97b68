"""The paper's experiment scripts (``python -m experiments``) at ``--budget quick`` on tiny sets: the files each
writes, their schema and sizes, finite numbers, a normalised reward at most 0; and the pieces they rest on (the
normalised reward column, the cached optima, the bootstrap band, the paper's way of listing groups).

The scripts share one folder of runs, so GSPPO trains once (two seeds, a few updates, tiny widths); the
off-policy algorithms' normalised reward is checked in test_baselines.py."""
from __future__ import annotations

import argparse
import csv
import json
import os

import numpy as np
import pytest

from experiments.paper import cost_weights, curves, solve_time, suite

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    base = tmp_path_factory.mktemp("paper")
    return ["--budget", "quick", "--runs", str(base / "runs"), "--results", str(base / "results")], base


@pytest.fixture(scope="module")
def comparison(folders):  # trains GSPPO (two seeds, a few updates): the tests using it are marked slow
    args, base = folders
    docs = curves.main(["--families", "s1", "--algos", "gsppo", *args])
    return docs["s1"], base


def _finite(x):
    return x is not None and np.all(np.isfinite(np.asarray(x, float)))


@pytest.mark.slow
def test_curves_quick_files_and_schema(comparison):
    doc, base = comparison
    results = base / "results"
    for ext in ("json", "md", "png"):
        assert (results / f"fig5_comparison_s1.{ext}").stat().st_size > 0
    on_disk = json.loads((results / "fig5_comparison_s1.json").read_text())
    assert on_disk["figure"] == 5 and on_disk["family"] == "s1" and on_disk["seeds"] == 2
    assert set(on_disk["curves"]) == {"gsppo"}
    for algo, c in on_disk["curves"].items():
        n = len(c["env_steps"])
        assert n >= 2 and len(c["mean"]) == len(c["lo"]) == len(c["hi"]) == n
        assert _finite(c["mean"]) and _finite(c["lo"]) and _finite(c["hi"])
        assert max(c["mean"]) <= 1e-5, "the normalised reward -(J/J* - 1) is at most 0"
        assert np.all(np.asarray(c["lo"]) <= np.asarray(c["hi"]) + 1e-9)
        assert np.all(np.diff(c["env_steps"]) > 0)
        assert len(on_disk["final"][algo]["normalised_reward"]) == 2
        assert len(on_disk["heldout"][algo]) == len(on_disk["heldout_zug"][algo]) == 2
        assert 0.0 <= on_disk["myopic"]["heldout_zug"]["feasible"] <= 1.0
        for seed in on_disk["heldout"][algo] + on_disk["heldout_zug"][algo]:
            assert 0.0 <= seed["guarded"]["feasible"] <= 1.0
    # Every run of a set with known optima logs the column, per seed, finite, at most 0.
    with open(os.path.join(ROOT, on_disk["runs"]["gsppo"]["folder"], "metrics.csv")) as fh:
        rows = list(csv.DictReader(fh))
    values = np.array([float(r["normalised_reward"]) for r in rows])
    assert np.all(np.isfinite(values)) and values.max() <= 1e-5
    assert {r["seed"] for r in rows} == {"0", "1"}


def test_figure_numbers_follow_the_paper():
    assert [curves.artefact_name(f, fam) for f in ("comparison", "ablation") for fam in ("s1", "s2", "s3")] == [
        "fig5_comparison_s1", "fig6_comparison_s2", "fig7_comparison_s3", "fig8_ablation_s1", "fig9_ablation_s2",
        "fig10_ablation_s3"]


def test_a_family_can_have_its_own_budget():
    import dataclasses

    full = suite.BUDGETS["full"]
    assert all(full.for_family(f) == full for f in ("s1", "s2", "s3")), "the full budget: every family alike"
    own = dataclasses.replace(full, per_family=(("s2", 286_720, 3),))
    s2 = own.for_family("s2")
    assert (s2.env_steps, s2.seeds) == (286_720, 3) and s2.record()["seeds"] == 3
    assert suite.run_folder(s2, "s2", "gsppo").endswith("s2_gsppo_286720")
    assert own.for_family("s1") == own and suite.BUDGETS["quick"].for_family("s2") == suite.BUDGETS["quick"]


@pytest.mark.slow
def test_rescore_quick_scores_the_runs_on_disk_and_trains_nothing(comparison, folders):
    """``python -m experiments rescore``: Figs 5 and 8 and Table 3 scored again from the runs on disk (the
    same figures as when they were trained), a missing run named and never trained, then the report."""
    from experiments import common
    from experiments.paper import rescore

    args, base = folders
    params = [base / "runs" / "s1_gsppo_1792" / "params.msgpack"]
    before = [p.stat().st_mtime_ns for p in params]
    runs_before = sorted(os.listdir(base / "runs"))
    first = json.loads((base / "results" / "fig5_comparison_s1.json").read_text())
    assert rescore.main(["--families", "s1", *args]) == 0
    assert [p.stat().st_mtime_ns for p in params] == before, "existing runs must be reused, not retrained"
    assert sorted(os.listdir(base / "runs")) == runs_before, "nothing trained"
    again = json.loads((base / "results" / "fig5_comparison_s1.json").read_text())
    assert again["heldout"] == first["heldout"] and again["final"] == first["final"]
    record = again["runs"]["gsppo"]
    assert record["train_config"]["hidden"] == 16 and "source" in record  # None outside a git checkout
    if record["source"] is not None:
        assert len(record["source"]["commit"]) == 40 and isinstance(record["source"]["modified"], bool)
    assert (base / "results" / "fig8_ablation_s1.json").exists()
    report = (base / "results" / "REPORT.md").read_text()
    assert "| the paper's claim |" in report and "other than its defaults" in report  # quick runs: no verdict
    budget = suite.budget_of(argparse.Namespace(budget="quick", runs=str(base / "runs"), results=None))
    common.TRAINING["allowed"] = False
    try:
        with pytest.raises(common.MissingRun, match="no finished run"):
            suite.train("ppo", suite.training_set("s1", budget), suite.run_folder(budget, "s1", "ppo"), budget)
    finally:
        common.TRAINING["allowed"] = True

    doc = json.loads((base / "results" / "table3.json").read_text())
    exact = doc["rows"]["exact"]
    for k in ("path_length", "M", "T"):
        assert exact[k] == pytest.approx(1.0), "each figure is normalised by the exact optimum's"
    assert exact["feasible"] == 1.0 and abs(exact["mean_gap"]) < 1e-6
    assert doc["per_seed"]["gsppo"] == ["gsppo seed 0", "gsppo seed 1"]
    assert set(doc["per_seed"]) == {"gsppo", "gsppo best of 64"}
    for label, row in doc["rows"].items():
        assert _finite([row["path_length"], row["M"], row["T"]]), label
        assert row["mean_gap"] >= -1e-6 and 0.0 <= row["feasible"] <= 1.0
    md = (base / "results" / "table3.md").read_text()
    assert "3.8073 / 2.3587 / 3.3784" in md  # the paper's GSPPO row quoted beside ours


def test_timing_quick(folders):
    args, base = folders
    doc = solve_time.main(args)
    assert list(doc["by_paths"]) == ["3"]
    for L, row in doc["by_paths"].items():
        assert row["preprocessing_s"] > 0
        assert set(row["methods"]) == {"policy greedy", "policy best of 4", "aga", "local search", "exact"}
        for name, m in row["methods"].items():
            assert len(m["wall_s"]) == len(m["cpu_s"]) == 2 and min(m["wall_s"]) > 0
            assert 0.0 < m["cpu_utilisation"] <= 1.5, (L, name)  # CPU time may slightly exceed wall x cores
        assert abs(row["methods"]["exact"]["gap"]) < 1e-6
    with np.load(os.path.join(str(base / "runs"), "sets", "timing", "timing_s1_L3_2_999.npz")) as z:
        assert z["path_valid"].shape[-1] == 3


@pytest.mark.slow
def test_weights_quick(comparison, folders):
    args, base = folders
    doc = cost_weights.main(["--settings", "3", *args])
    (row,) = doc["settings"]
    assert row["setting"] == 3 and row["beta"] == [0.1, 0.1, 0.7, 0.1]
    assert set(row["planners"]) == {"exact", "default-weight policy", "policy trained at this setting"}
    for name, r in row["planners"].items():
        assert len(r["parts"]) == 4 and _finite(r["parts"]) and r["groups"]
        if r["png"]:
            assert (base / "results" / r["png"]).stat().st_size > 0
    assert row["planners"]["exact"]["mean_gap"] == pytest.approx(0.0, abs=1e-6)
    # The reweighted set holds the setting's weights and the same scenarios.
    from wta_jax.io import load_set, set_params

    train = suite.training_set("s1", suite.budget_of(_ns(args)))
    re = load_set(cost_weights.reweighted(train, (0.1, 0.1, 0.7, 0.1)))
    orig = load_set(train)
    assert set_params(re).beta == (0.1, 0.1, 0.7, 0.1)
    np.testing.assert_array_equal(re["dis"], orig["dis"])


def _ns(args):
    import argparse

    ap = argparse.ArgumentParser()
    suite.add_budget_args(ap)
    return ap.parse_args(args)


def test_groups_text_reads_like_the_paper():
    assert cost_weights.groups_text(np.array([2, 2, 1, -1, 2, 2, 0])) == (
        "unit 6 alone against target 0; unit 2 alone against target 1; units 0, 1, 4 and 5 form a group against "
        "target 2; unit 3 in reserve")


def test_bootstrap_interval_brackets_the_mean():
    table = np.array([[0.0, 0.0, 0.0], [-1.0, -2.0, -3.0]])
    lo, hi = suite.bootstrap_interval(table, draws=500)
    assert lo[0] == hi[0] == 0.0
    assert -3.0 <= lo[1] <= -2.0 <= hi[1] <= -1.0 and lo[1] < hi[1]


@pytest.fixture()
def set_path(tmp_path, zug_set):
    from wta_jax.preprocessing.scenarios import write_set

    path = str(tmp_path / "zug.npz")
    write_set(path, zug_set)
    return path


def test_normalised_reward_and_cached_optima(tmp_path, set_path):
    """J* of a set solved once and cached by the set's hash; the reward is 0 at the optimum; the column is NaN
    without optima."""
    import shutil

    import jax.numpy as jnp

    from wta_jax.env import make_env_data, mean_where, normalised_reward
    from wta_jax.io import load_set, set_params
    from wta_jax.model import scenarios_from_set
    from wta_jax.solvers import set_optima, solve

    path = str(tmp_path / "set.npz")
    shutil.copy(set_path, path)
    J_opt = set_optima(path, progress=False)
    cache = tmp_path / "set.optima.npz"
    assert cache.exists()
    d = load_set(path)
    p = set_params(d)
    data = make_env_data(scenarios_from_set(d), p, J_opt)
    exact = solve("exact", p, data)
    np.testing.assert_allclose(J_opt, np.where(exact.found, exact.optimum, np.nan), rtol=1e-6)
    stamp = cache.stat().st_mtime_ns
    np.testing.assert_array_equal(set_optima(path, progress=False), J_opt)  # read back, not solved
    assert cache.stat().st_mtime_ns == stamp
    # The plans come from the same cache (solved once): the exact solver's, read back without solving.
    from wta_jax.solvers import set_plans

    plans = set_plans(path, progress=False)
    assert cache.stat().st_mtime_ns == stamp
    np.testing.assert_array_equal(plans["target"], exact.target)
    np.testing.assert_array_equal(plans["path"], exact.path)
    np.testing.assert_array_equal(plans["found"], exact.found)
    np.testing.assert_array_equal(plans["J_opt"], J_opt)
    # A cache with the optima only (as earlier versions wrote) still serves set_optima; set_plans solves anew.
    np.savez(str(cache), J_opt=J_opt, set_sha256=np.load(str(cache))["set_sha256"])
    stamp = cache.stat().st_mtime_ns
    np.testing.assert_array_equal(set_optima(path, progress=False), J_opt)
    assert cache.stat().st_mtime_ns == stamp
    np.testing.assert_array_equal(set_plans(path, progress=False)["target"], exact.target)
    assert "target" in np.load(str(cache)).files
    idx = jnp.arange(data.num_scenarios)
    r = np.asarray(normalised_reward(data, idx, jnp.asarray(J_opt)))
    np.testing.assert_allclose(r[np.isfinite(J_opt)], 0.0, atol=1e-6)
    assert float(normalised_reward(data, idx[:1], jnp.asarray(J_opt[:1] * 1.5))[0]) == pytest.approx(-0.5, rel=1e-5)
    none = make_env_data(scenarios_from_set(d), p)
    assert np.isnan(float(mean_where(normalised_reward(none, idx, data.J_opt), idx >= 0)))
    # A different set under the same name is solved anew.
    sub = {k: (v[:2] if v.ndim and v.shape[0] == d["path_valid"].shape[0] else v) for k, v in d.items()}
    from wta_jax.preprocessing.scenarios import write_set

    write_set(path, sub)
    assert set_optima(path, progress=False).shape == (2,)
    with pytest.raises(ValueError, match="one optimum per scenario"):
        make_env_data(scenarios_from_set(d), p, J_opt[:1])


def test_report_includes_the_tables_on_disk(tmp_path):
    from experiments.paper import report

    (tmp_path / "fig5_comparison_s1.md").write_text("| a |\n![fig](fig5_comparison_s1.png)\n")
    text = report.render("intro\n<!-- include: fig5_comparison_s1 -->\n<!-- include: table3 -->\nend",
                         str(tmp_path), "results/")
    assert "| a |" in text and "](results/fig5_comparison_s1.png)" in text
    assert "`table3` has not been run yet" in text and text.startswith("intro") and "end" in text


def test_tuning_table_from_the_score_files(tmp_path):
    """The baselines' tuning table is built from the per-run score files (a grid trained in several parts):
    every scored run a row, the best of an algorithm (most feasible, then least gap) marked, the
    grid's unscored runs named, and nothing written when nothing is scored."""
    import argparse

    from experiments.studies import tune_baselines as tb

    scores = tmp_path / "scores"
    scores.mkdir()
    args = argparse.Namespace(grid="replay", algos=["crossq"], updates=1000, name="t")
    tb.write_table(args, str(scores), str(tmp_path / "t"))
    assert not (tmp_path / "t.json").exists()
    made = [(1e-3, 4, None, 1.0, 0.12), (1e-3, 16, None, 1.0, 0.08), (1e-3, 16, "forward-kl", 0.99, 0.05)]
    for lr, steps, loss, feasible, gap in made:
        key = tb.run_key("crossq", lr, "grad_steps", steps, 1000, loss)
        (scores / f"{key}.json").write_text(json.dumps(
            {"algo": "crossq", "lr": lr, "grad_steps": steps, "actor_loss": loss or "default", "feasible": feasible,
             "mean_gap": gap, "seconds": 10.0, "run": key}))
    tb.write_table(args, str(scores), str(tmp_path / "t"))
    doc = json.loads((tmp_path / "t.json").read_text())
    assert len(doc["rows"]) == 3
    assert doc["best"]["crossq"]["run"] == "crossq_0.001_grad_steps16_1000"  # the 99 % feasible one is not
    assert doc["missing"] == ["crossq_0.0003_grad_steps4_1000", "crossq_0.0003_grad_steps16_1000"]
    md = (tmp_path / "t.md").read_text()
    assert "**8.00 %**" in md and "| forward-kl | 99.0% | 5.00 % |" in md and "Not yet run" in md


def test_baseline_runs_keep_their_learning_curves(tmp_path):
    """A baselines run keeps ``curve.csv`` (the curve's columns of every update, cut from ``metrics.csv``,
    written once), and the study's figure draws one line per algorithm from those files."""
    from experiments.studies import baselines as bl

    runs = {}
    for algo, seed, per_update in (("gsppo", 0, 14336), ("sac", 0, 1792), ("sac", 1, 1792)):
        out = tmp_path / f"{algo}{seed}"
        out.mkdir()
        with open(out / "metrics.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            critic = ["critic_loss", "change_critic"] if algo == "sac" else []  # GSPPO's run: no value loss
            w.writerow(["seed", "update", "env_steps", "mean_final_J", "feasible_share", "normalised_reward", "alpha",
                        *critic])
            for u in range(1, 41):
                # SAC's critic loss: 1 + u % 3 (median 2), with shocks at updates 25 (61 > 30 x 2) and 32 (59: not)
                loss = {25: 61.0, 32: 59.0}.get(u, 1.0 + u % 3)
                w.writerow([0, u, u * per_update, 1.0 + 1.0 / u, 0.9, -1.0 / u - seed, 0.01,
                            *([loss, 0.3] if critic else [])])
        runs[algo, seed] = str(out)
        assert bl.read_curve(str(out)) is None
        bl.keep_curve(str(out))
    curve = bl.read_curve(runs["sac", 1])
    assert sorted(curve) == sorted(bl.CURVE_COLUMNS + ("critic_loss", "change_critic"))
    assert sorted(bl.read_curve(runs["gsppo", 0])) == sorted(bl.CURVE_COLUMNS)
    np.testing.assert_array_equal(curve["update"], np.arange(1, 41))
    np.testing.assert_allclose(curve["normalised_reward"], -1.0 / np.arange(1, 41) - 1, rtol=1e-6)
    assert bl.critic_shocks(curve) == [25] and bl.critic_shocks(bl.read_curve(runs["gsppo", 0])) is None
    metrics = (tmp_path / "sac1" / "metrics.csv").read_text()
    (tmp_path / "sac1" / "metrics.csv").write_text("seed,update\n")  # an existing curve is not rewritten
    bl.keep_curve(runs["sac", 1])
    np.testing.assert_array_equal(bl.read_curve(runs["sac", 1])["update"], np.arange(1, 41))
    # ... unless it lacks the critic columns its metrics.csv has (a curve kept before they were)
    (tmp_path / "sac1" / "metrics.csv").write_text(metrics)
    old = bl.CURVE_COLUMNS
    (tmp_path / "sac1" / "curve.csv").write_text(",".join(old) + "\n" + "\n".join(
        ",".join(["1"] * len(old)) for _ in range(3)) + "\n")
    bl.keep_curve(runs["sac", 1])
    assert bl.critic_shocks(bl.read_curve(runs["sac", 1])) == [25]
    assert bl.draw_curves(runs, str(tmp_path / "c.png"), "t") and (tmp_path / "c.png").stat().st_size > 0
    assert not bl.draw_curves({("ppo", 0): str(tmp_path / "none")}, str(tmp_path / "d.png"), "t")
    assert not (tmp_path / "d.png").exists()


def test_anytime_compare_puts_policies_side_by_side_against_the_best_either_found(tmp_path, monkeypatch):
    """``python -m experiments anytime --compare``: "shipped" reads the untagged run, a tag its own file; on a family beyond the
    exact solver every gap is against the best plan of any run (here the other policy's), infeasible plans
    left out of the mean."""
    from experiments.studies import anytime

    monkeypatch.setattr(anytime, "RESULTS", str(tmp_path))

    def doc(greedy_J, greedy_ok):
        rows = [{"method": "myopic greedy", "budget": "-", "ms_per_scenario": 1.0, "J": [2.0, 2.0],
                 "feasible": [True, True]},
                {"method": "policy greedy", "budget": "-", "ms_per_scenario": 0.5, "J": greedy_J,
                 "feasible": greedy_ok}]
        return {"family": "s4", "count": 2, "rows": rows}

    (tmp_path / "anytime_s4.json").write_text(json.dumps(doc([1.0, 1.5], [True, True])))
    (tmp_path / "anytime_s4_other.json").write_text(json.dumps(doc([1.2, 1.0], [True, False])))
    text = anytime.compare(["s4", "s5"], ["shipped", "other"])
    row = next(line for line in text.splitlines() if line.startswith("| policy greedy"))
    # best found: 1.0 and 1.5 (scenario 1's 1.0 of "other" is infeasible, so shipped's 1.5 is the best there)
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[2] == "0.50 / 100.0% / 0.000 %"  # shipped: 1.0 / 1.0 and 1.5 / 1.5
    assert cells[3] == "0.50 / 50.0% / 20.000 %"  # other: 1.2 / 1.0, the infeasible one left out
    assert "## s5" not in text  # no runs of s5: no section


def test_anytime_rows_come_back_in_the_methods_order():
    # Re-planned rows are appended to a family's file; the file (and so anytime.md) lists them in methods() order.
    from experiments.studies import anytime

    listed = [(name, label) for name, label, _, _ in anytime.methods(anytime.LARGE, exact_ok=False)]
    rows = [{"method": m, "budget": b} for m, b in reversed(listed)] + [{"method": "reference", "budget": "x"}]
    rows.insert(0, rows.pop())  # the reference first
    ordered = anytime.in_listed_order(rows, listed)
    assert [(r["method"], r["budget"]) for r in ordered] == listed + [("reference", "x")]


def test_the_runner_names_every_experiment(capsys):
    """``python -m experiments``: a fixed table of every experiment, each name a module with ``main``; no name
    prints the table, an unknown one fails."""
    import importlib

    from experiments import __main__ as runner

    assert list(runner.PAPER) == ["curves", "ablation", "table3", "timing", "weights", "plasticity", "rescore",
                                  "report"]
    assert list(runner.STUDIES) == ["baselines", "tune-baselines", "anytime", "certify", "imitation",
                                    "policy-sizes", "best-of-64", "evaluate-policy", "gym-speed", "train-speed",
                                    "train-profile", "city-maps", "stalled-seed", "gpu-check"]
    for name, (module, first, _) in runner.COMMANDS.items():
        assert callable(importlib.import_module(module).main), name
    assert runner.COMMANDS["ablation"][:2] == ("experiments.paper.curves", ("--figure", "ablation"))
    assert runner.main([]) == 0
    listed = capsys.readouterr().out
    assert all(f"  {name} " in listed for name in (*runner.COMMANDS, "all"))
    assert runner.main(["no-such-experiment"]) == 2


def test_a_finished_run_is_reused_and_an_interrupted_one_resumed(tmp_path, monkeypatch):
    """:func:`experiments.common.train_run`: a folder with ``params.msgpack`` and ``config.json`` is reused (no
    child process); otherwise one ``python -m wta_jax.cli train`` child, with ``--resume`` where a checkpoint is."""
    import sys

    from experiments import common

    calls = []
    monkeypatch.setattr(common.subprocess, "run", lambda cmd, **kw: calls.append((cmd, kw)))
    out = tmp_path / "run"
    (out / "ckpt").mkdir(parents=True)
    (out / "params.msgpack").write_bytes(b"")
    assert common.train_run(str(out), "sac", "a.npz", ["--updates", "2"]) == str(out)
    (cmd, kw), = calls
    assert cmd[:4] == [sys.executable, "-m", "wta_jax.cli", "train"] and kw["check"] and kw["cwd"] == common.ROOT
    assert cmd[4:] == ["--algo", "sac", "--set", "a.npz", "--updates", "2", "--out", str(out), "--resume"]
    (out / "config.json").write_text("{}")
    assert common.finished(str(out)) and common.train_run(str(out), "sac", ["a.npz", "b.npz"]) == str(out)
    assert len(calls) == 1, "a finished run is never trained again"


def test_sets_are_named_after_what_makes_them():
    from experiments import common

    name = lambda *a, **kw: os.path.relpath(common.set_file(*a, **kw), common.SETS)  # noqa: E731
    assert name("s1", 256, 999) == "heldout_s1_256_999.npz"
    assert name("s2", 128, 555, prefix="valid") == "valid_s2_128_555.npz"
    assert name("s1", 4, 5000, map_path=common.SECOND_MAP, units=4, targets=2, paths=4) == \
        "zug_bahnhof_s1_N4_K2_L4_4_5000.npz"
    assert common.set_file("s1", 2, 999, "/x", prefix="timing", paths=3) == "/x/timing_s1_L3_2_999.npz"
    assert common.RESULTS == os.path.join(ROOT, "experiments", "results")


def test_paired_by_seed_interval_is_scipys_paired_t_test():
    from scipy import stats as sps

    from experiments import stats

    a, b = [0.071, 0.074, 0.069, 0.080, 0.072], [0.090, 0.081, 0.095, 0.084, 0.101]
    d = stats.paired(a, b)
    ref = sps.ttest_rel(a, b)
    ci = ref.confidence_interval(0.95)
    np.testing.assert_allclose([d.t, d.lo, d.hi], [ref.statistic, ci.low, ci.high], rtol=1e-10)
    assert d.n == 5 and d.sign() == -1 and np.isclose(d.sd, np.std(np.subtract(a, b), ddof=1))
    assert stats.paired(b, a).sign() == 1 and stats.paired(a, a[::-1]).sign() == 0
    one = stats.against(a, 0.10)
    assert one.sign() == -1 and np.isclose(one.mean, np.mean(a) - 0.10)
    assert stats.paired([0.1], [0.2]).sign() == 0  # one seed: no interval, no verdict
    with pytest.raises(ValueError, match="one value a seed"):
        stats.paired([0.1, 0.2], [0.1])
    assert suite.pm([1.0, 2.0, 3.0]) == "2.00 +- 1.00"  # the sample std


def test_a_verdict_follows_the_paired_interval_and_needs_runs_at_current_defaults(tmp_path):
    """A figure whose runs hold their algorithm's defaults gives a verdict by the rule; one whose runs predate
    the config record, or lack an algorithm, leaves the claim pending."""
    from experiments.paper import verdicts

    def figure(gaps: dict, record_config: bool = True):
        runs = {a: {"folder": f"checkpoints/paper/s1_{a}", "seconds": 1.0, "env_steps": 573440, "updates": 40,
                    **({"train_config": {**verdicts.defaults(a), "env_steps": 573440}} if record_config else {})}
                for a in gaps}
        doc = {"seeds": 5, "env_steps_per_seed": 573440, "runs": runs,
               "heldout": {a: [{"guarded": {"mean_gap": g, "feasible": 1.0}} for g in v] for a, v in gaps.items()},
               "final": {a: {"normalised_reward": [-g for g in v]} for a, v in gaps.items()}}
        (tmp_path / "fig5_comparison_s1.json").write_text(json.dumps(doc))

    better, worse = [0.07, 0.072, 0.069, 0.075, 0.071], [0.13, 0.15, 0.12, 0.16, 0.14]
    figure({"gsppo": better, "rainbow": worse})
    v, _ = verdicts.per_family(str(tmp_path), "comparison", [("gsppo", "rainbow")])
    assert v == "s1 (5 x 573 k): plans **confirmed**, curves **confirmed**; s2, s3 (573 k): pending (not run)"
    figure({"gsppo": worse, "rainbow": better})
    assert verdicts.per_family(str(tmp_path), "comparison", [("gsppo", "rainbow")])[0].startswith(
        "s1 (5 x 573 k): plans **refuted**, curves **refuted**")
    figure({"gsppo": better, "rainbow": better[1:] + better[:1]})
    assert verdicts.per_family(str(tmp_path), "comparison", [("gsppo", "rainbow")])[0].startswith(
        "s1 (5 x 573 k): plans **not shown**")
    assert [verdicts.combine(s) for s in ([-1, -1], [-1, 0], [-1, 1], [0, 1], [0, 0])] == [
        "confirmed", "partly confirmed", "mixed", "partly refuted", "not shown"]
    figure({"gsppo": better, "rainbow": worse}, record_config=False)
    assert verdicts.per_family(str(tmp_path), "comparison", [("gsppo", "rainbow")])[0].startswith(
        "s1 (573 k): pending (no recorded config); s2, s3 (573 k): pending (not run)")
    figure({"gsppo": better})
    assert "no run of rainbow" in verdicts.per_family(str(tmp_path), "comparison", [("gsppo", "rainbow")])[0]
    lines = verdicts.table(str(tmp_path))  # every claim a row, whatever is missing
    assert len(lines) == 2 + len(verdicts.rows(str(tmp_path))) and all(r.count(" | ") >= 3 for r in lines[2:])


def test_the_stalled_seed_study_compares_plans_with_the_optimum_unit_by_unit():
    from types import SimpleNamespace

    from experiments.studies.stalled_seed import plan_structure

    exact = SimpleNamespace(target=np.array([[0, 1, -1], [2, -1, -1]]), path=np.array([[3, 0, 0], [1, 0, 0]]))
    target, path = np.array([[0, 1, -1], [2, 0, -1]]), np.array([[3, 5, 7], [1, 0, 0]])
    got = plan_structure(target, path, exact)
    assert got == {"same_targets": 0.5, "same_reserve": 0.5, "same_plan": 0.0, "reserve": 1.0,
                   "reserve_optimum": 1.5}
