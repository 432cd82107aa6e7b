"""Algorithm 1 for one seed: its state (:class:`TrainState`), its initialisation, and one env step
as a pure function (:meth:`Algorithm.step`), in the paper's order and with its names.

Speed layouts never enter here: the step reads and updates the two roles' SAC states through a
:class:`Roles` value, and the chunk runner (``algorithm/chunk.py``) passes its own layout of them.
Each part is a named scope (``scopes.step_scope``), so the compiled program says which part
launched each kernel (``benchmarks/kernels.py``).

Algorithm 1's lines, and where each is done (the README links here):

| line | what | where |
| --- | --- | --- |
| 1-4 | initialise pi_r, pi_f, D_r, D_f, f, f_hat, C | :meth:`Algorithm.init` |
| 7 | a ~ pi_r(s), and a ~ pi_f(s): one of the two acts | :meth:`Algorithm.choose_actions` |
| 8-10 | lambda1 <= C(s, a) <= lambda2: hand over | :meth:`Algorithm.decide_phase` (``Phase.hand_over``) |
| 11, 19 | the env step | :meth:`Algorithm.step_env` |
| 12 | the RND reward of s' | :meth:`Algorithm.write_buffers` (``RND.reward``) |
| 13, 20 | add the transition to D_r or D_f | :meth:`Algorithm.write_buffers` |
| 14-15 | sample B_r, update pi_r and f_hat | :meth:`Algorithm.update_learners` |
| 21-22 | sample B_f, update pi_f | :meth:`Algorithm.update_learners` |
| 23 | relabel the trial's c_1..T-1 with c_T | :meth:`Algorithm.end_trial` (``buffer.relabel``) |
| 24 | update C | :meth:`Algorithm.update_learners` (``Discriminator.update``) |
| 26-28 | s_T not in G: manual reset | :meth:`Algorithm.apply_resets`, ``Rule.manual_reset_after_trial`` |

The baselines' rules (``algorithm/curriculum.py``) change only where a phase hands over, where a
trial stops early (LNT's ``Phase.lnt_abort``), the reset reward and the manual resets.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

import envs
from arl_jax.algorithm import buffer as buffer_lib
from arl_jax.algorithm.curriculum import (
    FORWARD,
    RESET,
    Curriculum,
    Limits,
    Methods,
    Signals,
    program_groups,
)
from arl_jax.config import Config, concrete_dtype, derived
from arl_jax.learners.discriminator import Discriminator, DiscriminatorState
from arl_jax.learners.rnd import RND, RNDState
from arl_jax.learners.sac import SAC, SACHyper, SACState, Transition
from arl_jax.scopes import step_scope
from arl_jax.trees import select_tree

__all__ = ["FORWARD", "RESET", "Algorithm", "Counters", "Roles", "TrainState"]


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
class Roles:
    """Both roles' SAC states as the step reads and updates them, each in its own place. The chunk
    runner's role slots (``algorithm/chunk.py``) are the same interface in another layout."""

    forward: SACState
    reset: SACState

    def update(
        self, forward_now, keep_forward, keep_reset, forward_sac: SAC, reset_sac: SAC, forward_in, reset_in
    ) -> tuple[Roles, dict, dict]:
        """The SAC update of the role that acted (Algorithm 1, lines 15 and 22), kept where
        ``keep_forward`` / ``keep_reset``; ``*_in`` are each role's (batch, key, hyperparameters).
        Here both roles' updates are computed and each kept by its own mask. Returns the roles and
        each role's update metrics."""
        new_forward, forward_metrics = forward_sac.update(self.forward, *forward_in)
        new_reset, reset_metrics = reset_sac.update(self.reset, *reset_in)
        updated = Roles(
            select_tree(keep_forward, new_forward, self.forward),
            select_tree(keep_reset, new_reset, self.reset),
        )
        return updated, forward_metrics, reset_metrics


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
    hand_over: jax.Array  # () bool, line 9: the reset phase aborts and hands over to pi_f now
    lnt_abort: jax.Array  # () bool, LNT's early stop: the running trial ends before acting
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


def nan_if_none(value):
    return float("nan") if value is None else value


def _start_prob(cur: Curriculum, phase: Phase) -> jax.Array:
    """C(s, a) where the running (or just ended) trial began: this step's if it begins now."""
    return jnp.where(phase.hand_over, phase.disc_prob, cur.start_prob)


def _masked(metrics: dict, prefix: str, keep: jax.Array) -> dict:
    """Namespaced metrics, NaN where the update did not happen (the host takes nanmeans)."""
    return {f"{prefix}/{k}": jnp.where(keep, v, jnp.nan) for k, v in metrics.items()}


class Algorithm:
    """The static parts of one seed's training (env, learners, methods); pure methods over TrainState."""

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
                lambda1=jnp.float32(nan_if_none(cfg.curriculum.lambda1) if lambda1 is None else lambda1),
                lambda2=jnp.float32(nan_if_none(cfg.curriculum.lambda2) if lambda2 is None else lambda2),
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
        """One env step of the method's curriculum (Algorithm 1 for ``ours``) for one seed."""
        state, roles, metrics = self.step_roles(state, Roles(state.forward, state.reset))
        return state.replace(forward=roles.forward, reset=roles.reset), metrics

    def step_roles(self, state: TrainState, roles) -> tuple[TrainState, object, dict]:
        """:meth:`step` with both roles' SAC states read from and updated in ``roles`` (a
        :class:`Roles`, or the chunk runner's layout of them); ``state.forward`` and ``.reset`` are
        neither read nor written."""
        keys = StepKeys.split(state.key)
        actions = self.choose_actions(state, roles, keys)
        phase = self.decide_phase(state, roles, actions)
        moved = self.step_env(state, phase)
        written = self.write_buffers(state, actions, phase, moved)
        trial, written = self.end_trial(state, phase, moved, written)
        env_state, curriculum, counters = self.apply_resets(state, keys, phase, moved, written, trial)
        learned, roles, learner_metrics = self.update_learners(
            state, roles, keys, actions, phase, written, trial
        )
        new_state = learned.replace(env=env_state, curriculum=curriculum, counters=counters, key=keys.carry)
        metrics = {**learner_metrics, **self.step_metrics(state, phase, moved, written, trial)}
        return new_state, roles, metrics

    @step_scope("choose_actions")
    def choose_actions(self, state: TrainState, roles, keys: StepKeys) -> Actions:
        """Both policies' actions at s (Algorithm 1's a ~ pi_r and a ~ pi_f); uniform during the warm-up."""
        obs = state.env.obs
        warm = state.counters.env_steps < self.cfg.warmup_steps
        random_action = jax.random.uniform(keys.random_act, (self.env.action_size,), minval=-1.0, maxval=1.0)
        policy_forward = self.forward_sac.sample_action(roles.forward.actor_params, obs, keys.forward_act)
        policy_reset = self.reset_sac.sample_action(roles.reset.actor_params, obs, keys.reset_act)
        return Actions(
            forward=jnp.where(warm, random_action, policy_forward),
            reset=jnp.where(warm, random_action, policy_reset),
            warm=warm,
        )

    @step_scope("decide_phase")
    def decide_phase(self, state: TrainState, roles, actions: Actions) -> Phase:
        """The rule's answer before acting: a reset phase may hand over (line 9; for ours, lambda1 <=
        C(s, a) <= lambda2 or T_reset steps), a running trial may stop early (LNT)."""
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
                self.reset_sac.q_value(roles.reset.critic_params, obs, actions.forward)
                if methods.uses_reset_q
                else jnp.float32(0.0)
            ),
        )
        hand_over = in_reset & methods.pick(cur.method, lambda r: r.hand_over(signals, limits))
        lnt_abort = (
            ~in_reset & ~actions.warm & methods.pick(cur.method, lambda r: r.lnt_abort(signals, limits))
        )
        forward_now = (~in_reset & ~lnt_abort) | hand_over
        return Phase(
            in_reset=in_reset,
            hand_over=hand_over,
            lnt_abort=lnt_abort,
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
            trial_start=jnp.where(phase.hand_over, state.forward_buffer.ptr, cur.trial_start),
            wrote_forward=wrote_forward,
            wrote_reset=wrote_reset,
        )

    @step_scope("end_trial")
    def end_trial(
        self, state: TrainState, phase: Phase, moved: Moved, written: Written
    ) -> tuple[TrialEnd, Written]:
        """A trial ends after T_forward steps (Algorithm 1), or on LNT's abort or blown-up physics. Its
        outcome c_T is whether its last state is in the goal; every transition of the trial is
        relabeled with it (the discriminator's self-supervised labels)."""
        steps = self.derived.forward_steps
        length = phase.forward_steps_before + written.wrote_forward.astype(jnp.int32)
        time_up = length >= steps
        ends_here = time_up if self.fixed_length_trials else time_up | moved.success
        ends = (phase.forward_now & (ends_here | ~moved.finite)) | phase.lnt_abort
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
        roles,
        keys: StepKeys,
        actions: Actions,
        phase: Phase,
        written: Written,
        trial: TrialEnd,
    ) -> tuple[TrainState, object, dict]:
        """One gradient step for the role that acted (Algorithm 1, lines 14-15 and 21-24): the
        forward SAC and the discriminator after a forward step, the reset SAC and RND after a
        reset step; nothing during the warm-up."""
        cfg, forward_now = self.cfg, phase.forward_now
        forward_buffer, reset_buffer = written.forward_buffer, written.reset_buffer
        learning = ~actions.warm
        update_forward = learning & forward_now & (forward_buffer.size >= cfg.batch_size)
        update_reset = learning & ~forward_now & (reset_buffer.size >= cfg.batch_size)

        forward_batch, labels = buffer_lib.sample(forward_buffer, keys.forward_batch, cfg.batch_size)
        reset_batch, _ = buffer_lib.sample(reset_buffer, keys.reset_batch, cfg.batch_size)
        disc_batch = self._disc_batch(keys, phase, trial, written, forward_batch, labels)
        new_disc, disc_metrics = self.disc.update(state.disc, *disc_batch)
        roles, forward_metrics, reset_metrics = roles.update(
            forward_now,
            update_forward,
            update_reset,
            self.forward_sac,
            self.reset_sac,
            (forward_batch, keys.forward_update, self.forward_sac.hyper()),
            (reset_batch, keys.reset_update, self._reset_hyper(state)),
        )
        new_rnd, rnd_metrics = self.rnd.update(written.rnd, reset_batch.next_obs)
        # Each seed is in its own phase, and one compiled step serves them all: every update is
        # computed, and select_tree keeps only those of the role that acted (the rest are discarded).
        learned = state.replace(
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
        return learned, roles, metrics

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
                phase.hand_over, self.env.goal_distance(state.env).astype(jnp.float32), nan
            ),
            "curriculum/trial_start_prob": jnp.where(trial.ends, start_prob, nan),
            "curriculum/calibration_gap": jnp.where(trial.ends, start_prob - outcome, nan),
            "reset/rnd_bonus": jnp.where(~forward_now, written.rnd_bonus, nan),
            "reset/reward": jnp.where(~forward_now, written.reset_reward, nan),
            "curriculum/forward_fraction": forward_now.astype(jnp.float32),
            "curriculum/reset_fraction": (~forward_now).astype(jnp.float32),
            "curriculum/disc_prob": jnp.where(in_reset, phase.disc_prob, nan),
            "curriculum/trial_success": jnp.where(trial.ends, trial.outcome.astype(jnp.float32), nan),
            "curriculum/trial_aborted": jnp.where(trial.ends, phase.lnt_abort.astype(jnp.float32), nan),
            "curriculum/trial_length": jnp.where(trial.ends, trial.length.astype(jnp.float32), nan),
            "curriculum/reset_length": jnp.where(
                phase.hand_over, phase.reset_steps_before.astype(jnp.float32), nan
            ),
            "curriculum/abort": jnp.where(in_reset, nan, phase.lnt_abort.astype(jnp.float32)),
            "train/reward": moved.success.astype(jnp.float32),
            **{f"env/{k}": v.astype(jnp.float32) for k, v in self.env.diagnostics(moved.env).items()},
        }
