"""Does NPE keep the network plastic? A task-switch study (the paper's claim for NPE, section 3.3).

A sequence of rounds, each a new task, the task kinds cycling so each comes back:

* ``weights`` -- the cost weights rotated: 0.7 on one of ``beta1..beta4`` and 0.1 on the others (the
  bundled map, scenario seed 0);
* ``map`` -- another map and scenario seed (Aachen and Zug in turn, seeds 100, 101, ...), default weights;
* ``code`` -- the positive control: a fixed random permutation of the option features (``EnvData.
  option_order``), the bundled map, default weights: the same problem in a code any network must learn anew.

Every condition trains GSPPO's network (EHR) on every round for the same number of updates, all seeds of all
conditions vmapped in one program per architecture; at each switch every condition's optimiser (Adam's moments
and step count) and its learning-rate and entropy schedules restart, and its environments are drawn anew:

* ``fresh`` -- a new draw of the network each round: the reference;
* ``warm`` -- the last round's network, no intervention (plain PPO with EHR);
* ``npe`` -- warm, with NPE at the shipped betas (1e-3 per group and update); ``npe_x0.01`` ... ``npe_x100``:
  betas one and two orders smaller and larger;
* ``shrink_perturb`` -- warm, ``0.4 theta + 0.1 theta_fresh`` once at each switch (Ash and Adams 2020);
* ``redo`` -- warm, the units dormant on the new task (``tau = 0.025``) re-drawn once at each switch (Sokar et
  al. 2023; incoming weights only, see :mod:`wta_jax.agents.resets`);
* ``layernorm`` and ``layernorm_npe`` -- a network with layer normalisation before every ReLU, warm, without
  and with NPE.

Seeds are paired: seed ``s`` of every condition starts from the same network, and in round ``r`` draws the
same fresh network (the one ``fresh`` starts from and shrink-and-perturb and ReDo blend in) and the same
environments.

At the end of each round every network plans the round's held-out scenarios (same map and task, another
seed) greedily; its gap is ``mean(J / J* - 1)`` over them, with ``J*`` the exact optimum under that round's
weights and an infeasible plan counted at its ``J`` (violation penalty included). The main figure shows each
condition's gap minus the fresh network's on the same round and seed, mean and 95 % bootstrap interval over
seeds. Diagnostics (:mod:`wta_jax.agents.diagnostics`) come from the update's own batch, averaged over the
last fifth of each round.

    python -m experiments plasticity --budget full    # resumable: rounds done are kept
"""
from __future__ import annotations

import argparse
import copy
import dataclasses
import functools
import json
import os
import time

import numpy as np

from experiments import common
from experiments.paper import suite

NAME = "plasticity"
SIZES = {"family": "s1", "units": 4, "targets": 2, "paths": 4}  # small enough for 110 networks on 2 cores
KINDS = ("weights", "map", "code")
BETAS = ((0.7, 0.1, 0.1, 0.1), (0.1, 0.7, 0.1, 0.1), (0.1, 0.1, 0.7, 0.1), (0.1, 0.1, 0.1, 0.7))
SWITCHES = ("fresh", "keep", "shrink_perturb", "redo")  # what a condition does to its network at a switch


@dataclasses.dataclass(frozen=True)
class Condition:
    name: str
    layer_norm: bool  # the network's architecture: one program per architecture
    switch: str  # one of SWITCHES
    npe_scale: float  # times the shipped NPE betas, every update (0: no NPE)


CONDITIONS = (
    Condition("fresh", False, "fresh", 0.0),
    Condition("warm", False, "keep", 0.0),
    Condition("npe", False, "keep", 1.0),
    Condition("npe_x0.01", False, "keep", 0.01),
    Condition("npe_x0.1", False, "keep", 0.1),
    Condition("npe_x10", False, "keep", 10.0),
    Condition("npe_x100", False, "keep", 100.0),
    Condition("shrink_perturb", False, "shrink_perturb", 0.0),
    Condition("redo", False, "redo", 0.0),
    Condition("layernorm", True, "keep", 0.0),
    Condition("layernorm_npe", True, "keep", 1.0),
)


@dataclasses.dataclass(frozen=True)
class Study:
    """The sizes of one budget of the study."""

    rounds: int
    updates: int  # per round, every condition
    seeds: int
    train_count: int  # scenarios per training set
    heldout_count: int  # per held-out set
    num_envs: int
    hidden: int
    num_steps: int = 8  # two episodes of the 4 units per environment and update
    seq_len: int = 4
    num_minibatches: int = 4

    def config(self, layer_norm: bool):
        from wta_jax.agents.gsppo import GsppoConfig

        return GsppoConfig(algo="gsppo", num_envs=self.num_envs, updates=self.updates, hidden=self.hidden,
                           num_steps=self.num_steps, seq_len=self.seq_len, num_minibatches=self.num_minibatches,
                           layer_norm=layer_norm)


# The full budget's round length: a fresh network on round 1 (beta1 = 0.7) at these sizes, 10 seeds, 160 updates
# (`wta train --algo ppo-ehr --num-envs 32 --num-steps 8 --seq-len 4 --num-minibatches 4 --hidden 32`), had a
# training normalised reward of -0.105 at 40 updates, -0.042 at 100 and -0.034 at 160: 100 updates is where
# its curve has flattened to within a point of its value 60 updates later. Twenty rounds (each kind six or seven
# times, every beta at least once) took the 110 networks about 50 minutes of this 2-core CPU.
STUDIES = {
    "full": Study(rounds=20, updates=100, seeds=10, train_count=256, heldout_count=64, num_envs=32, hidden=32),
    "quick": Study(rounds=3, updates=2, seeds=2, train_count=8, heldout_count=4, num_envs=8, hidden=8,
                   num_minibatches=2),
}


@dataclasses.dataclass(frozen=True)
class Round:
    index: int
    kind: str
    map_path: str | None  # None: the bundled map
    seed: int  # of the training scenarios; the held-out ones use seed + 5000
    beta: tuple[float, ...]
    perm_seed: int | None  # of the option features' permutation (code rounds)

    @property
    def label(self) -> str:
        if self.kind == "weights":
            return f"beta{1 + int(np.argmax(self.beta))}"
        if self.kind == "map":
            return os.path.basename(self.map_path).split(".")[0].split("_")[0]
        return "code"


def schedule(rounds: int) -> list[Round]:
    """The rounds: kinds cycling weights, map, code; each kind's settings cycling in turn."""
    from wta_jax.params import Params

    maps = (common.AACHEN_MAP, common.SECOND_MAP)
    out = []
    for r in range(rounds):
        kind, cycle = KINDS[r % 3], r // 3
        if kind == "weights":
            out.append(Round(r, kind, None, 0, BETAS[cycle % 4], None))
        elif kind == "map":
            out.append(Round(r, kind, os.path.normpath(maps[cycle % 2]), 100 + cycle, Params().beta, None))
        else:
            out.append(Round(r, kind, None, 0, Params().beta, 1000 + cycle))
    return out


# --------------------------------------------------------------------------------------------- the tasks
def with_beta(p, beta):
    """``p`` with cost weights ``beta [4]`` that may be a traced array: for use inside a jitted function only
    (such a record cannot be hashed or validated; :class:`~wta_jax.params.Params` itself keeps floats)."""
    q = copy.copy(p)
    object.__setattr__(q, "beta", beta)
    return q


def task_sets(rnd: Round, study: Study, folder: str) -> tuple[str, str]:
    """The training and held-out set files of a round (made once, reweighted copies for weights rounds)."""
    from experiments.paper.cost_weights import reweighted

    tag = "bundled" if rnd.map_path is None else os.path.basename(rnd.map_path).split(".")[0]
    made = [common.make_set(SIZES["family"], count, seed, folder, rnd.map_path, prefix=f"plasticity_{tag}_{what}",
                            paths=SIZES["paths"], units=SIZES["units"], targets=SIZES["targets"],
                            in_process=study.train_count <= 32)
            for what, count, seed in (("train", study.train_count, rnd.seed),
                                      ("heldout", study.heldout_count, rnd.seed + 5000))]
    if rnd.kind == "weights":
        made = [reweighted(path, rnd.beta) for path in made]
    return made[0], made[1]


def load_task(rnd: Round, study: Study, folder: str):
    """``(train EnvData, held-out EnvData, held-out J* [S_h], beta [4])`` of a round, optima included (cached),
    the option features permuted on code rounds."""
    import jax.numpy as jnp

    from wta_jax.env import OPTION_FEATURES, make_env_data
    from wta_jax.io import load_set, set_params
    from wta_jax.model import scenarios_from_set
    from wta_jax.solvers import set_optima

    order = np.arange(OPTION_FEATURES)
    if rnd.perm_seed is not None:
        order = np.random.default_rng(rnd.perm_seed).permutation(OPTION_FEATURES)
    out = []
    for path in task_sets(rnd, study, folder):
        d = load_set(path)
        p = set_params(d)
        if p.beta != tuple(rnd.beta):
            raise ValueError(f"{path} has beta {p.beta}, round {rnd.index} wants {rnd.beta}")
        J_opt = set_optima(path, progress=False)
        data = make_env_data(scenarios_from_set(d), p, J_opt)
        out.append(data.replace(option_order=jnp.asarray(order, jnp.int32)))
    return out[0], out[1], np.asarray(out[1].J_opt), np.asarray(rnd.beta, np.float32)


# --------------------------------------------------------------------------------------------- the programs
class Programs:
    """The jitted programs of one architecture, vmapped over its instances (condition x seed):

    * ``start(keys [B], data, beta)`` -- fresh runners (round 0);
    * ``switch(params [B], keys [B], data, beta, action [B])`` -- runners on a new task, each network fresh, kept,
      shrunk and perturbed or ReDo'd by its ``action`` (an index of :data:`SWITCHES`); also the share of units
      ReDo re-drew (``[B]``, whatever the action);
    * ``train(runners, data, beta, npe_scale [B])`` -- a round of ``study.updates`` GSPPO updates, metrics
      ``[B, updates]``;
    * ``evaluate(params [B], data, beta)`` -- greedy plans of the held-out set: ``J, feasible [B, S_h]``.
    """

    def __init__(self, study: Study, layer_norm: bool, params_model):
        import jax
        import jax.numpy as jnp

        from wta_jax.agents import gsppo
        from wta_jax.agents.resets import redo, shrink_perturb
        from wta_jax.model import cost
        from wta_jax.plan import rollout_policy
        from wta_jax.policy import Policy

        cfg = self.cfg = study.config(layer_norm)
        net = cfg.network()
        p0 = params_model

        def parts(beta):
            return gsppo.make_parts(cfg, with_beta(p0, beta))

        def start(key, data, beta):
            return parts(beta)[0](key, data)

        def probe(params, env, key):
            """One episode of ``num_envs`` sampled environments: observations, states and resets, ``[N * E]``."""
            b = cfg.num_envs
            k_reset, k_steps = jax.random.split(key)
            states, obs = jax.vmap(env.reset)(jax.random.split(k_reset, b))

            def body(carry, k):
                states, obs, h = carry
                first = jnp.full((b,), jnp.all(states.step == 0))
                h2, logits, _ = net.apply(params, h, obs, first)
                states, _, _, _ = jax.vmap(env.step_state)(states, jax.random.categorical(k, logits))
                return (states, jax.vmap(env.observe)(states), h2), (obs, h, first)

            _, rows = jax.lax.scan(body, (states, obs, net.initial_carry(b)), jax.random.split(k_steps, env.N))
            return jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), rows)

        def switch(params, key, data, beta, action):
            new = start(key, data, beta)
            env = cfg.policy_env(with_beta(p0, beta), data)
            obs, h, first = probe(params, env, jax.random.fold_in(key, 1))
            _, inter = net.apply(params, h, obs, first, mutable=["intermediates"])
            redone, share = redo(params, new.params, inter["intermediates"], obs, recurrent=cfg.recurrent)
            options = (new.params, params, shrink_perturb(params, new.params), redone)
            chosen = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs)[action], *options)
            return new.replace(params=chosen), share

        def train(runner, data, beta, npe_scale):
            update = parts(beta)[1]
            return jax.lax.scan(lambda r, _: update(r, data, npe_scale), runner, None, cfg.updates)

        def evaluate(params, data, beta):
            pb = with_beta(p0, beta)
            index = jnp.arange(data.num_scenarios)
            target, path = rollout_policy(Policy(cfg, params), pb, data, index, jax.random.PRNGKey(0), greedy=True)
            fig = jax.vmap(cost, (0, 0, None, 0, 0))(data.scen, data.der, pb, target, path)
            return fig.J, fig.feasible

        self.start = jax.jit(jax.vmap(start, (0, None, None)))
        self.switch = jax.jit(jax.vmap(switch, (0, 0, None, None, 0)))
        self.train = jax.jit(jax.vmap(train, (0, None, None, 0)))
        self.evaluate = jax.jit(jax.vmap(evaluate, (0, None, None)))


@functools.lru_cache(maxsize=None)
def programs(study: Study, layer_norm: bool, params_model) -> Programs:
    """The programs of one architecture, built (and compiled, on first use) once per process."""
    return Programs(study, layer_norm, params_model)


def instance_keys(seeds: int, conditions: int, round_index: int):
    """``[conditions * seeds]`` keys of a round: seed ``s`` has the same key in every condition (paired)."""
    import jax

    per_seed = [jax.random.fold_in(jax.random.PRNGKey(s), round_index) for s in range(seeds)]
    return jax.numpy.stack(per_seed * conditions)


# --------------------------------------------------------------------------------------------- the study
KEEP = ("normalised_reward", "feasible_share", "entropy")  # with the diagnostics: what a round records


def run(study: Study, budget: suite.Budget, conditions=CONDITIONS, progress: bool = True) -> dict:
    """Run (or continue) the study; each finished round is kept under ``<runs>/plasticity`` (its record and every
    network), so a rerun starts after the last round done. Returns the result document."""
    import jax
    import jax.numpy as jnp
    from flax import serialization

    from wta_jax.agents.diagnostics import COLUMNS as DIAGNOSTICS
    from wta_jax.io import atomic_write_bytes, atomic_write_text
    from wta_jax.params import Params
    from wta_jax.preprocessing.progress import format_seconds
    from wta_jax.training.driver import versions

    folder = os.path.join(budget.runs, NAME)
    sets = os.path.join(suite.sets_folder(budget), NAME)
    os.makedirs(folder, exist_ok=True)
    rounds = schedule(study.rounds)
    archs = sorted({c.layer_norm for c in conditions})
    groups = {ln: [c for c in conditions if c.layer_norm == ln] for ln in archs}
    progs = {ln: programs(study, ln, Params()) for ln in archs}
    keep = KEEP + tuple(DIAGNOSTICS)
    record = {"study": dataclasses.asdict(study), "sizes": SIZES, "budget": budget.name,
              "conditions": [dataclasses.asdict(c) for c in conditions], "versions": versions()}
    config_path = os.path.join(folder, "config.json")
    if os.path.exists(config_path):
        with open(config_path) as fh:
            old = json.load(fh)
        # Round r's task depends on r alone, so a study may be extended by more rounds: all else must agree.
        same = lambda d: {**d, "study": {**d["study"], "rounds": None}}  # noqa: E731
        if ({k: same(old).get(k) for k in ("study", "sizes", "conditions")}
                != {k: same(record)[k] for k in ("study", "sizes", "conditions")}):
            raise SystemExit(f"{folder} holds a study of another configuration; move it away or pass --runs")
    atomic_write_text(config_path, json.dumps(record, indent=2) + "\n")

    def ckpt(ln: bool, r: int) -> str:
        """The networks of every instance of an architecture after round ``r``."""
        return os.path.join(folder, f"networks_{'layernorm' if ln else 'plain'}_{r:02d}.msgpack")

    done = []
    while os.path.exists(os.path.join(folder, f"round_{len(done):02d}.json")) and len(done) < len(rounds):
        with open(os.path.join(folder, f"round_{len(done):02d}.json")) as fh:
            done.append(json.load(fh))
    params = {}
    started, first = time.perf_counter(), len(done)
    for rnd in rounds[len(done):]:
        t0 = time.perf_counter()
        data, held, J_opt, beta = load_task(rnd, study, sets)
        beta = jnp.asarray(beta)
        out = {"round": rnd.index, "kind": rnd.kind, "label": rnd.label, "conditions": {}}
        for ln in archs:
            prog, conds = progs[ln], groups[ln]
            keys = instance_keys(study.seeds, len(conds), rnd.index)
            if rnd.index == 0:
                runner, share = prog.start(keys, data, beta), jnp.zeros(len(keys))
            else:
                if ln not in params:  # resumed: the networks of the last round done
                    like = jax.eval_shape(prog.start, keys, data, beta).params  # the shapes; nothing runs
                    with open(ckpt(ln, rnd.index - 1), "rb") as fh:
                        params[ln] = serialization.from_bytes(like, fh.read())
                action = jnp.asarray(np.repeat([SWITCHES.index(c.switch) for c in conds], study.seeds))
                runner, share = prog.switch(params[ln], keys, data, beta, action)
            scale = jnp.asarray(np.repeat([c.npe_scale for c in conds], study.seeds), jnp.float32)
            runner, metrics = prog.train(runner, data, beta, scale)
            J, feasible = jax.device_get(prog.evaluate(runner.params, held, beta))
            params[ln] = runner.params
            metrics = jax.device_get(metrics)
            tail = max(1, study.updates // 5)
            for i, c in enumerate(conds):
                rows = slice(i * study.seeds, (i + 1) * study.seeds)
                gap = np.nanmean(J[rows] / J_opt[None] - 1.0, axis=1)
                out["conditions"][c.name] = {
                    "gap": gap.tolist(), "feasible": feasible[rows].mean(1).tolist(),
                    "redo_share": np.asarray(share)[rows].tolist(),
                    "end": {k: float(np.nanmean(np.asarray(metrics[k])[rows, -tail:])) for k in keep},
                    "curve": np.nanmean(np.asarray(metrics["normalised_reward"])[rows], 0).tolist()}
        for ln in archs:
            atomic_write_bytes(ckpt(ln, rnd.index), serialization.to_bytes(jax.device_get(params[ln])))
        out["seconds"] = time.perf_counter() - t0
        atomic_write_text(os.path.join(folder, f"round_{rnd.index:02d}.json"), json.dumps(out) + "\n")
        done.append(out)
        if progress:
            rate = (time.perf_counter() - started) / (len(done) - first)
            gaps = ", ".join(f"{n} {100 * np.mean(v['gap']):.2f}" for n, v in out["conditions"].items())
            print(f"plasticity round {len(done)}/{len(rounds)} ({rnd.kind}: {rnd.label}) {out['seconds']:.0f} s, "
                  f"ETA {format_seconds(rate * (len(rounds) - len(done)))}; held-out gap %: {gaps}", flush=True)
    return {**record, "rounds": done, "schedule": [dataclasses.asdict(r) for r in rounds]}


# --------------------------------------------------------------------------------------------- the analysis
def _table(doc: dict, name: str, key: str = "gap") -> np.ndarray:
    """``[rounds, seeds]`` of a condition's per-seed ``key``."""
    return np.asarray([r["conditions"][name][key] for r in doc["rounds"]], float)


def analyse(doc: dict) -> dict:
    """Per condition: the gap minus the fresh network's (paired by seed) per round, with 95 % bootstrap
    intervals over seeds, and its mean over the rounds after the first (all, per kind, the last cycle)."""
    fresh = _table(doc, "fresh")
    kinds = np.asarray([r["kind"] for r in doc["rounds"]])
    later = np.arange(len(kinds)) >= 1
    last = np.arange(len(kinds)) >= max(1, len(kinds) - len(KINDS))
    out = {}
    for c in doc["conditions"]:
        d = _table(doc, c["name"]) - fresh  # [R, seeds]
        lo, hi = suite.bootstrap_interval(d)
        summary = {}
        for what, rows in [("after_first", later), ("last_cycle", last)] + [(k, later & (kinds == k)) for k in KINDS]:
            if rows.any():
                per_seed = d[rows].mean(0)[None]  # [1, seeds]
                s_lo, s_hi = suite.bootstrap_interval(per_seed)
                summary[what] = {"mean": float(per_seed.mean()), "lo": float(s_lo[0]), "hi": float(s_hi[0])}
        if later.sum() >= 2:  # the trend: each seed's least-squares slope over rounds 2 onwards, per 10 rounds
            r = np.arange(len(kinds))[later]
            slope = 10 * np.polyfit(r, d[later], 1)[0][None]  # [1, seeds]
            t_lo, t_hi = suite.bootstrap_interval(slope)
            summary["trend_per_10_rounds"] = {"mean": float(slope.mean()), "lo": float(t_lo[0]),
                                              "hi": float(t_hi[0])}
        if "warm" in {x["name"] for x in doc["conditions"]} and later.any():  # the same, against warm start
            per_seed = (_table(doc, c["name"]) - _table(doc, "warm"))[later].mean(0)[None]
            w_lo, w_hi = suite.bootstrap_interval(per_seed)
            summary["minus_warm"] = {"mean": float(per_seed.mean()), "lo": float(w_lo[0]), "hi": float(w_hi[0])}
        out[c["name"]] = {"difference": {"mean": d.mean(1).tolist(), "lo": lo.tolist(), "hi": hi.tolist()},
                          "gap": _table(doc, c["name"]).mean(1).tolist(), "summary": summary}
    return out


def _pp(x: dict | None) -> str:
    """A difference of gaps in percentage points with its interval."""
    if not x:
        return "n/a"
    return f"{100 * x['mean']:+.2f} [{100 * x['lo']:+.2f}, {100 * x['hi']:+.2f}]"


DORMANT = ("dormant_unit", "dormant_later", "dormant_target", "dormant_summary", "dormant_scorer",
           "dormant_reserve", "dormant_value")


def markdown(doc: dict) -> str:
    st, an = doc["study"], doc["analysis"]
    rounds = doc["rounds"]
    seq = ", ".join(f"{r['round'] + 1} {r['label']}" for r in rounds)
    lines = [f"Task-switch study: {len(rounds)} rounds ({seq}), {st['updates']} updates of {st['num_envs']} x "
             f"{st['num_steps']} environment steps per round, {st['seeds']} paired seeds per condition; "
             f"scenarios {SIZES['units']} units v {SIZES['targets']} targets, {SIZES['paths']} paths per pair, "
             f"{st['train_count']} training and {st['heldout_count']} held-out per task; hidden {st['hidden']}.",
             "",
             "Held-out greedy gap minus the fresh network's on the same round and seed, percentage points, mean "
             "over rounds 2 onwards and its 95 % bootstrap interval over seeds (negative: better than a fresh "
             "network); the mean gap itself over every round; end-of-round diagnostics averaged over rounds 2 "
             "onwards, the encoder's weight norm at the end of the last round. Trend: the least-squares slope of "
             "that difference over rounds 2 onwards, points per 10 rounds (positive: falling behind the fresh "
             "network as rounds go on, the mark of plasticity loss). Minus warm: the same difference against the warm "
             "network instead of the fresh one (what an intervention adds to warm start).",
             "",
             "| condition | mean gap % | minus fresh: rounds 2+ | trend per 10 rounds | minus warm | weights | "
             "map | code | last cycle | dormant share | GRU saturated | srank context | encoder norm | "
             "ReDo share at switch |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for c in doc["conditions"]:
        n = c["name"]
        s = an[n]["summary"]
        ends = [r["conditions"][n]["end"] for r in rounds[1:]] or [rounds[0]["conditions"][n]["end"]]
        dormant = np.mean([[e[k] for k in DORMANT] for e in ends])
        sat = np.mean([e["saturated_gru"] for e in ends])
        srank = np.mean([e["srank_context"] for e in ends])
        norm = rounds[-1]["conditions"][n]["end"]["norm_encoder"]
        share = np.mean([np.mean(r["conditions"][n]["redo_share"]) for r in rounds[1:]]) if len(rounds) > 1 else 0
        lines.append(f"| {n} | {100 * np.mean(an[n]['gap']):.2f} | {_pp(s.get('after_first'))} | "
                     f"{_pp(s.get('trend_per_10_rounds'))} | {_pp(s.get('minus_warm'))} | {_pp(s.get('weights'))} | "
                     f"{_pp(s.get('map'))} | "
                     f"{_pp(s.get('code'))} | {_pp(s.get('last_cycle'))} | {100 * dormant:.1f} % | {100 * sat:.1f} % | "
                     f"{srank:.1f} | {norm:.1f} | {100 * share:.1f} % |")
    lines += ["", "![the main figure](plasticity.png)", "", "![diagnostics](plasticity_diagnostics.png)", "",
              "![training curves](plasticity_curves.png)", ""]
    lines += ["", "Per round (held-out gap %, mean over seeds):", "",
              "| condition | " + " | ".join(f"{r['round'] + 1} {r['label']}" for r in rounds) + " |",
              "| --- |" + " --- |" * len(rounds)]
    for c in doc["conditions"]:
        lines.append(f"| {c['name']} | " + " | ".join(f"{100 * g:.2f}" for g in an[c["name"]]["gap"]) + " |")
    return "\n".join(lines)


STYLE = {"fresh": ("k", "-"), "warm": ("C0", "-"), "npe": ("C3", "-"), "npe_x0.01": ("C3", ":"),
         "npe_x0.1": ("C3", "--"), "npe_x10": ("C1", "--"), "npe_x100": ("C1", ":"), "shrink_perturb": ("C2", "-"),
         "redo": ("C4", "-"), "layernorm": ("C5", "-"), "layernorm_npe": ("C6", "-")}


def draw(doc: dict, stem: str) -> list[str]:
    """``<stem>.png`` (the main figure), ``<stem>_diagnostics.png`` and ``<stem>_curves.png``."""
    from wta_jax.render import plt, save_figure

    rounds = doc["rounds"]
    x = np.arange(1, len(rounds) + 1)
    ticks = [f"{r['round'] + 1} {r['label']}" for r in rounds]
    names = [c["name"] for c in doc["conditions"]]
    an = doc["analysis"]

    # A condition whose gaps run far above the fresh network's (a broken one) would flatten every other line:
    # it is left off the axes' range and named in a note.
    fresh_gap = max(np.mean(an["fresh"]["gap"]), 1e-6)
    off = [n for n in names if np.mean(an[n]["gap"]) > 5 * fresh_gap]
    fig, axes = plt.subplots(1, 2, figsize=(14, 5))
    ranges = ([], [])
    for n in names:
        colour, ls = STYLE.get(n, ("grey", "-"))
        d = an[n]["difference"]
        if n != "fresh":
            axes[0].plot(x, 100 * np.asarray(d["mean"]), ls, color=colour, marker="o", ms=3, label=n)
            axes[0].fill_between(x, 100 * np.asarray(d["lo"]), 100 * np.asarray(d["hi"]), color=colour, alpha=0.1)
        axes[1].plot(x, 100 * np.asarray(an[n]["gap"]), ls, color=colour, marker="o", ms=3, label=n)
        if n not in off:
            ranges[0].extend(100 * np.asarray(d["lo"] + d["hi"]))
            ranges[1].extend(100 * np.asarray(an[n]["gap"]))
    for ax, values in zip(axes, ranges):
        lo, hi = min(values), max(values)
        pad = 0.1 * (hi - lo) + 1e-3
        ax.set_ylim(lo - pad, hi + pad)
        if off:
            ax.text(0.01, 0.01, "off the scale (mean gap %s): %s" % (
                ", ".join(f"{100 * np.mean(an[n]['gap']):.1f} %" for n in off), ", ".join(off)),
                transform=ax.transAxes, fontsize=7, va="bottom")
    axes[0].axhline(0, color="k", lw=0.8)
    axes[0].set_ylabel("held-out gap minus the fresh network's (points)")
    axes[1].set_ylabel("held-out greedy gap (%)")
    for ax in axes:
        ax.set_xticks(x, ticks, fontsize=7, rotation=90)
        ax.set_xlabel("round (task)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2)
    axes[1].legend(fontsize=7, ncol=2)
    axes[0].set_title("plasticity: a warm network's gap above a fresh one's (95 % CI over seeds)")
    axes[1].set_title("the gaps themselves")
    paths = [save_figure(fig, f"{stem}.png")]

    panels = (("mean dormant share (ReLU layers)", lambda e: np.mean([e[k] for k in DORMANT])),
              ("GRU saturated share", lambda e: e["saturated_gru"]),
              ("srank of the context", lambda e: e["srank_context"]),
              ("srank of the step summary", lambda e: e["srank_summary"]),
              ("norm of the encoder", lambda e: e["norm_encoder"]), ("gradient norm", lambda e: e["grad_norm"]))
    fig, axes = plt.subplots(2, 3, figsize=(15, 8))
    for ax, (title, get) in zip(axes.ravel(), panels):
        for n in names:
            if n in off:
                continue
            colour, ls = STYLE.get(n, ("grey", "-"))
            ax.plot(x, [get(r["conditions"][n]["end"]) for r in rounds], ls, color=colour, marker="o", ms=3, label=n)
        ax.set_title(title, fontsize=10)
        ax.set_xticks(x, ticks, fontsize=6, rotation=90)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=6, ncol=2)
    fig.suptitle("end-of-round diagnostics (mean over seeds, last fifth of each round's updates)"
                 + (f"; not drawn: {', '.join(off)}" if off else ""))
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    paths.append(save_figure(fig, f"{stem}_diagnostics.png"))

    fig, ax = plt.subplots(figsize=(14, 4.5))
    per = len(rounds[0]["conditions"][names[0]]["curve"])
    for n in names:
        if n in off:
            continue
        colour, ls = STYLE.get(n, ("grey", "-"))
        y = np.concatenate([r["conditions"][n]["curve"] for r in rounds])
        ax.plot(np.arange(len(y)), y, ls, color=colour, lw=1, label=n)
    for r in range(1, len(rounds)):
        ax.axvline(r * per, color="grey", lw=0.5)
    ax.set_xlabel("update (a grey line at each switch)")
    ax.set_ylabel("normalised reward of training episodes" + (f" (not drawn: {', '.join(off)})" if off else ""))
    ax.set_ylim(bottom=max(ax.get_ylim()[0], -1.0))
    ax.legend(fontsize=7, ncol=4)
    ax.grid(alpha=0.3)
    paths.append(save_figure(fig, f"{stem}_curves.png"))
    return paths


def rounded(x, digits: int = 4):
    """``x`` (nested lists and dicts) with its floats to ``digits`` significant digits: a smaller result file."""
    if isinstance(x, float):
        return float(f"{x:.{digits}g}") if np.isfinite(x) else x
    if isinstance(x, dict):
        return {k: rounded(v, digits) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [rounded(v, digits) for v in x]
    return x


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    suite.add_budget_args(ap)
    ap.add_argument("--conditions", nargs="+", choices=[c.name for c in CONDITIONS], default=None,
                    help="a subset of the conditions (fresh, the reference, is always run)")
    args = ap.parse_args(argv)
    budget = suite.budget_of(args)
    chosen = CONDITIONS if args.conditions is None else tuple(
        c for c in CONDITIONS if c.name == "fresh" or c.name in args.conditions)
    started = time.perf_counter()
    doc = run(STUDIES[budget.name], budget, chosen)
    doc["analysis"] = analyse(doc)
    doc["study_seconds"] = sum(r["seconds"] for r in doc["rounds"])  # the rounds' own time, however many runs
    doc = {k: (v if k in ("study", "sizes", "conditions", "versions", "schedule") else rounded(v))
           for k, v in doc.items()}
    common.write_result(budget.results, NAME, doc, markdown(doc), started=started, compact=True)
    for path in draw(doc, os.path.join(budget.results, NAME)):
        print(f"wrote {path}")
    return doc


if __name__ == "__main__":
    main()
