"""TrainState, its init, the one training step, the scanned chunk and evaluation.

Everything a seed owns lives in one :class:`TrainState`. :meth:`Trainer.step`
is one env step of Algorithm 1 for one seed as a pure function, composed of
the named steps below in the algorithm's order; :meth:`Trainer.chunk` scans it
and is vmapped over seeds and jitted once. Each step is a named scope
(``scopes.step_scope``), so the compiled program says which step launched each
kernel (``benchmarks/kernels.py``).

Algorithm 1's lines, and where each is done (the README has the same table):

| line | what | where |
| --- | --- | --- |
| 1-4 | initialise pi_r, pi_f, D_r, D_f, f, f_hat, C | :meth:`Trainer.init` |
| 7 | a ~ pi_r(s), and a ~ pi_f(s): one of the two acts | :meth:`Trainer.choose_actions` |
| 8-10 | lambda1 <= C(s, a) <= lambda2: hand over | :meth:`Trainer.decide_phase` (``Rule.hand_over``) |
| 11, 19 | the env step | :meth:`Trainer.step_env` |
| 12 | the RND reward of s' | :meth:`Trainer.write_buffers` (``RND.reward``) |
| 13, 20 | add the transition to D_r or D_f | :meth:`Trainer.write_buffers` |
| 14-15 | sample B_r, update pi_r and f_hat | :meth:`Trainer.update_learners` |
| 21-22 | sample B_f, update pi_f | :meth:`Trainer.update_learners` |
| 23 | relabel the trial's c_1..T-1 with c_T | :meth:`Trainer.end_trial` (``buffer.relabel``) |
| 24 | update C | :meth:`Trainer.update_learners` (``Discriminator.update``) |
| 26-28 | s_T not in G: manual reset | :meth:`Trainer.apply_resets`, ``Rule.manual_reset_after_trial`` |
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from flax import struct

import envs
from arl_jax.algorithm import buffer as buffer_lib
from arl_jax.algorithm.curriculum import (
    FORWARD,
    RESET,
    Curriculum,
    Group,
    Limits,
    Methods,
    Signals,
    program_groups,
)
from arl_jax.algorithm.rollout import (
    by_distance,
    episode_metrics,
    rollout_first_success,
    soft_return,
    soft_return_horizon,
)
from arl_jax.algorithm.sharding import seed_sharding
from arl_jax.config import Config, buffer_capacity, concrete_dtype, derived, with_buffer_capacity
from arl_jax.learners.discriminator import Discriminator, DiscriminatorState
from arl_jax.learners.rnd import RND, RNDState
from arl_jax.learners.sac import SAC, SACHyper, SACState, Transition
from arl_jax.scopes import step_scope
from arl_jax.trees import merge_seeds, select_tree, split_seeds

__all__ = ["FORWARD", "RESET", "Counters", "TrainState", "Trainer"]


@struct.dataclass
class Counters:
    env_steps: jax.Array  # () int32
    trials: jax.Array  # () int32, finished trials
    successes: jax.Array  # () int32, finished trials that reached the goal
    manual_resets: jax.Array  # () int32, MR
    nonfinite_resets: jax.Array  # () int32, resets after NaN/inf physics (not in MR)
    reset_steps: jax.Array  # () int32, steps spent in the reset phase
    task_reward: jax.Array  # () float32, sparse task reward collected while training


@struct.dataclass
class TrainState:
    """Everything one seed owns. Under vmap every leaf gains a leading seed axis."""

    forward: SACState
    reset: SACState
    rnd: RNDState
    disc: DiscriminatorState
    forward_buffer: buffer_lib.Buffer
    reset_buffer: buffer_lib.Buffer
    env: envs.EnvState
    curriculum: Curriculum
    counters: Counters
    key: jax.Array  # raw uint32[2] key data


@struct.dataclass
class RoleSlots:
    """Both roles' SAC states held as the acting role's and the idle role's, through a chunk: the
    step updates ``acting`` where it lies, and the two trade places only on the steps where the
    role changes. (Choosing the acting role's state and writing it back every step, the layout
    before, was slower on the card at 10 and 100 seeds: benchmarks/RESULTS.md.)"""

    acting: SACState
    idle: SACState
    acting_is_forward: jax.Array  # () bool

    @classmethod
    def of(cls, forward: SACState, reset: SACState, acting_is_forward: jax.Array) -> RoleSlots:
        return cls(
            select_tree(acting_is_forward, forward, reset),
            select_tree(acting_is_forward, reset, forward),
            acting_is_forward,
        )

    @property
    def forward(self) -> SACState:
        return select_tree(self.acting_is_forward, self.acting, self.idle)

    @property
    def reset(self) -> SACState:
        return select_tree(self.acting_is_forward, self.idle, self.acting)

    def acting_as(self, forward_now: jax.Array) -> RoleSlots:
        """The slots with ``forward_now``'s role acting. A loop run once or not at all, not a select
        or ``lax.cond``: under vmap it runs only on the steps where some seed's role changed, and a
        loop's carry stays in place (a cond's pass-through branch copies every leaf)."""

        def swap(carry):
            slots, _ = carry
            return slots.replace(
                acting=slots.idle, idle=slots.acting, acting_is_forward=~slots.acting_is_forward
            ), False

        pending = forward_now != self.acting_is_forward
        return jax.lax.while_loop(lambda carry: carry[1], swap, (self, pending))[0]


@struct.dataclass
class StepKeys:
    """One step's random keys, split once from the seed's key."""

    carry: jax.Array  # the seed's key for the next step
    forward_act: jax.Array
    reset_act: jax.Array
    random_act: jax.Array
    forward_batch: jax.Array
    reset_batch: jax.Array
    forward_update: jax.Array
    reset_update: jax.Array
    manual_reset: jax.Array

    @classmethod
    def split(cls, key: jax.Array) -> StepKeys:
        return cls(*jax.random.split(key, 9))


@struct.dataclass
class Actions:
    """Both policies' actions at the current state (uniform random ones during the warm-up)."""

    forward: jax.Array
    reset: jax.Array
    warm: jax.Array  # () bool, still warming up: random actions, no updates


@struct.dataclass
class Phase:
    """Who acts this step: the method's rule, asked before acting."""

    in_reset: jax.Array  # () bool, the step began in a reset phase
    trial_begins: jax.Array  # () bool, the reset phase hands over now
    abort: jax.Array  # () bool, the running trial stops before acting (LNT)
    forward_now: jax.Array  # () bool, the forward policy acts
    action: jax.Array  # the action taken
    disc_prob: jax.Array  # () C(s, a) at the current state
    forward_steps_before: jax.Array  # () int32, trial steps taken before this one
    reset_steps_before: jax.Array  # () int32, reset steps taken before this one
    limits: Limits


@struct.dataclass
class Moved:
    """The env step and what it reached."""

    env: envs.EnvState  # the next state, before any manual reset
    obs: jax.Array  # the next observation (the current one where the physics blew up)
    finite: jax.Array  # () bool
    success: jax.Array  # () bool, s' in G: the step's task reward
    back_home: jax.Array  # () bool, s' is in the task's initial region


@struct.dataclass
class Written:
    """The buffers after this step's transition, and the reset reward it was stored with."""

    forward_buffer: buffer_lib.Buffer
    reset_buffer: buffer_lib.Buffer
    rnd: RNDState  # with this step's novelty recorded in its running statistics
    reset_reward: jax.Array
    rnd_bonus: jax.Array  # the unscaled novelty
    trial_start: jax.Array
    wrote_forward: jax.Array
    wrote_reset: jax.Array


@struct.dataclass
class TrialEnd:
    length: jax.Array  # () int32, the trial's steps so far, this one included
    ends: jax.Array  # () bool, the trial ends with this step
    outcome: jax.Array  # () bool, c_T: its last state is in the goal


def _nan_if_none(value):
    return float("nan") if value is None else value


def _start_prob(cur: Curriculum, phase: Phase) -> jax.Array:
    """C(s, a) where the running (or just ended) trial began: this step's if it begins now."""
    return jnp.where(phase.trial_begins, phase.disc_prob, cur.start_prob)


def _masked(metrics: dict, prefix: str, keep: jax.Array) -> dict:
    """Namespaced metrics, NaN where the update did not happen (the host takes nanmeans)."""
    return {f"{prefix}/{k}": jnp.where(keep, v, jnp.nan) for k, v in metrics.items()}


CALIBRATION_BINS = 8  # distance bins of the calibration diagnostic: 0-1, 1-2, ..., 7 and beyond


class Trainer:
    """The static parts of a run (env, learners, methods, sizes); pure methods over TrainState."""

    def __init__(self, cfg: Config, env: envs.Env | None = None):
        self.cfg = cfg
        self.env = env if env is not None else envs.make(cfg.env, cfg.physics)
        self.groups = program_groups(cfg)
        self.methods = Methods.of(self.groups)
        self.derived = derived(cfg, self.env.max_episode_steps)
        obs_size, act_size = self.env.observation_size, self.env.action_size
        dtype = jnp.dtype(concrete_dtype(cfg.speed.compute_dtype, jax.default_backend()))
        moments = jnp.dtype(cfg.speed.moment_dtype)
        # Algorithm 1's trials never end in a terminal, so the forward critic is standard SAC's;
        # the first-success trial's terminal at the goal would make avoiding it pay alpha * H per step.
        self.fixed_length_trials = cfg.curriculum.trial_end == "horizon"
        self.forward_sac = SAC(
            obs_size,
            act_size,
            cfg.forward,
            dtype,
            entropy_backup=self.fixed_length_trials,
            moment_dtype=moments,
        )
        plain = self.methods.rules[0].plain_reset_critic
        self.reset_sac = SAC(
            obs_size, act_size, cfg.reset, dtype, entropy_backup=not plain, moment_dtype=moments
        )
        # Where the program's methods disagree (LNT beside others), each seed's reset critic keeps or
        # drops the entropy term by its own method.
        self.mixed_reset_critics = cfg.reset.entropy_backup is None and self.methods.mixes(
            lambda r: r.plain_reset_critic
        )
        self.rnd = RND(obs_size, cfg.rnd, dtype, moments)
        self.disc = Discriminator(obs_size, act_size, cfg.disc, dtype)
        # Where both roles' learners have the same shapes and Adam settings, one update (of the role
        # that acted) serves both, and a chunk holds them in RoleSlots; otherwise both are updated.
        self.role_slots = (cfg.forward.hidden_sizes, cfg.forward.adam_b1, cfg.forward.adam_b2) == (
            cfg.reset.hidden_sizes,
            cfg.reset.adam_b1,
            cfg.reset.adam_b2,
        )

    @property
    def n_seeds(self) -> int:
        """Seeds in the program: ``cfg.seeds`` for each group (method and range)."""
        return self.cfg.seeds * len(self.groups)

    def buffer_bytes(self) -> int:
        """Host or device bytes the buffers of all seeds need."""
        per = buffer_lib.nbytes(self.derived.buffer_capacity, self.env.observation_size, self.env.action_size)
        return 2 * self.n_seeds * per

    def batch_bytes(self) -> int:
        """An estimate of the bytes one step's updates hold in batch-sized temporaries, all seeds:
        each network's layer outputs, their gradients and pre-activations (float32) for every
        sample of the batch. The forward and reset learners pass an actor and two critics and
        their targets (four passes), RND its target and predictor, C one."""
        obs, act = self.env.observation_size, self.env.action_size
        cfg = self.cfg
        units = sum(
            passes * (sum(getattr(cfg, section).hidden_sizes) + obs + act)
            for section, passes in (("forward", 4), ("reset", 4), ("rnd", 2), ("disc", 1))
        )
        return self.n_seeds * cfg.batch_size * 4 * 3 * units

    def state_bytes(self) -> int:
        """Bytes the whole train state of all seeds needs (buffers, networks, targets, optimiser
        states), from its shapes alone: nothing is allocated."""
        shapes = jax.eval_shape(self.init, jax.random.PRNGKey(0))
        return self.n_seeds * sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(shapes))

    def seed_keys(self) -> jax.Array:
        """``[n_seeds, 2]``: seed i's key depends on the base seed and i only (not on the seed
        count or ``first_seed``), and seed i of every group gets the same key, so groups are
        compared paired."""
        base = jax.random.PRNGKey(self.cfg.seed)
        return jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.asarray(self.seed_indices()))

    def seed_indices(self) -> list[int]:
        """``[n_seeds]``: each seed's index i in its group (from ``cfg.first_seed``), which its keys
        and its rows in the metrics carry."""
        first = self.cfg.first_seed
        return [first + i for _ in self.groups for i in range(self.cfg.seeds)]

    def seed_groups(self) -> list[Group]:
        """``[n_seeds]``: the group of each seed in the program (``cfg.seeds`` in a row per group)."""
        return [g for g in self.groups for _ in range(self.cfg.seeds)]

    def seed_lambdas(self) -> tuple[jax.Array, jax.Array]:
        """``[n_seeds]`` lambda1 and lambda2 of each seed in the program (NaN: no check)."""
        lambda1 = [_nan_if_none(g.lambda1) for g in self.seed_groups()]
        lambda2 = [_nan_if_none(g.lambda2) for g in self.seed_groups()]
        return jnp.asarray(lambda1, jnp.float32), jnp.asarray(lambda2, jnp.float32)

    def seed_methods(self) -> jax.Array:
        """``[n_seeds]`` int32: each seed's index into ``methods``."""
        return jnp.asarray([self.methods.index(g.method) for g in self.seed_groups()], jnp.int32)

    def init_all(self, mesh: jax.sharding.Mesh | None = None) -> TrainState:
        """Seed-stacked TrainState of the whole program; with ``mesh``, built sharded along its
        seed axis (each device allocates only its own seeds' buffers)."""
        init = _init_program(self, mesh)
        return init(self.seed_keys(), *self.seed_lambdas(), self.seed_methods())

    def init(self, key: jax.Array, lambda1=None, lambda2=None, method=0) -> TrainState:
        """A fresh TrainState for one seed (of the program's first method unless ``method``)."""
        cfg = self.cfg
        k_forward, k_reset, k_rnd, k_disc, k_env, k_run = jax.random.split(key, 6)
        capacity = self.derived.buffer_capacity
        obs_size, act_size = self.env.observation_size, self.env.action_size
        zero = jnp.zeros((), jnp.int32)
        return TrainState(
            forward=self.forward_sac.init(k_forward),
            reset=self.reset_sac.init(k_reset),
            rnd=self.rnd.init(k_rnd),
            disc=self.disc.init(k_disc),
            forward_buffer=buffer_lib.init(capacity, obs_size, act_size),
            reset_buffer=buffer_lib.init(capacity, obs_size, act_size),
            env=self.env.sample_initial_state(k_env),
            curriculum=Curriculum(
                phase=jnp.int32(RESET),
                phase_steps=zero,
                trial=zero,
                trial_start=zero,
                start_prob=jnp.float32(jnp.nan),
                lambda1=jnp.float32(_nan_if_none(cfg.curriculum.lambda1) if lambda1 is None else lambda1),
                lambda2=jnp.float32(_nan_if_none(cfg.curriculum.lambda2) if lambda2 is None else lambda2),
                method=jnp.int32(method),
            ),
            counters=Counters(
                env_steps=zero,
                trials=zero,
                successes=zero,
                manual_resets=zero,
                nonfinite_resets=zero,
                reset_steps=zero,
                task_reward=jnp.zeros((), jnp.float32),
            ),
            key=k_run,
        )

    def step(self, state: TrainState) -> tuple[TrainState, dict]:
        """One env step of the method's curriculum (Algorithm 1 for ``ours``) for one seed: a
        chunk of one step."""
        carry, metrics = self.chunk_step(self.chunk_carry(state))
        return self.chunk_state(carry), metrics

    def _step(self, state: TrainState, slots: RoleSlots | None) -> tuple[TrainState, dict, RoleSlots | None]:
        """:meth:`step`; with ``slots`` (:attr:`role_slots`), both roles' SAC states are read from and
        updated in them (``state.forward`` and ``.reset`` are their views, and the state returned has
        neither)."""
        keys = StepKeys.split(state.key)
        actions = self.choose_actions(state, keys)
        phase = self.decide_phase(state, actions)
        moved = self.step_env(state, phase)
        written = self.write_buffers(state, actions, phase, moved)
        trial, written = self.end_trial(state, phase, moved, written)
        env_state, curriculum, counters = self.apply_resets(state, keys, phase, moved, written, trial)
        learned, learner_metrics, slots = self.update_learners(
            state, keys, actions, phase, written, trial, slots
        )
        new_state = learned.replace(env=env_state, curriculum=curriculum, counters=counters, key=keys.carry)
        metrics = {**learner_metrics, **self.step_metrics(state, phase, moved, written, trial)}
        return new_state, metrics, slots

    @step_scope("choose_actions")
    def choose_actions(self, state: TrainState, keys: StepKeys) -> Actions:
        """Both policies' actions at s (Algorithm 1's a ~ pi_r and a ~ pi_f); uniform during the warm-up."""
        obs = state.env.obs
        warm = state.counters.env_steps < self.cfg.warmup_steps
        random_action = jax.random.uniform(keys.random_act, (self.env.action_size,), minval=-1.0, maxval=1.0)
        policy_forward = self.forward_sac.sample_action(state.forward.actor_params, obs, keys.forward_act)
        policy_reset = self.reset_sac.sample_action(state.reset.actor_params, obs, keys.reset_act)
        return Actions(
            forward=jnp.where(warm, random_action, policy_forward),
            reset=jnp.where(warm, random_action, policy_reset),
            warm=warm,
        )

    @step_scope("decide_phase")
    def decide_phase(self, state: TrainState, actions: Actions) -> Phase:
        """The rule's answer before acting: a reset phase may hand over (for ours, lambda1 <= C(s, a)
        <= lambda2 or T_reset steps), a running trial may abort (LNT)."""
        cfg, cur, methods = self.cfg, state.curriculum, self.methods
        obs = state.env.obs
        score_action = actions.forward if cfg.curriculum.score_with_forward_action else actions.reset
        disc_prob = self.disc.prob(state.disc, obs, score_action)
        in_reset = cur.phase == RESET
        limits = methods.limits(cur, cfg, self.derived.reset_steps)
        signals = Signals(
            disc_prob=disc_prob,
            reset_steps=cur.phase_steps,
            in_initial_region=self.env.in_initial_region(state.env),
            reset_q=(
                self.reset_sac.q_value(state.reset.critic_params, obs, actions.forward)
                if methods.uses_reset_q
                else jnp.float32(0.0)
            ),
        )
        trial_begins = in_reset & methods.pick(cur.method, lambda r: r.hand_over(signals, limits))
        abort = (
            ~in_reset & ~actions.warm & methods.pick(cur.method, lambda r: r.abort_forward(signals, limits))
        )
        forward_now = (~in_reset & ~abort) | trial_begins
        return Phase(
            in_reset=in_reset,
            trial_begins=trial_begins,
            abort=abort,
            forward_now=forward_now,
            action=jnp.where(forward_now, actions.forward, actions.reset),
            disc_prob=disc_prob,
            forward_steps_before=jnp.where(in_reset, 0, cur.phase_steps),
            reset_steps_before=jnp.where(in_reset, cur.phase_steps, 0),
            limits=limits,
        )

    @step_scope("step_env")
    def step_env(self, state: TrainState, phase: Phase) -> Moved:
        next_env = self.env.step(state.env, phase.action)
        finite = self.env.is_finite(next_env)
        return Moved(
            env=next_env,
            obs=jnp.where(finite, next_env.obs, state.env.obs),
            finite=finite,
            success=self.env.success(next_env) & finite,
            back_home=self.env.in_initial_region(next_env),
        )

    @step_scope("write_buffers")
    def write_buffers(self, state: TrainState, actions: Actions, phase: Phase, moved: Moved) -> Written:
        """Each phase writes its own buffer (nothing non-finite is stored): the forward one with the
        task reward 1(s' in G), the reset one with the method's reset reward (RND for ours)."""
        cur, obs = state.curriculum, state.env.obs
        wrote_forward = phase.forward_now & moved.finite
        wrote_reset = ~phase.forward_now & moved.finite
        novelty, rnd_state, raw_bonus = self.rnd.reward(state.rnd, moved.obs, wrote_reset)
        reset_reward = self.methods.pick(cur.method, lambda r: r.reset_reward(novelty, moved.back_home))
        task_reward = moved.success.astype(jnp.float32)
        # Algorithm 1's trials have no terminal: reaching the goal is not the end of the task.
        terminal = jnp.float32(0.0) if self.fixed_length_trials else task_reward
        forward_buffer = buffer_lib.add(
            state.forward_buffer,
            Transition(obs, actions.forward, task_reward, moved.obs, terminal),
            cur.trial,
            wrote_forward,
            phase.forward_steps_before,
        )
        reset_buffer = buffer_lib.add(
            state.reset_buffer,
            Transition(obs, actions.reset, reset_reward, moved.obs, jnp.float32(0.0)),
            cur.trial,
            wrote_reset,
        )
        return Written(
            forward_buffer=forward_buffer,
            reset_buffer=reset_buffer,
            rnd=rnd_state,
            reset_reward=reset_reward,
            rnd_bonus=raw_bonus,
            trial_start=jnp.where(phase.trial_begins, state.forward_buffer.ptr, cur.trial_start),
            wrote_forward=wrote_forward,
            wrote_reset=wrote_reset,
        )

    @step_scope("end_trial")
    def end_trial(
        self, state: TrainState, phase: Phase, moved: Moved, written: Written
    ) -> tuple[TrialEnd, Written]:
        """A trial ends after T_forward steps (Algorithm 1), or on an abort or blown-up physics. Its
        outcome c_T is whether its last state is in the goal; every transition of the trial is
        relabeled with it (the discriminator's self-supervised labels)."""
        steps = self.derived.forward_steps
        length = phase.forward_steps_before + written.wrote_forward.astype(jnp.int32)
        time_up = length >= steps
        ends_here = time_up if self.fixed_length_trials else time_up | moved.success
        ends = (phase.forward_now & (ends_here | ~moved.finite)) | phase.abort
        outcome = phase.forward_now & moved.success
        relabeled = buffer_lib.relabel(
            written.forward_buffer, written.trial_start, length, outcome, ends, steps
        )
        return TrialEnd(length=length, ends=ends, outcome=outcome), written.replace(forward_buffer=relabeled)

    @step_scope("apply_resets")
    def apply_resets(
        self, state: TrainState, keys: StepKeys, phase: Phase, moved: Moved, written: Written, trial: TrialEnd
    ) -> tuple[envs.EnvState, Curriculum, Counters]:
        """Manual resets where the method's rule calls for one (counted in MR; a non-finite state is
        reset too, counted apart), the next phase and the counters."""
        cur, cnt, method = state.curriculum, state.counters, state.curriculum.method
        forward_now = phase.forward_now
        reset_steps_after = phase.reset_steps_before + (~forward_now).astype(jnp.int32)
        after_trial = self.methods.pick(method, lambda r: r.manual_reset_after_trial(trial.outcome))
        after_reset_step = self.methods.pick(
            method,
            lambda r: r.manual_reset_after_reset_step(reset_steps_after, moved.back_home, phase.limits),
        )
        manual = (trial.ends & moved.finite & after_trial) | (written.wrote_reset & after_reset_step)
        fresh = self.methods.pick(method, lambda r: r.manual_reset_state(self.env, keys.manual_reset))
        env_state = select_tree(manual | ~moved.finite, fresh, moved.env)

        continue_forward = forward_now & ~trial.ends
        curriculum = cur.replace(
            phase=jnp.where(continue_forward, FORWARD, RESET).astype(jnp.int32),
            phase_steps=jnp.where(
                continue_forward, trial.length, jnp.where(forward_now | ~moved.finite, 0, reset_steps_after)
            ).astype(jnp.int32),
            trial=cur.trial + trial.ends.astype(jnp.int32),
            trial_start=written.trial_start,
            start_prob=_start_prob(cur, phase),
        )
        counters = Counters(
            env_steps=cnt.env_steps + 1,
            trials=cnt.trials + trial.ends.astype(jnp.int32),
            successes=cnt.successes + (trial.ends & trial.outcome).astype(jnp.int32),
            manual_resets=cnt.manual_resets + manual.astype(jnp.int32),
            nonfinite_resets=cnt.nonfinite_resets + (~moved.finite).astype(jnp.int32),
            reset_steps=cnt.reset_steps + (~forward_now).astype(jnp.int32),
            task_reward=cnt.task_reward + moved.success.astype(jnp.float32),
        )
        return env_state, curriculum, counters

    @step_scope("update_learners")
    def update_learners(
        self,
        state: TrainState,
        keys: StepKeys,
        actions: Actions,
        phase: Phase,
        written: Written,
        trial: TrialEnd,
        slots: RoleSlots | None = None,
    ) -> tuple[TrainState, dict, RoleSlots | None]:
        """One gradient step for the role that acted (Algorithm 1, lines 14-15 and 21-24): the
        forward SAC and the discriminator after a forward step, the reset SAC and RND after a
        reset step; nothing during the warm-up. With ``slots``, the acting role's SAC update is made
        in them and the state returned has no ``forward`` or ``reset``; without (the roles' sizes
        differ), both roles are updated and the one that acted is kept."""
        cfg, forward_now = self.cfg, phase.forward_now
        forward_buffer, reset_buffer = written.forward_buffer, written.reset_buffer
        learning = ~actions.warm
        update_forward = learning & forward_now & (forward_buffer.size >= cfg.batch_size)
        update_reset = learning & ~forward_now & (reset_buffer.size >= cfg.batch_size)

        forward_batch, labels = buffer_lib.sample(forward_buffer, keys.forward_batch, cfg.batch_size)
        reset_batch, _ = buffer_lib.sample(reset_buffer, keys.reset_batch, cfg.batch_size)
        disc_batch = self._disc_batch(keys, phase, trial, written, forward_batch, labels)
        new_disc, disc_metrics = self.disc.update(state.disc, *disc_batch)
        if slots is None:
            new_forward, forward_metrics = self.forward_sac.update(
                state.forward, forward_batch, keys.forward_update
            )
            new_reset, reset_metrics = self.reset_sac.update(
                state.reset, reset_batch, keys.reset_update, self._reset_hyper(state)
            )
            forward = select_tree(update_forward, new_forward, state.forward)
            reset = select_tree(update_reset, new_reset, state.reset)
        else:
            slots = slots.acting_as(forward_now)
            role_inputs = self._acting_role_inputs(state, keys, forward_now, forward_batch, reset_batch)
            # One SAC object (the forward role's; its methods take the state and hyperparameters as
            # arguments) updates whichever role acted.
            new, forward_metrics = self.forward_sac.update(slots.acting, *role_inputs)
            slots = slots.replace(acting=select_tree(update_forward | update_reset, new, slots.acting))
            forward = reset = None
            reset_metrics = forward_metrics
        new_rnd, rnd_metrics = self.rnd.update(written.rnd, reset_batch.next_obs)
        # Each seed is in its own phase, and one compiled step serves them all: every update is
        # computed, and select_tree keeps only those of the role that acted (the rest are discarded).
        learned = state.replace(
            forward=forward,
            reset=reset,
            rnd=select_tree(update_reset, new_rnd, written.rnd),
            disc=select_tree(update_forward, new_disc, state.disc),
            forward_buffer=forward_buffer,
            reset_buffer=reset_buffer,
        )
        metrics = {
            **_masked(forward_metrics, "forward", update_forward),
            **_masked(reset_metrics, "reset", update_reset),
            **_masked(rnd_metrics, "rnd", update_reset),
            **_masked(disc_metrics, "disc", update_forward),
        }
        return learned, metrics, slots

    def _disc_batch(
        self, keys: StepKeys, phase: Phase, trial: TrialEnd, written: Written, forward_batch, labels
    ):
        """C's batch (obs, action, label, weight): the forward batch with the labels it holds (the
        paper's), or its own draw from the labelled transitions where ``disc.window`` or
        ``disc.balance`` asks for one (``buffer_lib.sample_labelled``)."""
        d = self.cfg.disc
        if d.window == 0 and d.balance == "transition":
            weight = (labels != buffer_lib.UNLABELLED).astype(jnp.float32)
            return forward_batch.obs, forward_batch.action, jnp.maximum(labels, 0.0), weight
        buffer = written.forward_buffer
        # The running trial's transitions (from its first slot on) have no label yet.
        end = jnp.where(phase.forward_now & ~trial.ends, written.trial_start, buffer.ptr)
        batch, label, weight = buffer_lib.sample_labelled(
            buffer,
            jax.random.fold_in(keys.forward_batch, 1),  # the other keys' streams stay the paper run's
            self.cfg.batch_size,
            end,
            d.window,
            d.balance == "trial",
        )
        return batch.obs, batch.action, label, weight

    def _reset_hyper(self, state: TrainState) -> SACHyper:
        hyper = self.reset_sac.hyper()
        if self.mixed_reset_critics:
            plain = self.methods.pick(state.curriculum.method, lambda r: jnp.float32(r.plain_reset_critic))
            hyper = hyper.replace(entropy_backup=1.0 - plain)
        return hyper

    def _acting_role_inputs(self, state: TrainState, keys: StepKeys, forward_now, forward_batch, reset_batch):
        """The acting role's batch, update key and hyperparameters, per seed."""
        return (
            select_tree(forward_now, forward_batch, reset_batch),
            jnp.where(forward_now, keys.forward_update, keys.reset_update),
            select_tree(forward_now, self.forward_sac.hyper(), self._reset_hyper(state)),
        )

    @step_scope("step_metrics")
    def step_metrics(
        self, state: TrainState, phase: Phase, moved: Moved, written: Written, trial: TrialEnd
    ) -> dict:
        """The step's curriculum, reward and env metrics (NaN where they do not apply), and the
        curriculum's diagnostics: where new forward transitions lie (``forward_in_goal``), how far
        from the goal trials start (``start_distance``, in ``env.goal_distance``'s unit) and how C
        at a trial's start compares with its outcome (``trial_start_prob``, ``calibration_gap``)."""
        nan = jnp.float32(jnp.nan)
        forward_now, in_reset = phase.forward_now, phase.in_reset
        start_prob = _start_prob(state.curriculum, phase)
        outcome = trial.outcome.astype(jnp.float32)
        return {
            "curriculum/forward_in_goal": jnp.where(
                written.wrote_forward, moved.success.astype(jnp.float32), nan
            ),
            "curriculum/start_distance": jnp.where(
                phase.trial_begins, self.env.goal_distance(state.env).astype(jnp.float32), nan
            ),
            "curriculum/trial_start_prob": jnp.where(trial.ends, start_prob, nan),
            "curriculum/calibration_gap": jnp.where(trial.ends, start_prob - outcome, nan),
            "reset/rnd_bonus": jnp.where(~forward_now, written.rnd_bonus, nan),
            "reset/reward": jnp.where(~forward_now, written.reset_reward, nan),
            "curriculum/forward_fraction": forward_now.astype(jnp.float32),
            "curriculum/reset_fraction": (~forward_now).astype(jnp.float32),
            "curriculum/disc_prob": jnp.where(in_reset, phase.disc_prob, nan),
            "curriculum/trial_success": jnp.where(trial.ends, trial.outcome.astype(jnp.float32), nan),
            "curriculum/trial_aborted": jnp.where(trial.ends, phase.abort.astype(jnp.float32), nan),
            "curriculum/trial_length": jnp.where(trial.ends, trial.length.astype(jnp.float32), nan),
            "curriculum/reset_length": jnp.where(
                phase.trial_begins, phase.reset_steps_before.astype(jnp.float32), nan
            ),
            "curriculum/abort": jnp.where(in_reset, nan, phase.abort.astype(jnp.float32)),
            "train/reward": moved.success.astype(jnp.float32),
            **{f"env/{k}": v.astype(jnp.float32) for k, v in self.env.diagnostics(moved.env).items()},
        }

    def chunk(self, state: TrainState) -> tuple[TrainState, dict]:
        """``cfg.speed.chunk_steps`` steps of one seed; metrics (float32) stacked ``[chunk_steps]``."""
        names: list[str] = []

        def body(carry, _):
            carry, metrics = self.chunk_step(carry)
            names[:] = metrics
            # One row per step: the scan writes each output with its own kernel, one per metric.
            return carry, jnp.stack([metrics[k].astype(jnp.float32) for k in names])

        carry, rows = jax.lax.scan(
            body,
            self.chunk_carry(state),
            None,
            length=self.cfg.speed.chunk_steps,
            unroll=self.cfg.speed.scan_unroll,
        )
        return self.chunk_state(carry), {k: rows[:, i] for i, k in enumerate(names)}

    def chunk_carry(self, state: TrainState) -> tuple[TrainState, RoleSlots | None]:
        """What a chunk's loop carries: the state without its two SAC states and those in
        :class:`RoleSlots` (where the roles' sizes differ, the state)."""
        if not self.role_slots:
            return state, None
        slots = RoleSlots.of(state.forward, state.reset, state.curriculum.phase == FORWARD)
        return state.replace(forward=None, reset=None), slots

    def chunk_state(self, carry: tuple[TrainState, RoleSlots | None]) -> TrainState:
        """The state a chunk's loop carry holds (the inverse of :meth:`chunk_carry`)."""
        state, slots = carry
        return state if slots is None else state.replace(forward=slots.forward, reset=slots.reset)

    def chunk_step(self, carry: tuple[TrainState, RoleSlots | None]) -> tuple[tuple, dict]:
        """:meth:`step` on a chunk's loop carry."""
        state, metrics, slots = self._step(self.chunk_state(carry), carry[1])
        return (state, slots), metrics

    def evaluate(self, states: TrainState, keys: jax.Array, episodes: int | None = None) -> dict:
        """Every seed's AS and SR of its deterministic forward policy over ``episodes`` (default
        ``cfg.eval_episodes``) from uniform valid states (the paper's metrics, ``eval/``) and from the
        task's initial distribution (EARL's deployed evaluation, ``eval_deployed/``); the forward
        critic's Q at uniform valid states against what its policy earns from them (``eval/forward_q``,
        ``eval/forward_q_bias``); and C's calibration (:meth:`calibration`). ``states`` and ``keys``
        are the seeds' (batched), each value ``[seeds]``; a seed's values depend on its state and key
        alone. The env steps all seeds' episodes as one batch: a vmap over seeds around the rollouts'
        vmap over episodes would batch the traced MJX step twice, which doubles the trace."""
        episodes = episodes or self.cfg.eval_episodes
        env, sac, seeds = self.env, self.forward_sac, keys.shape[0]
        horizon, discount = env.max_episode_steps, sac.cfg.discount
        actor = states.forward.actor_params

        def draw(params, key):  # one seed's starts, the critic check's first actions, its keys
            key_valid, key_initial, key_critic = jax.random.split(key, 3)
            valid = jax.vmap(env.sample_valid_state)(jax.random.split(key_valid, episodes))
            initial = jax.vmap(env.sample_initial_state)(jax.random.split(key_initial, episodes))
            key_start, key_act, key_return = jax.random.split(key_critic, 3)
            checked = jax.vmap(env.sample_valid_state)(jax.random.split(key_start, episodes))
            action = sac.sample_action(params, checked.obs, key_act)
            step_keys = jax.random.split(key_return, soft_return_horizon(discount))
            return valid, initial, checked, action, step_keys, jax.random.fold_in(key_valid, 1)

        valid, initial, checked, action, step_keys, key_calibration = jax.vmap(draw)(actor, keys)
        both = jax.tree.map(lambda v, i: jnp.concatenate([v, i], axis=1), valid, initial)
        first = split_seeds(
            rollout_first_success(
                env,
                lambda obs: merge_seeds(jax.vmap(sac.deterministic_action)(actor, split_seeds(obs, seeds))),
                merge_seeds(both),
                horizon,
            ),
            seeds,
        )
        results = {
            prefix: jax.vmap(lambda f: episode_metrics(f, horizon))(part)
            for prefix, part in (("eval", first[:, :episodes]), ("eval_deployed", first[:, episodes:]))
        }

        won = first[:, :episodes] <= horizon
        return {
            **{f"{prefix}/{m}": v for prefix, values in results.items() for m, v in values.items()},
            **self._forward_critic_check(states, checked, action, step_keys),
            **jax.vmap(self.calibration)(states, valid, won, key_calibration),
        }

    def calibration(self, state: TrainState, starts: envs.EnvState, success: jax.Array, key) -> dict:
        """C against what the forward policy does, by distance from the goal (``env.goal_distance``;
        path cells for the mazes), over the evaluation's uniform valid starts: per bin, the share of
        those episodes that succeeded, and C(s, a) there with a ~ pi_r(.|s) (the paper's check) and
        with a ~ pi_f(.|s). Keys ``calibration/{success,c_reset,c_forward,starts}_d{b}``."""
        obs = starts.obs
        k_reset, k_forward = jax.random.split(key)
        c_reset = self.disc.prob(state.disc, obs, self._actions_at(state, obs, k_reset, forward=False))
        c_forward = self.disc.prob(state.disc, obs, self._actions_at(state, obs, k_forward, forward=True))
        binned = by_distance(
            jax.vmap(self.env.goal_distance)(starts),
            {"success": success, "c_reset": c_reset, "c_forward": c_forward},
            CALIBRATION_BINS,
        )
        return {f"calibration/{k}": v for k, v in binned.items()}

    def _forward_critic_check(self, states: TrainState, starts, action, step_keys) -> dict:
        """``eval/forward_q``: each seed's forward critic's mean Q(s, a) over ``starts`` and
        ``action`` (``[seeds, E]``, a ~ pi_f); ``eval/forward_q_bias``: that minus the Monte-Carlo soft
        return of the same (s, a) under the forward policy (:func:`rollout.soft_return`, stepped with
        ``step_keys`` ``[seeds, steps]``), all seeds' episodes one batch as in :meth:`evaluate`. A
        bias that grows while the policy's return falls is the critic overestimating where its data
        no longer reach."""
        sac, hyper, seeds = self.forward_sac, self.forward_sac.hyper(), step_keys.shape[0]
        actor = states.forward.actor_params

        def sample(obs, keys_now):  # keys_now: [seeds, key], each seed's for this step
            return merge_seeds(jax.vmap(sac.sample_with_logp)(actor, split_seeds(obs, seeds), keys_now))

        weight = hyper.alpha * hyper.entropy_backup
        steps = jnp.swapaxes(step_keys, 0, 1)
        mc = soft_return(
            self.env, sample, merge_seeds(starts), merge_seeds(action), steps, sac.cfg.discount, weight
        )
        q = jax.vmap(sac.q_value)(states.forward.critic_params, starts.obs, action)
        return {
            "eval/forward_q": jnp.mean(q, axis=1),
            "eval/forward_q_bias": jnp.mean(q - split_seeds(mc, seeds), axis=1),
        }

    def curriculum_grid(self, state: TrainState, probe: envs.EnvState, key: jax.Array) -> jax.Array:
        """C(s, a) over probe states ``[P]``, with a ~ pi_r(.|s) as the curriculum scores it."""
        forward = self.cfg.curriculum.score_with_forward_action
        return self.disc.prob(state.disc, probe.obs, self._actions_at(state, probe.obs, key, forward))

    def _actions_at(self, state: TrainState, obs: jax.Array, key: jax.Array, forward: bool) -> jax.Array:
        """``[N, action]``: a ~ pi_f(.|s) (``forward``) or a ~ pi_r(.|s) at each of ``obs`` ``[N, obs]``."""
        sac, role = (self.forward_sac, state.forward) if forward else (self.reset_sac, state.reset)
        keys = jax.random.split(key, obs.shape[0])
        return jax.vmap(sac.sample_action, (None, 0, 0))(role.actor_params, obs, keys)


def trainer_for(cfg: Config) -> Trainer:
    """The Trainer of ``cfg``, one per config in a process: the programs jitted over it are traced
    once, so a second run, resume or evaluation of one config in a process (a notebook, a script of
    runs, the tests) starts in seconds instead of tracing the physics and the learners again. Its
    ``cfg`` names the buffer capacity the buffers allocate (at most ``steps``), as a resumed run's
    pinned config does, so a run and its resume share one."""
    return _trainer_for(with_buffer_capacity(cfg, buffer_capacity(cfg)))


@functools.lru_cache(maxsize=4)
def _trainer_for(cfg: Config) -> Trainer:
    return Trainer(cfg)


@functools.lru_cache(maxsize=8)
def _init_program(trainer: Trainer, mesh: jax.sharding.Mesh | None):
    out_shardings = None if mesh is None else seed_sharding(mesh)
    return jax.jit(jax.vmap(trainer.init), out_shardings=out_shardings)
