"""Benchmarks that print their figures (``wta bench prep|model|train``). Timings belong here, never in tests."""
from __future__ import annotations

import resource
import time

import numpy as np


def peak_rss_mib() -> float:
    """Peak resident memory of this process (and of finished children), MiB."""
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return max(own, kids) / 1024.0


def bench_prep(map_path: str | None, count: int, seed: int, families=("s1", "s2", "s5")) -> dict:
    """One-time map cost, then per-scenario milliseconds (mean, p95) for each family, single process."""
    from wta_jax.preprocessing.scenarios import FAMILIES, load_map, random_scenario
    from wta_jax.params import Params

    params = Params().to_dict()
    t0 = time.perf_counter()
    ctx = load_map(map_path, params, cache_dir=None)  # no cache: the true one-time cost
    map_s = time.perf_counter() - t0
    out = {"map": ctx.raster.name, "raster_px": list(ctx.raster.image.shape), "corners": ctx.graph.num_nodes,
           "edges": int(len(ctx.graph.edges)), "map_seconds": round(map_s, 3),
           **{k: round(v, 3) for k, v in ctx.seconds.items()}, "families": {}}
    print(f"map {ctx.raster.name}: raster {ctx.raster.image.shape[1]}x{ctx.raster.image.shape[0]} px in "
          f"{ctx.seconds['raster']:.2f} s; graph {ctx.graph.num_nodes} corners, {len(ctx.graph.edges)} edges in "
          f"{ctx.seconds['graph']:.2f} s (corners {ctx.seconds['graph_corners']:.2f}, connectivity "
          f"{ctx.seconds['graph_connectivity']:.2f}, all-pairs {ctx.seconds['graph_all_pairs']:.2f})")
    for fam in families:
        f = FAMILIES[fam]
        times = []
        for s in range(count):
            rng = np.random.default_rng([seed, s])
            t = time.perf_counter()
            random_scenario(ctx, rng, f.unit_types(), f.targets, f.paths, params)
            times.append(1000 * (time.perf_counter() - t))
        times = np.asarray(times)
        out["families"][fam] = {"mean_ms": round(float(times.mean()), 1),
                                "p95_ms": round(float(np.percentile(times, 95)), 1), "count": count}
        print(f"{fam}: {count} scenarios, mean {times.mean():.1f} ms, p95 {np.percentile(times, 95):.1f} ms per "
              f"scenario (one process)")
    # A set as `wta prep` draws it: all cores, wall time per scenario (the map is already loaded).
    import os
    import sys

    from wta_jax.preprocessing.scenarios import generate_set

    workers = 1 if "jax" in sys.modules else (os.cpu_count() or 1)  # generate_set does not fork beside JAX
    n_set = max(count, 10) * 10
    t = time.perf_counter()
    generate_set(ctx, "s1", n_set, seed + 1, params, workers=workers, progress=False)
    wall = time.perf_counter() - t
    out["s1_set"] = {"count": n_set, "workers": workers, "seconds": round(wall, 2),
                     "ms_per_scenario": round(1000 * wall / n_set, 1)}
    print(f"s1 set of {n_set} with {workers} workers: {wall:.1f} s, {1000 * wall / n_set:.1f} ms per scenario "
          f"(wall time over the set)")
    out["peak_rss_mib"] = round(peak_rss_mib(), 1)
    print(f"peak memory {out['peak_rss_mib']:.0f} MiB")
    return out


def _bench_set(family: str, count: int, seed: int) -> dict:
    """A benchmark set on the default map, cached under the cache folder (drawn once per family/count/seed)."""
    import os

    from wta_jax.preprocessing.scenarios import default_cache_dir, generate_set, load_map, write_set
    from wta_jax.io import load_set
    from wta_jax.params import Params

    path = os.path.join(default_cache_dir(), f"bench-{family}-{count}-{seed}.npz")
    if not os.path.exists(path):
        os.makedirs(os.path.dirname(path), exist_ok=True)
        params = Params().to_dict()
        ctx = load_map(None, params)
        write_set(path, generate_set(ctx, family, count, seed, params, workers=os.cpu_count() or 1))
    return load_set(path)


def _timeit(fn, *args, repeat: int = 3) -> float:
    import jax

    jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t)
    return best


def bench_model(count: int, seed: int) -> dict:
    """Plans scored per second, environment steps per second, and the solver table (time, gap to exact)."""
    sets = {fam: _bench_set(fam, count, seed) for fam in ("s1", "s2")}  # before JAX starts (forked workers)
    sets["s5"] = _bench_set("s5", 4, seed)
    import jax
    import jax.numpy as jnp

    from wta_jax.env import AssignmentEnv, make_env_data
    from wta_jax.io import set_params
    from wta_jax.evaluate import gap_to_exact
    from wta_jax.model import cost, scenarios_from_set, slice_tree
    from wta_jax.solvers import solve

    out: dict = {"device": str(jax.devices()[0]), "plans_per_second": {}, "solvers": {}}
    for fam in ("s1", "s5"):
        d = sets[fam]
        p = set_params(d)
        data = make_env_data(scenarios_from_set(d), p)
        scen, der = slice_tree(data.scen, 0), slice_tree(data.der, 0)
        _, n, k, l = d["path_valid"].shape
        batch = 1 << 18
        key = jax.random.PRNGKey(0)
        t = jax.random.randint(key, (batch, n), -1, k)
        q = jax.random.randint(key, (batch, n), 0, l)
        score = jax.jit(lambda t, q: jax.vmap(cost, (None, None, None, 0, 0))(scen, der, p, t, q).J)
        sec = _timeit(score, t, q)
        out["plans_per_second"][fam] = batch / sec
        print(f"cost function, {fam}: {batch / sec:,.0f} plans scored per second (batch {batch}, one scenario)")
    # Environment steps per second, random legal actions, 1,024 environments, auto-reset.
    d = sets["s1"]
    p = set_params(d)
    env = AssignmentEnv(p, make_env_data(scenarios_from_set(d), p))
    n_env, n_steps = 1024, 64

    def run(key):
        keys = jax.random.split(key, n_env)
        states, obs = jax.vmap(env.reset)(keys)

        def body(carry, k):
            states, obs = carry
            ka, kr = jax.random.split(k)
            a = jax.random.categorical(ka, jnp.where(obs.action_mask, 0.0, -jnp.inf))
            states, obs, r, done, _ = jax.vmap(env.step)(states, a)
            rs, ro = jax.vmap(env.reset)(jax.random.split(kr, n_env))
            pick = lambda new, old: jnp.where(done.reshape((-1,) + (1,) * (old.ndim - 1)), new, old)  # noqa
            states = jax.tree_util.tree_map(pick, rs, states)
            obs = jax.tree_util.tree_map(pick, ro, obs)
            return (states, obs), r.sum()

        _, rs = jax.lax.scan(body, (states, obs), jax.random.split(key, n_steps))
        return rs.sum()

    sec = _timeit(jax.jit(run), jax.random.PRNGKey(1))
    out["env_steps_per_second"] = n_env * n_steps / sec
    print(f"environment, s1: {n_env * n_steps / sec:,.0f} steps per second ({n_env} environments, random legal "
          f"actions, observation included)")
    for fam in ("s1", "s2"):
        d = sets[fam]
        p = set_params(d)
        data = make_env_data(scenarios_from_set(d), p)
        exact = solve("exact", p, data)
        rows = {}
        for method in ("exact", "greedy", "ga", "local"):
            res = exact if method == "exact" else solve(method, p, data, seed=seed)
            g = gap_to_exact(data, p, res.target, res.path, exact)
            rows[method] = {"seconds_per_scenario": res.seconds_per_scenario, "mean_gap": g["mean_gap"],
                            "max_gap": g["max_gap"], "feasible": g["feasible"]}
            print(f"{fam} {method:>6}: {res.seconds_per_scenario:8.3f} s per scenario, mean gap to exact "
                  f"{100 * g['mean_gap']:6.2f} % (max {100 * g['max_gap']:6.2f} %), feasible {g['feasible']:.0%} "
                  f"[{data.num_scenarios} scenarios, compile included]")
        out["solvers"][fam] = rows
    out["peak_rss_mib"] = round(peak_rss_mib(), 1)
    print(f"peak memory {out['peak_rss_mib']:.0f} MiB")
    return out


def matmul_rate(n: int = 2048) -> float:
    """Measured dense float32 matrix-multiply rate of the default device, FLOP/s."""
    import jax
    import jax.numpy as jnp

    a = jax.random.normal(jax.random.PRNGKey(0), (n, n), jnp.float32)
    f = jax.jit(lambda x: x @ x)
    return 2.0 * n ** 3 / _timeit(f, a, repeat=5)


def time_training(cfg, p, data, seed: int, updates: int, repeats: int):
    """``(runner, first, times)``: a :class:`~wta_jax.training.driver.Trainer` of ``cfg`` (one seed) run for a
    compiled first chunk of ``updates`` updates (``first`` seconds, compiling mostly), then ``repeats`` timed
    chunks (``times``, seconds each)."""
    import jax

    from wta_jax.training.driver import Trainer

    trainer = Trainer(cfg, p, data, seeds=1, seed=seed, chunk=updates)
    t0 = time.perf_counter()
    runner, m = trainer.run_chunk(trainer.init())
    jax.block_until_ready(runner)
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):  # the CPU's speed wanders; callers take the best
        t1 = time.perf_counter()
        runner, m = trainer.run_chunk(runner)
        jax.block_until_ready(runner)
        times.append(time.perf_counter() - t1)
    return runner, first, times


def _bench_env_data(seed: int):
    """``(params, EnvData)`` of the 100-scenario s1 bench set (the set is built before JAX starts: forked
    workers)."""
    d = _bench_set("s1", 100, seed)
    from wta_jax.env import make_env_data
    from wta_jax.io import set_params
    from wta_jax.model import scenarios_from_set

    p = set_params(d)
    return p, make_env_data(scenarios_from_set(d), p)


def bench_train(seed: int, env_counts=(64, 256, 1024, 4096), updates: int = 2, repeats: int = 3,
                plan: bool = True) -> dict:
    """Env steps per second of the full training program (rollout + PPO update + NPE) per batch size: the
    best of ``repeats`` timed chunks of ``updates`` updates after a compiled first chunk; then, with ``plan``,
    planning's figures (:func:`bench_plan`)."""
    p, data = _bench_env_data(seed)
    import jax

    from wta_jax.agents.gsppo import GsppoConfig

    rate = matmul_rate()
    out = {"device": str(jax.devices()[0]), "matmul_flops": rate, "runs": []}
    print(f"float32 matmul rate: {rate / 1e9:.1f} GFLOP/s ({jax.devices()[0]})")
    for e in env_counts:
        cfg = GsppoConfig(num_envs=e, updates=updates)
        runner, first, times = time_training(cfg, p, data, seed, updates, repeats)
        sec = min(times)
        steps = cfg.num_steps * e * updates
        per_step = network_flops_per_env_step(cfg, runner, e)
        row = {"num_envs": e, "env_steps_per_second": steps / sec, "first_chunk_seconds": first,
               "compile_seconds_estimate": first - sec, "timed_seconds": times, "flops_per_env_step": per_step,
               "matmul_share": per_step * steps / sec / rate, "peak_rss_mib": peak_rss_mib()}
        out["runs"].append(row)
        print(f"num_envs {e:5d}: {steps / sec:9,.0f} env steps/s (rollout + update + NPE), compile ~"
              f"{first - sec:5.1f} s, {per_step / 1e6:6.2f} MFLOP per env step (network), "
              f"{100 * row['matmul_share']:5.1f} % of the matmul rate, peak memory {row['peak_rss_mib']:.0f} MiB")
    if plan:
        out.update(bench_plan(seed, data=data, p=p))
    return out


def bench_algos(seed: int, algos, env_counts=(256, 1024), updates: int = 2, repeats: int = 2) -> dict:
    """Every training algorithm at each batch size: env steps per second of its whole jitted update (rollout,
    buffer, gradient steps; off-policy ones past their warm-up), gradient steps per env step, the first chunk's
    extra time (compiling, mostly) and the process's peak memory so far (it only grows: read each row as
    "at most")."""
    p, data = _bench_env_data(seed)
    import dataclasses

    import jax

    from wta_jax.agents.replay import ReplayConfig
    from wta_jax.agents.registry import config_class

    n_units = int(data.scen.unit_type.shape[1])
    out = {"device": str(jax.devices()[0]), "runs": []}
    for algo in algos:
        for e in env_counts:
            cls = config_class(algo)
            cfg = cls(algo=algo, num_envs=e, updates=updates)
            off = isinstance(cfg, ReplayConfig)
            if off:
                cfg = dataclasses.replace(cfg, learning_starts=0)
            _, first, times = time_training(cfg, p, data, seed, updates, repeats)
            sec = min(times)
            per_update = cfg.env_steps_per_update(n_units)
            grads = cfg.grad_steps if off else cfg.update_epochs * cfg.num_minibatches
            row = {"algo": algo, "num_envs": e, "env_steps_per_second": per_update * updates / sec,
                   "grad_steps_per_env_step": grads / per_update,
                   "samples_per_grad_step": cfg.batch_size if off else per_update // cfg.num_minibatches,
                   "first_chunk_extra_seconds": first - sec, "peak_rss_mib": peak_rss_mib()}
            out["runs"].append(row)
            print(f"{algo:8s} num_envs {e:5d}: {row['env_steps_per_second']:9,.0f} env steps/s, "
                  f"{row['grad_steps_per_env_step']:.5f} gradient steps per env step "
                  f"({row['samples_per_grad_step']} samples each), compile ~{first - sec:5.1f} s, peak memory "
                  f"{row['peak_rss_mib']:.0f} MiB", flush=True)
    return out


def bench_diagnostics(seed: int, algos=("gsppo", "ppo"), env_counts=(256, 1024), updates: int = 2,
                      repeats: int = 5) -> dict:
    """The cost of the plasticity diagnostics: each algorithm's update with them on and off, the timed chunks
    of the two alternating (so both see the same machine load), the fastest of ``repeats`` each."""
    p, data = _bench_env_data(seed)
    import dataclasses

    import jax

    from wta_jax.agents.registry import config_class
    from wta_jax.training.driver import Trainer

    out = {"device": str(jax.devices()[0]), "runs": []}
    for algo in algos:
        for e in env_counts:
            cfg = config_class(algo)(algo=algo, num_envs=e, updates=updates)
            trainers = {on: Trainer(dataclasses.replace(cfg, diagnostics=on), p, data, seeds=1, seed=seed,
                                    chunk=updates) for on in (True, False)}
            runners = {}
            for on, t in trainers.items():  # compile both first
                runners[on], m = t.run_chunk(t.init())
                jax.block_until_ready(m)
            times = {True: [], False: []}
            for _ in range(repeats):
                for on, t in trainers.items():
                    t1 = time.perf_counter()
                    runners[on], m = t.run_chunk(runners[on])
                    jax.block_until_ready(m)
                    times[on].append(time.perf_counter() - t1)
            steps = cfg.env_steps_per_update(int(data.scen.unit_type.shape[1])) * updates
            row = {"algo": algo, "num_envs": e, "env_steps_per_second_on": steps / min(times[True]),
                   "env_steps_per_second_off": steps / min(times[False])}
            row["cost_share"] = 1 - row["env_steps_per_second_on"] / row["env_steps_per_second_off"]
            out["runs"].append(row)
            print(f"{algo:8s} num_envs {e:5d}: {row['env_steps_per_second_on']:9,.0f} env steps/s with the "
                  f"diagnostics, {row['env_steps_per_second_off']:9,.0f} without ({100 * row['cost_share']:+.1f} %)",
                  flush=True)
    return out


def bench_plan(seed: int, data=None, p=None, repeats: int = 3, policy_file: str | None = None) -> dict:
    """Greedy planning of 4,000 s1 scenarios with an initial (untrained) default network, batched as
    :func:`wta_jax.plan.plan_set` batches; the best of ``repeats`` timed runs after a compiled warm-up.

    Three figures: without the cover guard, and with the guard on every episode; then the shipped policy (or
    the one in the file ``policy_file``) as ``wta plan`` runs it, with the default guard (on s1, whose every
    step is the guard's exact endgame, on every episode: :func:`wta_jax.plan.plan_set`)."""
    if data is None:
        d = _bench_set("s1", 100, seed)
    import jax
    import jax.numpy as jnp

    from wta_jax.env import make_env_data
    from wta_jax.io import set_params
    from wta_jax.model import scenarios_from_set
    from wta_jax.plan import PLAN_BATCH, greedy_batch, plan_set
    from wta_jax.policy import Policy, load_policy
    from wta_jax.training.driver import Trainer
    from wta_jax.agents.gsppo import GsppoConfig

    if data is None:
        p = set_params(d)
        data = make_env_data(scenarios_from_set(d), p)
    cfg = GsppoConfig()
    trainer = Trainer(cfg, p, data, seeds=1, seed=seed, chunk=1)
    params = jax.tree_util.tree_map(lambda x: x[0], trainer.init().params)
    big = jax.tree_util.tree_map(lambda x: jnp_repeat(x, 40), data)  # 4,000 scenarios
    policy = Policy(cfg, params)

    def guarded_everywhere():
        for start in range(0, big.num_scenarios, PLAN_BATCH):
            idx = jnp.arange(start, min(start + PLAN_BATCH, big.num_scenarios))
            jax.block_until_ready(greedy_batch(cfg, p, params, big, idx, True))

    out = {}
    shipped = load_policy(policy_file)
    for name, run in (("plan_scenarios_per_second", lambda: plan_set(policy, p, big, 0, guard=False)),
                      ("plan_guarded_scenarios_per_second", guarded_everywhere),
                      ("plan_shipped_scenarios_per_second", lambda: plan_set(shipped, p, big))):
        run()
        sec = float("inf")
        for _ in range(repeats):
            t = time.perf_counter()
            run()
            sec = min(sec, time.perf_counter() - t)
        out[name] = big.num_scenarios / sec
    print(f"greedy planning: {out['plan_scenarios_per_second']:,.0f} s1 scenarios per second without the cover "
          f"guard, {out['plan_guarded_scenarios_per_second']:,.0f} with it on every episode ({big.num_scenarios} "
          f"scenarios in batches of {PLAN_BATCH}, compile excluded, best of {repeats}); the shipped policy with "
          f"the default guard{'' if policy_file is None else ' (' + policy_file + ')'}: "
          f"{out['plan_shipped_scenarios_per_second']:,.0f}")
    return out


def network_flops_per_env_step(cfg, runner, batch: int) -> float:
    """FLOPs of the network per env step of training: one forward in the rollout, and per PPO epoch one
    forward and its backward (taken as twice the forward). XLA's cost analysis of one forward pass (no loops:
    its analysis of a whole scanned update counts each loop body once, not once per iteration)."""
    import jax
    import jax.numpy as jnp

    net = cfg.network()
    params = jax.tree_util.tree_map(lambda x: x[0], runner.params)
    obs = jax.tree_util.tree_map(lambda x: x[0], runner.obs)
    h = jnp.zeros((batch, cfg.hidden))
    fwd = jax.jit(lambda pp, hh, oo: net.apply(pp, hh, oo, jnp.zeros((batch,), bool)))
    ca = fwd.lower(params, h, obs).compile().cost_analysis()
    flops = (ca[0] if isinstance(ca, list) else ca).get("flops", float("nan")) / batch
    return flops * (1 + 3 * cfg.update_epochs)


def jnp_repeat(x, times: int):
    import jax.numpy as jnp

    return jnp.concatenate([x] * times, axis=0)
