"""Evaluation: every seed's AS and SR (the paper's metrics) and the diagnostics read beside them
(the forward critic's bias, C's calibration, C over a probe grid), and the one place their programs
are jitted, for the training run (sharded along its seed mesh) and for ``evaluate``."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp

import envs
from arl_jax.algorithm import sharding
from arl_jax.algorithm.rollout import (
    by_distance,
    episode_metrics,
    rollout_first_success,
    soft_return,
    soft_return_horizon,
)
from arl_jax.algorithm.step import Algorithm, TrainState
from arl_jax.trees import merge_seeds, split_seeds

CALIBRATION_BINS = 8  # distance bins of the calibration diagnostic: 0-1, 1-2, ..., 7 and beyond


def evaluate(algorithm: Algorithm, states: TrainState, keys: jax.Array, episodes: int | None = None) -> dict:
    """Every seed's AS and SR of its deterministic forward policy over ``episodes`` (default
    ``cfg.eval_episodes``) from uniform valid states (the paper's metrics, ``eval/``) and from the
    task's initial distribution (EARL's deployed evaluation, ``eval_deployed/``); the forward
    critic's Q at uniform valid states against what its policy earns from them (``eval/forward_q``,
    ``eval/forward_q_bias``); and C's calibration (:func:`calibration`). ``states`` and ``keys``
    are the seeds' (batched), each value ``[seeds]``; a seed's values depend on its state and key
    alone. The env steps all seeds' episodes as one batch: a vmap over seeds around the rollouts'
    vmap over episodes would batch the traced MJX step twice, which doubles the trace."""
    episodes = episodes or algorithm.cfg.eval_episodes
    env, sac, seeds = algorithm.env, algorithm.forward_sac, keys.shape[0]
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
        **_forward_critic_check(algorithm, states, checked, action, step_keys),
        **jax.vmap(lambda *a: calibration(algorithm, *a))(states, valid, won, key_calibration),
    }


def calibration(
    algorithm: Algorithm, state: TrainState, starts: envs.EnvState, success: jax.Array, key
) -> dict:
    """C against what the forward policy does, by distance from the goal (``env.goal_distance``;
    path cells for the mazes), over the evaluation's uniform valid starts: per bin, the share of
    those episodes that succeeded, and C(s, a) there with a ~ pi_r(.|s) (the paper's check) and
    with a ~ pi_f(.|s). Keys ``calibration/{success,c_reset,c_forward,starts}_d{b}``."""
    obs = starts.obs
    k_reset, k_forward = jax.random.split(key)
    c_reset = algorithm.disc.prob(state.disc, obs, _actions_at(algorithm, state, obs, k_reset, forward=False))
    c_forward = algorithm.disc.prob(
        state.disc, obs, _actions_at(algorithm, state, obs, k_forward, forward=True)
    )
    binned = by_distance(
        jax.vmap(algorithm.env.goal_distance)(starts),
        {"success": success, "c_reset": c_reset, "c_forward": c_forward},
        CALIBRATION_BINS,
    )
    return {f"calibration/{k}": v for k, v in binned.items()}


def _forward_critic_check(algorithm: Algorithm, states: TrainState, starts, action, step_keys) -> dict:
    """``eval/forward_q``: each seed's forward critic's mean Q(s, a) over ``starts`` and
    ``action`` (``[seeds, E]``, a ~ pi_f); ``eval/forward_q_bias``: that minus the Monte-Carlo soft
    return of the same (s, a) under the forward policy (:func:`rollout.soft_return`, stepped with
    ``step_keys`` ``[seeds, steps]``), all seeds' episodes one batch as in :func:`evaluate`. A
    bias that grows while the policy's return falls is the critic overestimating where its data
    no longer reach."""
    sac, hyper, seeds = algorithm.forward_sac, algorithm.forward_sac.hyper(), step_keys.shape[0]
    actor = states.forward.actor_params

    def sample(obs, keys_now):  # keys_now: [seeds, key], each seed's for this step
        return merge_seeds(jax.vmap(sac.sample_with_logp)(actor, split_seeds(obs, seeds), keys_now))

    weight = hyper.alpha * hyper.entropy_backup
    steps = jnp.swapaxes(step_keys, 0, 1)
    mc = soft_return(
        algorithm.env, sample, merge_seeds(starts), merge_seeds(action), steps, sac.cfg.discount, weight
    )
    q = jax.vmap(sac.q_value)(states.forward.critic_params, starts.obs, action)
    return {
        "eval/forward_q": jnp.mean(q, axis=1),
        "eval/forward_q_bias": jnp.mean(q - split_seeds(mc, seeds), axis=1),
    }


def curriculum_grid(
    algorithm: Algorithm, state: TrainState, probe: envs.EnvState, key: jax.Array
) -> jax.Array:
    """C(s, a) over probe states ``[P]``, with a ~ pi_r(.|s) as the curriculum scores it."""
    forward = algorithm.cfg.curriculum.score_with_forward_action
    return algorithm.disc.prob(state.disc, probe.obs, _actions_at(algorithm, state, probe.obs, key, forward))


def _actions_at(
    algorithm: Algorithm, state: TrainState, obs: jax.Array, key: jax.Array, forward: bool
) -> jax.Array:
    """``[N, action]``: a ~ pi_f(.|s) (``forward``) or a ~ pi_r(.|s) at each of ``obs`` ``[N, obs]``."""
    sac, role = (algorithm.forward_sac, state.forward) if forward else (algorithm.reset_sac, state.reset)
    keys = jax.random.split(key, obs.shape[0])
    return jax.vmap(sac.sample_action, (None, 0, 0))(role.actor_params, obs, keys)


@dataclasses.dataclass(frozen=True)
class Programs:
    """The jitted evaluation programs over every seed."""

    evaluate: Callable  # (states, keys) -> AS and SR of every seed, and the diagnostics
    score_grid: Callable  # (states, probe states, keys) -> C(s, a) of every seed on the probe grid


@functools.lru_cache(maxsize=8)
def programs(
    algorithm: Algorithm, mesh: jax.sharding.Mesh | None = None, episodes: int | None = None
) -> Programs:
    """The evaluation programs of ``algorithm`` (one per config: ``trainer_for``), jitted once a
    process for each mesh and episode count. With ``mesh``, each device evaluates its own seeds."""
    grid = jax.vmap(lambda s, p, k: curriculum_grid(algorithm, s, p, k), (0, None, 0))

    def run(states, keys):
        return evaluate(algorithm, states, keys, episodes)

    if mesh is None:
        return Programs(jax.jit(run), jax.jit(grid))
    grid_specs = (sharding.SEEDS, sharding.REPLICATED, sharding.SEEDS)
    return Programs(
        jax.jit(sharding.per_device(run, mesh)),
        jax.jit(sharding.per_device(grid, mesh, in_specs=grid_specs)),
    )
