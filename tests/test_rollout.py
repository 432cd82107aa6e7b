"""The evaluation rollouts: AS/SR, and the Monte-Carlo soft return the forward critic is checked against."""

import jax
import jax.numpy as jnp
import numpy as np

import envs
from arl_jax.algorithm.rollout import rollout_first_success, soft_return, soft_return_horizon, trial_outcome


def _goal_and_far_states(env):
    """Two balls at rest: one on the goal, one in the cell farthest from it."""
    far = jax.vmap(env.sample_initial_state)(jax.random.split(jax.random.PRNGKey(0), 1))
    goal = jax.vmap(env.at_rest)(env.goal_xy[None])
    return jax.tree.map(lambda a, b: jnp.concatenate([a, b]), goal, far)


def test_first_success_is_zero_in_the_goal_and_past_the_horizon_when_never_reached():
    env = envs.make("maze2d_umaze")
    still = lambda obs: jnp.zeros((obs.shape[0], env.action_size))  # noqa: E731
    first = rollout_first_success(env, still, _goal_and_far_states(env), horizon=30)
    np.testing.assert_array_equal(np.asarray(first), [0, 31])


def test_soft_return_counts_each_discounted_reward_and_every_later_entropy_term():
    env = envs.make("maze2d_umaze")
    discount, weight, logp, horizon = 0.9, 0.4, -0.5, 60
    still = lambda obs, key: (jnp.zeros((obs.shape[0], env.action_size)), jnp.full(obs.shape[0], logp))  # noqa: E731
    states = _goal_and_far_states(env)
    value = soft_return(
        env,
        still,
        states,
        jnp.zeros((2, env.action_size)),
        jax.random.split(jax.random.PRNGKey(1), horizon),
        discount,
        weight,
    )
    t = np.arange(horizon)
    rewards = np.sum(discount**t)  # r_1 .. r_H, all 1 while the ball rests on the goal
    entropy = -weight * logp * np.sum(discount ** (t + 1))  # log pi(a_t | s_t) for t = 1 .. H
    np.testing.assert_allclose(np.asarray(value), [rewards + entropy, entropy], rtol=1e-5)


def test_soft_return_horizon_cuts_off_where_the_discount_has_fallen_to_the_tolerance():
    assert soft_return_horizon(0.99) == 688
    assert 0.99**688 <= 1e-3 < 0.99**687


def test_trial_outcome_judges_the_last_state_only():
    env = envs.make("maze2d_umaze")
    still = lambda obs, key: jnp.zeros((obs.shape[0], env.action_size))  # noqa: E731
    states = _goal_and_far_states(env)
    won = trial_outcome(env, still, states, jnp.zeros((2, env.action_size)), jax.random.PRNGKey(0), 20)
    np.testing.assert_array_equal(np.asarray(won), [True, False])
    # Pushed off the goal by its first action and never brought back: a trial that touched the goal
    # but ended outside it is a failure (c_T), though its first step was a success.
    away = jnp.asarray([[1.0, 0.0], [0.0, 0.0]])
    won = trial_outcome(env, still, states, away, jax.random.PRNGKey(0), 500)
    np.testing.assert_array_equal(np.asarray(won), [False, False])


def test_by_distance_averages_each_bin_and_leaves_empty_bins_nan():
    from arl_jax.algorithm.rollout import by_distance

    distance = jnp.asarray([0.2, 0.9, 1.5, 9.0, 3.99])
    out = by_distance(
        distance, {"success": jnp.asarray([1, 0, 1, 0, 1]), "c": jnp.asarray([0.1, 0.3, 0.5, 0.7, 0.9])}, 4
    )
    np.testing.assert_allclose([out[f"success_d{b}"] for b in range(4)], [0.5, 1.0, np.nan, 0.5])
    np.testing.assert_allclose([out[f"c_d{b}"] for b in range(4)], [0.2, 0.5, np.nan, 0.8], rtol=1e-6)
    np.testing.assert_allclose([out[f"starts_d{b}"] for b in range(4)], [2, 1, 0, 2])  # 9.0 in the last bin
