"""The decision process of docs/model.md section 5 as a pure-functional environment (Jumanji style).

One episode assigns the units of one scenario, one unit per step, in a fixed order (``N`` steps). The action
of a step is ``0`` = reserve, or ``1 + j * L + k`` = target ``j`` by path ``k``. Masked: paths that are not
allowed, actions that would push ``raw_j`` above ``z_max * Zs[j]``, padded targets, and every action but
reserve for a padded unit.

Reward: ``r_t = J(plan before step t) - J(plan after step t)``, where units not yet assigned count as reserve.
The return of an episode is therefore ``J(all reserve) - J(final plan)``; ``J(all reserve) = lam * z_min * K``
is a constant of the scenario, so the return equals ``-J`` of the final plan up to that constant.

Training may shape that cost with ``cover_penalty`` (``kappa``, 0 by default): the environment's cost is then
``J + kappa * (number of targets short of coverage)``, everywhere it is used (reward, ``J_now``, the options'
change of cost). The reason: ``lam V`` is proportional to the shortfall, so a target left 1 % short costs
``lam * 0.01`` -- less than sending one more unit -- and a policy that learns ``J`` keeps such plans, which
the model counts as failures. Every figure the environment reports (``StepInfo.figures``) is the model's
(docs/model.md section 4).

:meth:`AssignmentEnv.guarded_mask` is the action mask less the actions after which no feasible plan remains
(the cover guard, :mod:`wta_jax.guard`): a constraint for decoding, which neither the observation nor the
dynamics use. Before the guard's exact endgame (episodes longer than s1's) it also prefers the actions after
which the largest-first rule still completes a covering (:func:`wta_jax.guard.certified_mask`).

Everything is jit- and vmap-safe: no Python control flow on traced values, no host round trips.

Observation fields (``N`` units, ``K`` targets, ``L`` paths; sizes may differ between sets, the features do
not depend on them):

* ``unit [U]`` -- the current unit: type one-hot (4), firepower ``Z_i / mean Z``, priority ``Im / 6``,
  defence ``Df / 4``, day flag, share of the episode done, unassigned firepower (this unit and later ones)
  over ``S0``, remaining coverage need over ``S0``, and whether it is a real unit (not padding): 12.
* ``targets [K, T]`` -- each target's group so far: ``Zs / mean Zs``, raw firepower / ``Zs``, effective
  firepower / ``(z_min Zs)``, remaining need / ``Zs``, headroom ``(z_max Zs - raw) / Zs``, counts of units,
  hq, zh and bz (/ 4), group time, threat and dynamic impact (each times ``K`` over its normaliser), max web,
  raw firepower of the later units that can reach it / ``Zs``, remaining need over that firepower (capped at
  4), short-of-coverage flag, target mask, empty-group flag.
* ``options [K, L, O]`` -- each (target, path) of the current unit: the change of the cost if taken, and its
  four weighted parts and the change of the violation, then ``c``, ``m``, ``de`` (times ``K`` over their
  normalisers), ``web``, ``Pdes``, ``Ele``, ``dis / Lref``, ``cong``, ``exposed / l0``, ``danger``, whether the
  target would then be covered, the path's rank ``k / L``, the action mask, the target mask, whether the
  target's group is still empty, and ``Zs / mean Zs``: 22 (0 where the action is masked).
* ``later [N, K, F]`` -- what is still to come, per (unit, target): 1 where the unit is assigned after the
  current one and has an allowed path to the target (every feature is 0 elsewhere), its firepower
  ``Z / mean Z``, type one-hot (4), and over its allowed paths to the target the least ``c``, ``m``, ``de``
  (times ``K`` over their normalisers) and the least ``web``. A policy pools it over units (a set of any size).
* ``reserve [R]`` -- the reserve option: change of ``J`` (always 0) and the unit's share of unassigned force.
* ``action_mask [1 + K L]`` -- legal actions.
* ``J_now []`` -- the cost of the plan so far: the return still to come is ``J_now - J_final``.
"""
from __future__ import annotations

from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from wta_jax.model import (FEASIBLE_TOL, Derived, Figures, Groups, Scenario, figures_from_groups, group_stats,
                           target_terms)
from wta_jax.guard import certified_mask, guard_mask, has_open_steps
from wta_jax.params import BZ, HQ, ZH, Params

UNIT_FEATURES = 12
TARGET_FEATURES = 18
OPTION_FEATURES = 22
RESERVE_FEATURES = 2
LATER_FEATURES = 10


class Observation(NamedTuple):
    unit: chex.Array  # [U]
    targets: chex.Array  # [K, T]
    options: chex.Array  # [K, L, O]
    later: chex.Array  # [N, K, F] the units still to come, per target
    reserve: chex.Array  # [R]
    action_mask: chex.Array  # [1 + K * L] bool
    J_now: chex.Array  # [] cost of the plan so far (the return to go is J_now - J_final)


@struct.dataclass
class State:
    index: chex.Array  # [] int32, scenario of the set
    step: chex.Array  # [] int32, the unit being assigned
    target: chex.Array  # [N] int32, -1 reserve (and not yet assigned)
    path: chex.Array  # [N] int32
    J: chex.Array  # [] float32, the environment's cost of the plan so far (J when cover_penalty = 0)
    scen: Scenario  # this scenario's tensors
    der: Derived  # and its derived quantities


class StepInfo(NamedTuple):
    figures: Figures  # of the plan after this step (final figures when done)
    index: chex.Array  # scenario index


@struct.dataclass
class EnvData:
    """A scenario set on the device: batched :class:`Scenario` and :class:`Derived` (leading axis ``S``), the
    step-independent part of the ``later`` observation (:func:`later_table`, ``[S, N, K, F]``) and each
    scenario's exact optimum ``J_opt [S]`` where known (NaN elsewhere; for :func:`normalised_reward`).

    ``option_order [O]`` (int, optional): a permutation of the option features; where given, every observation's
    ``options[..., f]`` is feature ``option_order[f]`` (the plasticity study's control task: the same problem
    in a code the network must learn anew). ``None``, the default, is the features in their documented order.

    ``expert_action [S, N]`` (int, optional): the environment's action at each step of an exact plan of each
    scenario (:func:`wta_jax.agents.imitation.expert_actions`), a row of -1 where none is known; what GSPPO's
    ``imitation_coef`` clones. ``None``, the default: no plans."""

    scen: Scenario
    der: Derived
    later: chex.Array
    J_opt: chex.Array
    option_order: chex.Array | None = None
    expert_action: chex.Array | None = None

    @property
    def num_scenarios(self) -> int:
        return self.scen.unit_type.shape[0]


class AssignmentEnv:
    """``reset``/``step`` over a scenario set held on the device. The params record is static; so is
    ``cover_penalty`` (see the module docstring)."""

    def __init__(self, params: Params, data: EnvData, cover_penalty: float = 0.0):
        if cover_penalty < 0:
            raise ValueError(f"cover_penalty must be >= 0, not {cover_penalty}")
        self.params = params
        self.data = data
        self.cover_penalty = float(cover_penalty)
        _, self.N, self.K, self.L = data.scen.path_valid.shape
        self.num_actions = 1 + self.K * self.L

    # ------------------------------------------------------------------ reset / step
    def reset(self, key: chex.PRNGKey) -> tuple[State, Observation]:
        """A random scenario of the set."""
        index = jax.random.randint(key, (), 0, self.data.num_scenarios)
        return self.reset_to(index)

    def reset_to(self, index: chex.Array) -> tuple[State, Observation]:
        state = self.reset_state(index)
        return state, self.observe(state)

    def reset_state(self, index: chex.Array) -> State:
        """The start state of scenario ``index`` (no observation: see :meth:`observe`)."""
        scen = jax.tree_util.tree_map(lambda x: x[index], self.data.scen)
        der = jax.tree_util.tree_map(lambda x: x[index], self.data.der)
        target = jnp.full((self.N,), -1, jnp.int32)
        path = jnp.zeros((self.N,), jnp.int32)
        # The all-reserve plan's cost in closed form (no group statistics: auto-reset builds a fresh state for
        # every environment at every step). Every real target is short of coverage.
        J = initial_J(self.params, scen) + self.cover_penalty * jnp.sum(scen.target_mask.astype(jnp.float32))
        J = J.astype(jnp.float32)
        return State(index=jnp.asarray(index, jnp.int32), step=jnp.zeros((), jnp.int32), target=target,
                     path=path, J=J, scen=scen, der=der)

    def step(self, state: State, action: chex.Array) -> tuple[State, Observation, chex.Array, chex.Array, StepInfo]:
        """Assign the current unit. Returns ``(state, observation, reward, done, info)``.

        An illegal action is taken as reserve (the policy never samples one: its logits are masked).
        """
        new, reward, done, info = self.step_state(state, action)
        return new, self.observe(new), reward, done, info

    def step_state(self, state: State, action: chex.Array) -> tuple[State, chex.Array, chex.Array, StepInfo]:
        """:meth:`step` without the observation (for auto-reset: observe once, after choosing the state)."""
        mask = self.action_mask(state)
        action = jnp.where(mask[action], action, 0)
        j = jnp.where(action > 0, (action - 1) // self.L, -1)
        k = jnp.where(action > 0, (action - 1) % self.L, 0)
        i = state.step
        target = state.target.at[i].set(j.astype(jnp.int32))
        path = state.path.at[i].set(k.astype(jnp.int32))
        g = group_stats(state.scen, state.der, target, path)
        fig = figures_from_groups(state.scen, state.der, g, self.params)
        F = target_terms(g, state.scen.target_fp, self.params).F
        J = fig.J + self.cover_penalty * jnp.sum(self._short(F, state.scen.target_fp) * state.scen.target_mask)
        new = state.replace(step=i + 1, target=target, path=path, J=J)
        done = new.step >= self.N
        reward = state.J - J
        return new, reward, done, StepInfo(figures=fig, index=state.index)

    def _short(self, F: chex.Array, zs: chex.Array) -> chex.Array:
        """1.0 where a target's effective firepower ``F`` falls short of ``z_min * zs`` (beyond float rounding)."""
        return ((self.params.z_min * zs - F) / zs > FEASIBLE_TOL).astype(jnp.float32)

    # ------------------------------------------------------------------ observation
    def action_mask(self, state: State) -> chex.Array:
        return self._mask_and_groups(state)[0]

    def guarded_mask(self, state: State, certify: bool = True, remaining: int | None = None) -> chex.Array:
        """``[1 + K L]``: :meth:`action_mask` less the actions after which the plan can no longer be feasible
        (the cover guard, :mod:`wta_jax.guard`); the plain mask where the guard leaves no action (the plan
        already cannot be feasible). A decoding constraint: the observation and the dynamics do not use it.

        ``certify`` (default; it changes nothing where the whole episode is the guard's exact endgame, as in
        s1 and s3): of those actions, the ones after which the largest-first rule still completes a covering
        (:func:`wta_jax.guard.certified_mask`), where there are any. Before the endgame the guard alone is
        sound but incomplete (a third of s5's guarded greedy plans ended infeasible); the preference is not
        sound, so it never empties the mask.

        ``remaining`` (optional, static: ``N - 1 - step``, :func:`wta_jax.guard.step_window`): the same mask with
        less work (a rollout that scans its steps in segments passes it, :func:`wta_jax.guard.step_segments`)."""
        mask, guarded, certified = self.guard_masks(state, certify, remaining)
        if certified is not None:
            guarded = jnp.where(jnp.any(certified), certified, guarded)
        return jnp.where(jnp.any(guarded) & (state.step < self.N), guarded, mask)

    def guard_masks(self, state: State, certify: bool = True, remaining: int | None = None
                    ) -> tuple[chex.Array, chex.Array, chex.Array | None]:
        """``(action mask, guarded, certified)``, each ``[1 + K L]``: the plain mask, the sound guard's actions
        (:func:`wta_jax.guard.guard_mask`) and, with ``certify`` where the episode has steps before the exact
        endgame, those of them the largest-first rule certifies (:func:`wta_jax.guard.certified_mask`; else
        None). :meth:`guarded_mask` combines them."""
        scen, der, p = state.scen, state.der, self.params
        mask, g, opt = self._mask_and_groups(state)
        i = jnp.minimum(state.step, self.N - 1)
        old, new = self._terms(state, g, i)
        zs = scen.target_fp
        after = (jnp.arange(self.N) > state.step) & scen.unit_mask
        args = (p, scen, der, g, i, after, self.data.later[state.index], self._short(old.F, zs) > 0,
                self._short(new.F, zs[:, None]) > 0)
        res_ok, opt_ok = guard_mask(*args, remaining=remaining)
        guarded = jnp.concatenate([res_ok[None], (opt & opt_ok).reshape(-1)])
        if not (certify and has_open_steps(self.N, self.K)):
            return mask, guarded, None
        res_c, opt_c = certified_mask(*args, remaining=remaining)
        return mask, guarded, guarded & jnp.concatenate([res_c[None], opt_c.reshape(-1)])

    def _mask_and_groups(self, state: State) -> tuple[chex.Array, Groups, chex.Array]:
        """``(action_mask [1 + K L], groups, options' mask [K, L])``."""
        scen, der, p = state.scen, state.der, self.params
        i = jnp.minimum(state.step, self.N - 1)
        g = group_stats(scen, der, state.target, state.path)
        room = g.raw + der.Z[i] <= p.z_max * scen.target_fp + 1e-6  # [K]
        opt = der.allowed[i] & room[:, None] & scen.target_mask[:, None] & scen.unit_mask[i]  # [K, L]
        opt = opt & (state.step < self.N)
        return jnp.concatenate([jnp.ones((1,), bool), opt.reshape(-1)]), g, opt

    def _terms(self, state: State, g: Groups, i: chex.Array):
        """Each target's terms as it is, ``[K]``, and with unit ``i`` added by each path, ``[K, L]``."""
        scen, der, p = state.scen, state.der, self.params
        ut = scen.unit_type[i]
        col = lambda x: x[:, None]  # noqa: E731  [K] -> [K, 1]
        added = g.replace(raw=col(g.raw) + der.Z[i], hqnum=col(g.hqnum) + (ut == HQ),
                          zhnum=col(g.zhnum) + (ut == ZH), bznum=col(g.bznum) + (ut == BZ),
                          cmax=jnp.maximum(col(g.cmax), der.c[i]), webmax=jnp.maximum(col(g.webmax), der.web[i]))
        return target_terms(g, scen.target_fp, p), target_terms(added, col(scen.target_fp), p)

    def observe(self, state: State) -> Observation:
        scen, der, p = state.scen, state.der, self.params
        # Each option (j, k) changes only target j's group: its terms with unit i added by path k, [K, L].
        # J separates over targets (docs/model.md section 4), so the change of J is the change of those terms.
        mask, g, opt = self._mask_and_groups(state)
        i = jnp.minimum(state.step, self.N - 1)
        old, new = self._terms(state, g, i)
        K, L = self.K, self.L
        ut = scen.unit_type[i]
        zs = scen.target_fp
        tm = scen.target_mask.astype(jnp.float32)
        kreal = jnp.maximum(tm.sum(), 1.0)
        col = lambda x: x[:, None]  # noqa: E731  [K] -> [K, 1]
        b = p.beta
        parts = [b[0] * (new.t - col(old.t)) / der.T0, b[1] * der.m[i] / der.M0,
                 -b[2] * (-der.Z[i] + p.eta * (new.over - col(old.over))) / der.S0, b[3] * der.de[i] / der.De0,
                 new.V - col(old.V) + (~der.allowed[i]).astype(jnp.float32)]
        short_old, short_new = self._short(old.F, zs), self._short(new.F, col(zs))
        dJ = (parts[0] + parts[1] + parts[2] + parts[3] + p.lam * parts[4]
              + self.cover_penalty * (short_new - col(short_old)))
        # Left as the shipped policy was trained: it differs from 1 - short_new only within float rounding of
        # exact coverage, and unifying the two changes training runs (the demo's figures moved).
        covered = (new.F >= p.z_min * zs[:, None]).astype(jnp.float32)
        optf = jnp.stack([
            dJ, *parts,
            der.c[i] * kreal / der.T0, der.m[i] * kreal / der.M0, der.de[i] * kreal / der.De0,
            der.web[i], der.Pdes[i], der.Ele[i], scen.dis[i] / jnp.maximum(der.Lref, 1.0), scen.cong[i],
            scen.exposed[i] / p.l0_m, scen.danger[i], covered,
            jnp.broadcast_to(jnp.arange(L) / L, (K, L)), opt.astype(jnp.float32),
            jnp.broadcast_to(tm[:, None], (K, L)),
            jnp.broadcast_to((g.n_units == 0)[:, None].astype(jnp.float32), (K, L)),
            jnp.broadcast_to(zs[:, None] / jnp.maximum(jnp.sum(zs * tm) / kreal, 1e-6), (K, L)),
        ], axis=-1)
        optf = jnp.where(opt[..., None], optf, 0.0)
        if self.data.option_order is not None:
            optf = optf[..., self.data.option_order]
        F = old.F
        need = jnp.maximum(0.0, p.z_min * zs - F) * tm
        later_f, reach = self._later(state)
        tgt = jnp.stack([
            zs / jnp.maximum(jnp.sum(zs * tm) / kreal, 1e-6), g.raw / zs, F / (p.z_min * zs), need / zs,
            (p.z_max * zs - g.raw) / zs, g.n_units / 4, g.hqnum / 4, g.zhnum / 4, g.bznum / 4,
            old.t * kreal / der.T0, g.Msum * kreal / der.M0,
            g.Desum * kreal / der.De0, g.webmax, reach / zs, jnp.minimum(need / jnp.maximum(reach, 1e-6), 4.0),
            short_old, tm, (g.n_units == 0).astype(jnp.float32),
        ], axis=-1) * tm[:, None]
        to_assign = (jnp.arange(self.N) >= state.step) & scen.unit_mask  # this unit and the later ones
        unassigned = jnp.sum(jnp.where(to_assign, der.Z, 0.0))
        nreal = jnp.maximum(scen.unit_mask.sum(), 1)
        unit = jnp.concatenate([
            jax.nn.one_hot(ut, 4),
            jnp.stack([der.Z[i] / jnp.maximum(der.S0 / nreal, 1e-6), der.Im[i] / 6.0, der.Df[i] / 4.0,
                       (scen.day == 1).astype(jnp.float32), state.step / nreal, unassigned / der.S0,
                       jnp.sum(need) / der.S0, scen.unit_mask[i].astype(jnp.float32)]),
        ])
        reserve = jnp.stack([jnp.zeros(()), der.Z[i] / jnp.maximum(unassigned, 1e-6)])
        return Observation(unit=unit, targets=tgt, options=optf, later=later_f, reserve=reserve, action_mask=mask,
                           J_now=state.J)

    def _later(self, state: State) -> tuple[chex.Array, chex.Array]:
        """``later [N, K, F]`` (see the module docstring) and the later units' raw firepower per target ``[K]``."""
        after = (jnp.arange(self.N) > state.step) & state.scen.unit_mask  # [N], strictly after the current unit
        feats = jnp.where(after[:, None, None], self.data.later[state.index], 0.0)
        reach = jnp.sum(jnp.where(feats[..., 0] > 0, state.der.Z[:, None], 0.0), 0)  # [K]
        return feats, reach


def later_table(scen: Scenario, der: Derived) -> chex.Array:
    """``[N, K, F]``: the step-independent part of the ``later`` observation of one scenario (every unit
    counted; :meth:`AssignmentEnv.observe` keeps the units after the current one)."""
    ok = der.allowed & scen.unit_mask[:, None, None] & scen.target_mask[None, :, None]  # [N, K, L]
    can = ok.any(-1)  # [N, K]
    least = lambda x: jnp.min(jnp.where(ok, x, jnp.inf), -1)  # noqa: E731  [N, K]
    n, k = can.shape
    kreal = jnp.maximum(scen.target_mask.sum(), 1)
    nreal = jnp.maximum(scen.unit_mask.sum(), 1)
    zrel = der.Z / jnp.maximum(der.S0 / nreal, 1e-6)
    unit = jnp.broadcast_to(jnp.concatenate([zrel[:, None], jax.nn.one_hot(scen.unit_type, 4)], -1)[:, None],
                            (n, k, 5))
    pair = jnp.stack([least(der.c) * kreal / der.T0, least(der.m) * kreal / der.M0,
                      least(der.de) * kreal / der.De0, least(der.web)], -1)  # [N, K, 4]
    feats = jnp.concatenate([jnp.ones((n, k, 1)), unit, pair], -1)
    return jnp.where(can[..., None], feats, 0.0).astype(jnp.float32)


def initial_J(params: Params, scen: Scenario) -> chex.Array:
    """``J`` of the all-reserve plan: the constant by which an episode's return differs from ``-J``."""
    return params.lam * params.z_min * jnp.sum(scen.target_mask.astype(jnp.float32))


def make_env_data(scen: Scenario, params: Params, J_opt=None, expert_action=None) -> EnvData:
    """The set on the device; ``J_opt [S]``: the scenarios' exact optima (NaN or inf where unknown or where
    no feasible plan exists; default: none known); ``expert_action [S, N]``: see :class:`EnvData` (checked
    for shape only; :func:`wta_jax.agents.imitation.expert_trajectories` checks that the plans are legal)."""
    from wta_jax.model import derive_set

    s, n = scen.unit_type.shape
    if J_opt is None:
        J_opt = np.full(s, np.nan, np.float32)
    J_opt = np.asarray(J_opt, np.float32)
    if J_opt.shape != (s,):
        raise ValueError(f"J_opt must hold one optimum per scenario, shape ({s},); got {J_opt.shape}")
    J_opt = np.where(np.isfinite(J_opt) & (J_opt > 0), J_opt, np.nan).astype(np.float32)
    if expert_action is not None:
        expert_action = np.asarray(expert_action, np.int32)
        if expert_action.shape != (s, n):
            raise ValueError(f"expert_action must hold one action per scenario and unit, shape ({s}, {n}); got "
                             f"{expert_action.shape}")
        expert_action = jnp.asarray(expert_action)
    der = derive_set(scen, params)
    return EnvData(scen=scen, der=der, later=jax.jit(jax.vmap(later_table))(scen, der), J_opt=jnp.asarray(J_opt),
                   expert_action=expert_action)


def normalised_reward(data: EnvData, index: chex.Array, final_J: chex.Array) -> chex.Array:
    """The paper's normalised reward of finished episodes, ``-(J / J* - 1)``: 0 at the optimum, negative above
    it (an infeasible plan's ``J`` holds its violation penalty). NaN where the scenario's ``J*`` is unknown.
    Shapes: ``index``, ``final_J`` ``[...]`` alike."""
    return 1.0 - final_J / data.J_opt[index]


def mean_where(x: chex.Array, where: chex.Array) -> chex.Array:
    """Mean of ``x`` over the entries where ``where`` holds and ``x`` is not NaN; NaN when there are none."""
    ok = where & ~jnp.isnan(x)
    n = ok.sum()
    return jnp.where(n > 0, jnp.where(ok, x, 0.0).sum() / jnp.maximum(n, 1), jnp.nan)
