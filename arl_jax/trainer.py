"""TrainState, its init, the one training step, the scanned chunk and evaluation.

Everything a seed owns lives in one :class:`TrainState`. :meth:`Trainer.step`
is one env step of Algorithm 1 for one seed (phase logic, env step, buffer
writes, relabeling and every update) as a pure function; :meth:`Trainer.chunk`
scans it and is vmapped over seeds and jitted once.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

import envs
from arl_jax import buffer as buffer_lib
from arl_jax.config import Config, derived
from arl_jax.curriculum import Group, Methods, Signals, program_groups
from arl_jax.discriminator import Discriminator, DiscriminatorState
from arl_jax.evaluate import evaluate_policy
from arl_jax.rnd import RND, RNDState
from arl_jax.sac import SAC, SACState, Transition
from arl_jax.sharding import seed_sharding

RESET, FORWARD = 0, 1


@struct.dataclass
class Curriculum:
    phase: jax.Array  # () int32, RESET or FORWARD
    phase_steps: jax.Array  # () int32, steps taken in the current phase
    trial: jax.Array  # () int32, id of the current (or next) trial
    trial_start: jax.Array  # () int32, forward-buffer slot of the current trial's first step
    lambda1: jax.Array  # () float32, per seed so one program can sweep ranges; NaN: no check
    lambda2: jax.Array  # () float32
    method: jax.Array  # () int32, the seed's index into Trainer.methods (one program, several methods)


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


def _nan_if_none(value):
    return float("nan") if value is None else value


def _select(pred: jax.Array, new, old):
    """``new`` where ``pred`` else ``old``, leaf by leaf (a scalar predicate)."""
    return jax.tree.map(lambda a, b: jnp.where(pred, a, b), new, old)


def _masked(metrics: dict, prefix: str, keep: jax.Array) -> dict:
    """Namespaced metrics, NaN where the update did not happen (the host takes nanmeans)."""
    return {f"{prefix}/{k}": jnp.where(keep, v, jnp.nan) for k, v in metrics.items()}


class Trainer:
    """The static parts of a run (env, learners, rule, sizes); pure methods over TrainState."""

    def __init__(self, cfg: Config, env: envs.Env | None = None):
        self.cfg = cfg
        self.env = env if env is not None else envs.make(cfg.env)
        self.groups = program_groups(cfg)
        self.methods = Methods.of(self.groups)
        self.derived = derived(cfg, self.env.max_episode_steps)
        obs_size, act_size = self.env.observation_size, self.env.action_size
        dtype = jnp.dtype(cfg.compute_dtype)
        # Algorithm 1's trials never end in a terminal, so the forward critic is standard SAC's;
        # the first-success trial's terminal at the goal would make avoiding it pay alpha * H per step.
        self.fixed_length_trials = cfg.curriculum.trial_end == "horizon"
        self.forward_sac = SAC(
            obs_size, act_size, cfg.forward, dtype, entropy_backup=self.fixed_length_trials
        )
        plain = self.methods.rules[0].plain_reset_critic
        self.reset_sac = SAC(obs_size, act_size, cfg.reset, dtype, entropy_backup=not plain)
        # Where the program's methods disagree (LNT beside others), each seed's reset critic keeps or
        # drops the entropy term by its own method.
        self.mixed_reset_critics = cfg.reset.entropy_backup is None and self.methods.mixes(
            lambda r: r.plain_reset_critic
        )
        self.rnd = RND(obs_size, cfg.rnd, dtype)
        self.disc = Discriminator(obs_size, act_size, cfg.disc, dtype)
        # Both roles' learners have the same shapes and Adam settings, so one update serves both.
        self.stack_roles = cfg.stack_roles and (
            cfg.forward.hidden_sizes,
            cfg.forward.adam_b1,
            cfg.forward.adam_b2,
        ) == (cfg.reset.hidden_sizes, cfg.reset.adam_b1, cfg.reset.adam_b2)

    @property
    def n_seeds(self) -> int:
        """Seeds in the program: ``cfg.seeds`` for each group (method and range)."""
        return self.cfg.seeds * len(self.groups)

    def buffer_bytes(self) -> int:
        """Host or device bytes the buffers of all seeds need."""
        per = buffer_lib.nbytes(self.derived.buffer_capacity, self.env.observation_size, self.env.action_size)
        return 2 * self.n_seeds * per

    def seed_keys(self) -> jax.Array:
        """``[n_seeds, 2]``: seed i's key depends on the base seed and i only (not on the seed
        count), and seed i of every range gets the same key, so ranges are compared paired."""
        base = jax.random.PRNGKey(self.cfg.seed)
        index = jnp.tile(jnp.arange(self.cfg.seeds), len(self.groups))
        return jax.vmap(lambda i: jax.random.fold_in(base, i))(index)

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
        out_shardings = None if mesh is None else seed_sharding(mesh)
        init = jax.jit(jax.vmap(self.init), out_shardings=out_shardings)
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
                lambda1=jnp.float32(_nan_if_none(cfg.curriculum.lambda1) if lambda1 is None else lambda1),
                lambda2=jnp.float32(_nan_if_none(cfg.curriculum.lambda2) if lambda2 is None else lambda2),
                method=jnp.int32(method),
            ),
            counters=Counters(zero, zero, zero, zero, zero, zero, jnp.zeros((), jnp.float32)),
            key=k_run,
        )

    def step(self, state: TrainState) -> tuple[TrainState, dict]:
        """One env step of the method's curriculum (Algorithm 1 for ``ours``) for one seed."""
        cfg, env, der, methods = self.cfg, self.env, self.derived, self.methods
        cur, cnt = state.curriculum, state.counters
        method = cur.method
        (
            key,
            k_forward_act,
            k_reset_act,
            k_random_act,
            k_forward_batch,
            k_reset_batch,
            k_forward_update,
            k_reset_update,
            k_manual_reset,
        ) = jax.random.split(state.key, 9)
        obs = state.env.obs

        # Actions of both policies; uniform random ones during the warm-up.
        warm = cnt.env_steps < cfg.warmup_steps
        random_action = jax.random.uniform(k_random_act, (env.action_size,), minval=-1.0, maxval=1.0)
        policy_forward = self.forward_sac.sample_action(state.forward.actor_params, obs, k_forward_act)
        policy_reset = self.reset_sac.sample_action(state.reset.actor_params, obs, k_reset_act)
        forward_action = jnp.where(warm, random_action, policy_forward)
        reset_action = jnp.where(warm, random_action, policy_reset)

        # Phase logic: the reset phase may hand over, and a forward phase abort, before acting.
        score_action = forward_action if cfg.curriculum.score_with_forward_action else reset_action
        disc_prob = self.disc.prob(state.disc, obs, score_action)
        in_reset = cur.phase == RESET
        max_reset_steps, q_min = methods.limits(method, cfg, der.reset_steps)
        signals = Signals(
            disc_prob=disc_prob,
            lambda1=cur.lambda1,
            lambda2=cur.lambda2,
            reset_steps=cur.phase_steps,
            in_initial_region=env.in_initial_region(state.env),
            reset_q=(
                self.reset_sac.q_value(state.reset.critic_params, obs, forward_action)
                if methods.uses_reset_q
                else jnp.float32(0.0)
            ),
            q_min=q_min,
            max_reset_steps=max_reset_steps,
        )
        trial_begins = in_reset & methods.pick(method, lambda r: r.hand_over(signals))
        abort = ~in_reset & ~warm & methods.pick(method, lambda r: r.abort_forward(signals))
        forward_now = (~in_reset & ~abort) | trial_begins
        forward_steps_before = jnp.where(in_reset, 0, cur.phase_steps)
        reset_steps_before = jnp.where(in_reset, cur.phase_steps, 0)
        action = jnp.where(forward_now, forward_action, reset_action)

        next_env = env.step(state.env, action)
        finite = env.is_finite(next_env)
        success = env.success(next_env) & finite  # s' in G: the task reward of this step
        next_obs = jnp.where(finite, next_env.obs, obs)
        wrote_forward = forward_now & finite
        wrote_reset = ~forward_now & finite

        # Buffers: each phase writes its own; nothing non-finite is stored.
        rnd_state = state.rnd
        novelty, rnd_state, raw_bonus = self.rnd.reward(rnd_state, next_obs, wrote_reset)
        back_home = env.in_initial_region(next_env)
        intrinsic = methods.pick(method, lambda r: r.reset_reward(novelty, back_home))
        trial_start = jnp.where(trial_begins, state.forward_buffer.ptr, cur.trial_start)
        task_reward = success.astype(jnp.float32)
        # Algorithm 1's trials have no terminal: reaching the goal is not the end of the task.
        terminal = jnp.float32(0.0) if self.fixed_length_trials else task_reward
        forward_buffer = buffer_lib.add(
            state.forward_buffer,
            Transition(obs, forward_action, task_reward, next_obs, terminal),
            cur.trial,
            wrote_forward,
        )
        reset_buffer = buffer_lib.add(
            state.reset_buffer,
            Transition(obs, reset_action, intrinsic, next_obs, jnp.float32(0.0)),
            cur.trial,
            wrote_reset,
        )

        # Trial end: after T_forward steps (Algorithm 1), or on an abort or blown-up physics. Its
        # outcome c_T is whether its last state is in the goal; every transition of the trial is
        # relabeled with it (the discriminator's self-supervised labels).
        trial_length = forward_steps_before + wrote_forward.astype(jnp.int32)
        time_up = trial_length >= der.forward_steps
        ends_here = time_up if self.fixed_length_trials else time_up | success
        trial_ends = (forward_now & (ends_here | ~finite)) | abort
        outcome = forward_now & success
        forward_buffer = buffer_lib.relabel(
            forward_buffer, trial_start, trial_length, outcome, trial_ends, der.forward_steps
        )

        # Manual resets (counted in MR); a non-finite state is reset too, but counted apart.
        reset_steps_after = reset_steps_before + (~forward_now).astype(jnp.int32)
        after_trial = methods.pick(method, lambda r: r.manual_reset_after_trial(outcome))
        after_reset_step = methods.pick(
            method, lambda r: r.manual_reset_after_reset_step(reset_steps_after, back_home, max_reset_steps)
        )
        manual = (trial_ends & finite & after_trial) | (wrote_reset & after_reset_step)
        must_reset = manual | ~finite
        fresh = methods.pick(method, lambda r: r.manual_reset_state(env, k_manual_reset))
        env_state = _select(must_reset, fresh, next_env)

        continue_forward = forward_now & ~trial_ends
        curriculum = cur.replace(
            phase=jnp.where(continue_forward, FORWARD, RESET).astype(jnp.int32),
            phase_steps=jnp.where(
                continue_forward, trial_length, jnp.where(forward_now | ~finite, 0, reset_steps_after)
            ).astype(jnp.int32),
            trial=cur.trial + trial_ends.astype(jnp.int32),
            trial_start=trial_start,
        )
        counters = Counters(
            env_steps=cnt.env_steps + 1,
            trials=cnt.trials + trial_ends.astype(jnp.int32),
            successes=cnt.successes + (trial_ends & outcome).astype(jnp.int32),
            manual_resets=cnt.manual_resets + manual.astype(jnp.int32),
            nonfinite_resets=cnt.nonfinite_resets + (~finite).astype(jnp.int32),
            reset_steps=cnt.reset_steps + (~forward_now).astype(jnp.int32),
            task_reward=cnt.task_reward + task_reward,
        )

        # Updates: one gradient step for the role that acted (Algorithm 1, lines 14-15 and 21-24).
        learning = ~warm
        update_forward = learning & forward_now & (forward_buffer.size >= cfg.batch_size)
        update_reset = learning & ~forward_now & (reset_buffer.size >= cfg.batch_size)

        forward_batch, labels = buffer_lib.sample(forward_buffer, k_forward_batch, cfg.batch_size)
        reset_batch, _ = buffer_lib.sample(reset_buffer, k_reset_batch, cfg.batch_size)
        new_disc, disc_metrics = self.disc.update(
            state.disc,
            forward_batch.obs,
            forward_batch.action,
            jnp.maximum(labels, 0.0),
            (labels != buffer_lib.UNLABELLED).astype(jnp.float32),
        )
        reset_hyper = self.reset_sac.hyper()
        if self.mixed_reset_critics:
            plain = methods.pick(method, lambda r: jnp.float32(r.plain_reset_critic))
            reset_hyper = reset_hyper.replace(entropy_backup=1.0 - plain)
        if self.stack_roles:
            # One SAC update, of the role that acted (picked per seed), instead of both.
            role = _select(forward_now, state.forward, state.reset)
            new_role, role_metrics = self.forward_sac.update(
                role,
                _select(forward_now, forward_batch, reset_batch),
                jnp.where(forward_now, k_forward_update, k_reset_update),
                _select(forward_now, self.forward_sac.hyper(), reset_hyper),
            )
            new_forward, forward_metrics = new_role, role_metrics
            new_reset, reset_metrics = new_role, role_metrics
        else:
            new_forward, forward_metrics = self.forward_sac.update(
                state.forward, forward_batch, k_forward_update
            )
            new_reset, reset_metrics = self.reset_sac.update(
                state.reset, reset_batch, k_reset_update, reset_hyper
            )
        new_rnd, rnd_metrics = self.rnd.update(rnd_state, reset_batch.next_obs)

        new_state = TrainState(
            forward=_select(update_forward, new_forward, state.forward),
            reset=_select(update_reset, new_reset, state.reset),
            rnd=_select(update_reset, new_rnd, rnd_state),
            disc=_select(update_forward, new_disc, state.disc),
            forward_buffer=forward_buffer,
            reset_buffer=reset_buffer,
            env=env_state,
            curriculum=curriculum,
            counters=counters,
            key=key,
        )
        nan = jnp.float32(jnp.nan)
        metrics = {
            **_masked(forward_metrics, "forward", update_forward),
            **_masked(reset_metrics, "reset", update_reset),
            **_masked(rnd_metrics, "rnd", update_reset),
            **_masked(disc_metrics, "disc", update_forward),
            "reset/rnd_bonus": jnp.where(~forward_now, raw_bonus, nan),
            "reset/reward": jnp.where(~forward_now, intrinsic, nan),
            "curriculum/forward_fraction": forward_now.astype(jnp.float32),
            "curriculum/reset_fraction": (~forward_now).astype(jnp.float32),
            "curriculum/disc_prob": jnp.where(in_reset, disc_prob, nan),
            "curriculum/trial_success": jnp.where(trial_ends, outcome.astype(jnp.float32), nan),
            "curriculum/trial_aborted": jnp.where(trial_ends, abort.astype(jnp.float32), nan),
            "curriculum/trial_length": jnp.where(trial_ends, trial_length.astype(jnp.float32), nan),
            "curriculum/reset_length": jnp.where(trial_begins, reset_steps_before.astype(jnp.float32), nan),
            "curriculum/abort": jnp.where(in_reset, nan, abort.astype(jnp.float32)),
            "train/reward": task_reward,
            **{f"env/{k}": v.astype(jnp.float32) for k, v in env.diagnostics(next_env).items()},
        }
        return new_state, metrics

    def chunk(self, state: TrainState) -> tuple[TrainState, dict]:
        """``cfg.chunk_steps`` steps of one seed; metrics stacked ``[chunk_steps]``."""
        return jax.lax.scan(lambda s, _: self.step(s), state, None, length=self.cfg.chunk_steps)

    def evaluate(self, state: TrainState, key: jax.Array) -> dict:
        """AS and SR of one seed's deterministic forward policy from uniform valid states (the
        paper's metrics) and from the task's initial distribution (EARL's deployed evaluation)."""
        params = state.forward.actor_params
        key_valid, key_initial = jax.random.split(key)
        out = {}
        for name, initial, k in (("eval", "valid", key_valid), ("eval_deployed", "initial", key_initial)):
            result = evaluate_policy(
                self.env,
                lambda obs: self.forward_sac.deterministic_action(params, obs),
                k,
                self.cfg.eval_episodes,
                self.env.max_episode_steps,
                initial=initial,
            )
            out.update({f"{name}/{m}": v for m, v in result.items()})
        return out

    def curriculum_grid(self, state: TrainState, probe: envs.EnvState, key: jax.Array) -> jax.Array:
        """C(s, a) over probe states ``[P]``, with a ~ pi_r(.|s) as the curriculum scores it."""
        obs = probe.obs
        keys = jax.random.split(key, obs.shape[0])
        if self.cfg.curriculum.score_with_forward_action:
            actions = jax.vmap(self.forward_sac.sample_action, (None, 0, 0))(
                state.forward.actor_params, obs, keys
            )
        else:
            actions = jax.vmap(self.reset_sac.sample_action, (None, 0, 0))(
                state.reset.actor_params, obs, keys
            )
        return self.disc.prob(state.disc, obs, actions)
