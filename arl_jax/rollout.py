"""Episodic evaluation of a policy: AS and SR, as pure functions (the trainer's and the CLI's).

AS (average episode steps) is the mean number of steps to success, counting
the horizon for a failed episode; SR is the fraction of episodes that succeed.
An episode that starts inside the goal region succeeds in 0 steps.
"""

from __future__ import annotations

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
    """AS and SR of ``policy`` from ``episodes`` initial states per entry of ``keys``, each named by
    its distribution (``valid``: uniform valid states, ``initial``: the task's initial ones) and
    drawn with its key. All of them run as one batch of episodes: one rollout to trace and
    compile, whatever the number of distributions."""
    samplers = {"valid": env.sample_valid_state, "initial": env.sample_initial_state}
    starts = [jax.vmap(samplers[name])(jax.random.split(key, episodes)) for name, key in keys.items()]
    first = rollout_first_success(env, policy, jax.tree.map(lambda *x: jnp.concatenate(x), *starts), horizon)
    out = {}
    for i, name in enumerate(keys):
        mine = first[i * episodes : (i + 1) * episodes]
        out[name] = {
            "avg_steps": jnp.mean(jnp.minimum(mine, horizon).astype(jnp.float32)),
            "success_rate": jnp.mean((mine <= horizon).astype(jnp.float32)),
        }
    return out
