"""Episodic evaluation of a policy: AS and SR, and the Monte-Carlo soft return a SAC critic is
checked against, as pure functions (the trainer's and the CLI's).

AS (average episode steps) is the mean number of steps to success, counting
the horizon for a failed episode; SR is the fraction of episodes that succeed.
An episode that starts inside the goal region succeeds in 0 steps.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
import jax.numpy as jnp

from envs import Env, EnvState


def rollout_first_success(
    env: Env,
    policy: Callable[[jax.Array], jax.Array],
    states: EnvState,
    horizon: int,
) -> jax.Array:
    """Step at which each of a batch of episodes first succeeds: ``[E]`` int32, ``horizon + 1`` if never.

    Stops as soon as every episode has succeeded, so a good policy evaluates fast.
    """
    never = horizon + 1
    first = jnp.where(jax.vmap(env.success)(states), 0, never).astype(jnp.int32)

    def cond(carry):
        t, _, first = carry
        return (t < horizon) & jnp.any(first == never)

    def body(carry):
        t, state, first = carry
        state = jax.vmap(env.step)(state, policy(state.obs))
        newly = jax.vmap(env.success)(state) & (first == never)
        return t + 1, state, jnp.where(newly, t + 1, first)

    return jax.lax.while_loop(cond, body, (jnp.int32(0), states, first))[2]


def evaluate_policy(
    env: Env,
    policy: Callable[[jax.Array], jax.Array],
    keys: dict[str, jax.Array],
    episodes: int,
    horizon: int,
) -> dict[str, dict[str, jax.Array]]:
    """AS, SR and AS over the successful episodes of ``policy`` from ``episodes`` initial states per
    entry of ``keys``, each named by its distribution (``valid``: uniform valid states,
    ``initial``: the task's initial ones) and drawn with its key. All of them run as one batch of
    episodes: one rollout to trace and compile, whatever the number of distributions."""
    samplers = {"valid": env.sample_valid_state, "initial": env.sample_initial_state}
    starts = [jax.vmap(samplers[name])(jax.random.split(key, episodes)) for name, key in keys.items()]
    first = rollout_first_success(env, policy, jax.tree.map(lambda *x: jnp.concatenate(x), *starts), horizon)
    return {
        name: episode_metrics(first[i * episodes : (i + 1) * episodes], horizon)
        for i, name in enumerate(keys)
    }


def episode_metrics(first: jax.Array, horizon: int) -> dict[str, jax.Array]:
    """AS, SR and AS over the successful episodes from :func:`rollout_first_success`'s ``[E]``."""
    won = first <= horizon
    return {
        "avg_steps": jnp.mean(jnp.minimum(first, horizon).astype(jnp.float32)),
        "success_rate": jnp.mean(won.astype(jnp.float32)),
        # The other reading of "average episode steps": over the successful episodes only (NaN if
        # none succeeded); Table II's rows fit one or the other (docs/paper.md).
        "success_steps": jnp.sum(jnp.where(won, first, 0)) / jnp.where(jnp.any(won), jnp.sum(won), jnp.nan),
    }


def by_distance(distance: jax.Array, values: dict[str, jax.Array], bins: int) -> dict[str, jax.Array]:
    """Each of ``values`` (``[N]``) averaged per distance bin: bin b holds b <= distance < b + 1,
    the last bin everything beyond; NaN where a bin is empty. Keys ``{name}_d{b}``."""
    index = jnp.clip(jnp.floor(distance).astype(jnp.int32), 0, bins - 1)
    count = jax.ops.segment_sum(jnp.ones_like(distance), index, bins)
    out = {}
    for name, value in values.items():
        total = jax.ops.segment_sum(value.astype(jnp.float32), index, bins)
        mean = jnp.where(count > 0, total / jnp.maximum(count, 1.0), jnp.nan)
        out.update({f"{name}_d{b}": mean[b] for b in range(bins)})
    out.update({f"starts_d{b}": count[b] for b in range(bins)})
    return out


def soft_return_horizon(discount: float, tolerance: float = 1e-3) -> int:
    """Steps after which ``discount ** steps <= tolerance``: a Monte-Carlo return cut off there misses
    at most ``tolerance`` times the largest value (688 steps at 0.99)."""
    return max(1, math.ceil(math.log(tolerance) / math.log(discount)))


def soft_return(
    env: Env,
    sample: Callable[[jax.Array, jax.Array], tuple[jax.Array, jax.Array]],
    states: EnvState,
    first_action: jax.Array,
    step_keys: jax.Array,
    discount: float,
    entropy_weight: jax.Array,
) -> jax.Array:
    """The Monte-Carlo value of taking ``first_action`` in each of a batch of states and following
    ``sample`` after, as a SAC critic's target defines it: sum over t >= 0 of discount^t r_{t+1},
    minus ``entropy_weight`` times the sum over t >= 1 of discount^t log pi(a_t | s_t), with the sparse
    reward r = 1(s in G) and no terminal (Algorithm 1's trials do not end at the goal). ``sample``
    maps (obs [E, d], one of ``step_keys``) to (actions, log-probabilities); ``[E]`` float32, cut off
    after ``len(step_keys)`` steps.

    A critic's Q at the same state and action minus this is its bias: positive where it
    overestimates what its own policy earns."""

    def body(carry, step_key):
        state, action, weight, value = carry
        state = jax.vmap(env.step)(state, action)
        reward = jax.vmap(env.success)(state).astype(jnp.float32)
        action, logp = sample(state.obs, step_key)
        value = value + weight * reward - weight * discount * entropy_weight * logp
        return (state, action, weight * discount, value), None

    start = (states, first_action, jnp.float32(1.0), jnp.zeros(first_action.shape[0], jnp.float32))
    return jax.lax.scan(body, start, step_keys)[0][3]


def trial_outcome(
    env: Env,
    sample: Callable[[jax.Array, jax.Array], jax.Array],
    states: EnvState,
    first_action: jax.Array,
    key: jax.Array,
    steps: int,
) -> jax.Array:
    """Whether a forward trial of ``steps`` steps that takes ``first_action`` in each of a batch of
    states and then follows ``sample`` (obs [E, d], key -> actions) ends in the goal: ``[E]`` bool,
    the label c_T that the success discriminator C(s, a) is trained to predict (Algorithm 1 judges
    a trial by its last state only)."""

    def body(carry, step_key):
        state, action = carry
        state = jax.vmap(env.step)(state, action)
        return (state, sample(state.obs, step_key)), None

    last, _ = jax.lax.scan(body, (states, first_action), jax.random.split(key, steps))[0]
    return jax.vmap(env.success)(last)
