"""Why SAC and CrossQ never keep the zh or the hq in reserve: their first decisions, or their continuation?

The exact optimum keeps the zh or the hq (the first two units of every s1 episode) in reserve 1.44 times a
plan on the validation set; SAC's and CrossQ's greedy plans never do, and neither the entropy bonus, the twin
minimum, one-step targets nor exploration changed that (``experiments/results/soft_*.md``). Two readings are
left. Either their first decisions are *wrong for their own continuation* (keeping the zh would pay even with
the rest of the plan theirs: the critics misjudge the reserve), or they are *right for it* (their later
decisions cannot use a reserved zh or hq, so sending it is the better move for this policy: a local optimum
that better critics of the same policy would not leave).

The probe decides between them: for each validation scenario it forces the first ``k`` units (``k = 1``: the
zh; ``k = 2``: zh and hq) to the exact plan's actions and lets the policy plan the rest greedily (no guard),
beside the policy's own greedy plan (``k = 0``) and the exact one. If forcing lowers ``J``, the policy's first
decisions are wrong for its own greedy continuation. The same forcing with the rest *drawn* from the policy
(``T = 1``, 8 draws) is what a soft critic values: if forcing raises that ``J``, the critics are right about
the stochastic policy they evaluate, and the greedy plans pay for its noise.

``--run`` also reads a SAC or CrossQ run's critics (its last checkpoint) at the first step: which action they
rate best there, beside the actor's probabilities.

    python experiments/soft_reserve_probe.py --policy sac=checkpoints/soft_entropy_300/sac_flat/params.msgpack \\
        --policy gsppo=checkpoints/default/params.msgpack --run sac=checkpoints/soft_entropy_300/sac_flat

Writes ``experiments/results/<name>.json`` and ``.md`` (``--name``, default ``soft_reserve_probe``).
"""
from __future__ import annotations

import argparse
import functools
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from experiments.evaluate_policy import load, write_report  # noqa: E402

VALIDATION = os.path.join(HERE, "results", "sets", "valid_s1_256_555.npz")
SAMPLED = 8  # draws of the sampled continuation per scenario


def forced_rollouts(policy, p, data):
    """``run(forced [S, N], k, key=None) -> target, path [S, N]``: plans (no guard) of every scenario, the first
    ``k`` steps taking ``forced`` (environment actions) instead of the policy's choice, the rest its most likely
    actions, or (with a ``key``) actions drawn from it (its own distribution, ``T = 1``). One compiled program
    per policy and mode: ``k`` is an argument, not a constant."""
    import jax
    import jax.numpy as jnp

    from wta_jax.plan import NEG_INF

    env = policy.config.policy_env(p, data)
    net = policy.network
    index = jnp.arange(data.num_scenarios)

    @functools.partial(jax.jit, static_argnums=3)
    def run(forced, k, keys, sample: bool):
        b = index.shape[0]
        states = jax.vmap(env.reset_state)(index)

        def body(carry, xs):
            states, h = carry
            t, kt = xs
            obs = jax.vmap(env.observe)(states)
            h, logits, _ = net.apply(policy.params, h, obs, jnp.full((b,), t == 0))
            logits = jnp.where(obs.action_mask, logits, NEG_INF)
            own = jax.random.categorical(kt, logits) if sample else jnp.argmax(logits, -1)
            action = jnp.where(t < k, forced[:, t], own)
            states, _, _, _ = jax.vmap(env.step_state)(states, action)
            return (states, h), None

        (states, _), _ = jax.lax.scan(body, (states, net.initial_carry(b)), (jnp.arange(env.N), keys))
        return states.target, states.path

    def call(forced, k: int, key=None):
        keys = jax.random.split(jax.random.PRNGKey(0) if key is None else key, env.N)
        return run(jnp.asarray(forced), jnp.asarray(k, jnp.int32), keys, key is not None)

    return call


def probe(name: str, path: str, p, data, exact) -> list[dict]:
    import jax

    from wta_jax.agents.imitation import expert_actions
    from wta_jax.evaluate import gap_to_exact
    from wta_jax.params import HQ, ZH
    from wta_jax.plan import load_policy
    from wta_jax.model import cost_set

    policy = load_policy(path)
    forced_rollout = forced_rollouts(policy, p, data)
    found = np.asarray(exact.found)
    forced = expert_actions(np.where(found[:, None], np.asarray(exact.target), -1), np.asarray(exact.path),
                            data.scen.path_valid.shape[-1])
    gain = np.isin(np.asarray(data.scen.unit_type), (ZH, HQ))
    rows = []
    for k in (0, 1, 2):
        t, q = forced_rollout(forced, k)
        sampled = []
        for d in range(SAMPLED):  # the same forcing, the rest drawn from the policy: what its critics value
            ts, qs = forced_rollout(forced, k, jax.random.PRNGKey(100 + d))
            sampled.append(np.asarray(cost_set(data.scen, data.der, p, ts, qs).J)[found].mean())
        g = gap_to_exact(data, p, t, q, exact)
        J = np.asarray(cost_set(data.scen, data.der, p, t, q).J)
        res = np.asarray(t) < 0
        rows.append({"policy": name, "path": path, "forced": k, "feasible": g["feasible"], "mean_gap": g["mean_gap"],
                     "mean_J": float(J[found].mean()), "reserve": float(res.sum(1).mean()),
                     "zh_hq_reserve": float((res & gain).sum(1).mean()),
                     "later_reserve": float((res & ~gain).sum(1).mean()),
                     "sampled_mean_J": float(np.mean(sampled))})
        print(rows[-1], flush=True)
    return rows


def critic_view(name: str, run: str, p, data, exact) -> dict:
    """What a soft actor-critic's run (its folder: the last checkpoint holds the critics) thinks at the first
    step of each validation scenario: where the critics' best action is the exact plan's, or the reserve;
    the critics' ``Q(reserve) - max Q(options)``; the actor's ``log pi(reserve) - max log pi(options)`` and
    ``pi(reserve)``; the temperature."""
    import jax
    import jax.numpy as jnp

    from wta_jax.agents.imitation import expert_actions
    from wta_jax.agents.networks import OptionQ
    from wta_jax.agents.replay import masked_log_softmax
    from wta_jax.plan import load_policy
    from wta_jax.training.driver import Trainer, latest_checkpoint, restore_checkpoint

    policy = load_policy(os.path.join(run, "params.msgpack"))
    cfg = policy.config
    if cfg.algo not in ("sac", "crossq"):
        raise ValueError(f"{run}: a {cfg.algo} run has no soft critics to read")
    ckpt = os.path.join(run, "ckpt")
    step = latest_checkpoint(ckpt)
    if step is None:
        raise FileNotFoundError(f"{run}: no checkpoint to read the critics from")
    runner = restore_checkpoint(ckpt, step, Trainer(cfg, p, data, chunk=1).init())
    critics = jax.tree_util.tree_map(lambda x: x[0], runner.critic)  # seed 0; twins on the leading axis
    norm = getattr(cfg, "critic_norm", "none")
    critic = OptionQ(hidden=cfg.critic_hidden, norm=norm)  # inference mode: running statistics
    env = cfg.policy_env(p, data)
    states = jax.vmap(env.reset_state)(jnp.arange(data.num_scenarios))
    obs = jax.vmap(env.observe)(states)
    q = np.asarray(jax.vmap(lambda c: critic.apply(c, obs))(critics).min(0))
    mask = np.asarray(obs.action_mask)
    q = np.where(mask, q, -np.inf)
    actor = cfg.network()
    logp = np.asarray(masked_log_softmax(actor.apply(policy.params, obs, method=actor.logits), obs.action_mask))
    logp = np.where(mask, logp, -np.inf)
    found = np.asarray(exact.found)
    first = expert_actions(np.asarray(exact.target), np.asarray(exact.path), data.scen.path_valid.shape[-1])[:, 0]
    best = q.argmax(1)
    alpha = float(np.exp(np.asarray(runner.log_alpha)[0]))
    return {"run": name, "folder": run, "checkpoint": int(step), "alpha": alpha,
            "critic_best_is_exact": float((best == first)[found].mean()),
            "critic_best_is_reserve": float((best == 0).mean()),
            "q_reserve_minus_best_option": float((q[:, 0] - q[:, 1:].max(1)).mean()),
            "logp_reserve_minus_best_option": float((logp[:, 0] - logp[:, 1:].max(1)).mean()),
            "pi_reserve": float(np.exp(logp[:, 0]).mean()),
            "actor_best_is_reserve": float((logp.argmax(1) == 0).mean())}


def markdown(doc: dict) -> str:
    e = doc["exact"]
    out = [f"Forcing the first units to the exact plan's actions, the policy greedy for the rest, no guard "
           f"(`{doc['command']}`; 256 validation scenarios, Helsinki s1 seed 555). The exact plans: mean J "
           f"{e['mean_J']:.4f}, {e['reserve']:.2f} units in reserve a plan, {e['zh_hq_reserve']:.2f} of them zh "
           f"or hq, {e['later_reserve']:.2f} later units.", "",
           "| policy | first units forced | feasible | mean gap | mean J | reserve a plan | zh + hq | later units | "
           f"mean J, the rest sampled ({SAMPLED} draws) |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    what = {0: "none (its own plan)", 1: "zh", 2: "zh, hq"}
    for r in doc["rows"]:
        out.append(f"| {r['policy']} | {what[r['forced']]} | {r['feasible']:.1%} | {100 * r['mean_gap']:.2f} % | "
                   f"{r['mean_J']:.4f} | {r['reserve']:.2f} | {r['zh_hq_reserve']:.2f} | {r['later_reserve']:.2f} | "
                   f"{r['sampled_mean_J']:.4f} |")
    if doc.get("critics"):
        out += ["", "The soft actor-critics' first step (zh), critics against actor (the runs' last checkpoints; "
                "the critics' twin minimum, inference mode):", "",
                "| run | temperature | critics' best = exact plan's | critics' best = reserve | Q(reserve) - best "
                "option | actor's log pi(reserve) - best option | pi(reserve) | actor's best = reserve |",
                "| --- | --- | --- | --- | --- | --- | --- | --- |"]
        for c in doc["critics"]:
            out.append(f"| {c['run']} | {c['alpha']:.4f} | {c['critic_best_is_exact']:.1%} | "
                       f"{c['critic_best_is_reserve']:.1%} | {c['q_reserve_minus_best_option']:+.3f} | "
                       f"{c['logp_reserve_minus_best_option']:+.1f} | {c['pi_reserve']:.2g} | "
                       f"{c['actor_best_is_reserve']:.1%} |")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    from wta_jax.params import HQ, ZH

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", action="append", required=True, metavar="NAME=PARAMS",
                    help="a policy to probe (repeatable)")
    ap.add_argument("--run", action="append", default=[], metavar="NAME=FOLDER",
                    help="a SAC or CrossQ run folder whose critics to read at the first step (repeatable)")
    ap.add_argument("--name", default="soft_reserve_probe")
    args = ap.parse_args(argv)
    p, data, exact = load(VALIDATION)
    found = np.asarray(exact.found)
    res = np.asarray(exact.target)[found] < 0
    gain = np.isin(np.asarray(data.scen.unit_type), (ZH, HQ))[found]
    doc = {"command": "python experiments/soft_reserve_probe.py " + " ".join(
               [f"--policy {x}" for x in args.policy] + [f"--run {x}" for x in args.run]),
           "exact": {"mean_J": float(np.asarray(exact.optimum)[found].mean()), "reserve": float(res.sum(1).mean()),
                     "zh_hq_reserve": float((res & gain).sum(1).mean()),
                     "later_reserve": float((res & ~gain).sum(1).mean())},
           "rows": []}
    for spec in args.policy:
        name, _, path = spec.partition("=")
        doc["rows"] += probe(name, path, p, data, exact)
    doc["critics"] = []
    for spec in args.run:
        name, _, run = spec.partition("=")
        doc["critics"].append(critic_view(name, run, p, data, exact))
        print(doc["critics"][-1], flush=True)
    stem = os.path.join(HERE, "results", args.name)
    write_report(stem, doc, markdown(doc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
