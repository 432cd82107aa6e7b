"""Each learner learns what it is for, on small problems with known answers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from arl_jax.config import DiscriminatorConfig, RNDConfig, SACConfig
from arl_jax.learners.discriminator import Discriminator
from arl_jax.learners.rnd import RND, BonusMoments
from arl_jax.learners.sac import SAC, Transition


@pytest.mark.parametrize("moment_dtype", [jnp.float32, jnp.bfloat16])
def test_sac_learns_a_contextual_bandit(moment_dtype):
    # One-step task (terminal after every action): reward -(a - 0.6 s)^2, best action 0.6 s.
    sac = SAC(
        1, 1, SACConfig(hidden_sizes=(32, 32), learning_rate=3e-3, alpha=0.01), moment_dtype=moment_dtype
    )
    state = sac.init(jax.random.PRNGKey(0))
    first_moment, second_moment = state.actor_opt_state.mu, state.actor_opt_state.nu
    assert {x.dtype for x in jax.tree.leaves(first_moment)} == {jnp.dtype(moment_dtype)}
    assert {x.dtype for x in jax.tree.leaves(second_moment)} == {jnp.dtype(jnp.float32)}

    def batch(key):
        k_obs, k_act = jax.random.split(key)
        obs = jax.random.uniform(k_obs, (128, 1), minval=-1, maxval=1)
        action = jax.random.uniform(k_act, (128, 1), minval=-1, maxval=1)
        reward = -((action - 0.6 * obs) ** 2)[:, 0]
        return Transition(obs, action, reward, obs, jnp.ones(128))

    @jax.jit
    def train(state, key):
        def body(s, k):
            k_batch, k_update = jax.random.split(k)
            return sac.update(s, batch(k_batch), k_update)[0], None

        return jax.lax.scan(body, state, jax.random.split(key, 1500))[0]

    probe = jnp.linspace(-1, 1, 21)[:, None]
    error_before = jnp.mean(jnp.abs(sac.deterministic_action(state.actor_params, probe) - 0.6 * probe))
    state = train(state, jax.random.PRNGKey(1))
    error_after = jnp.mean(jnp.abs(sac.deterministic_action(state.actor_params, probe) - 0.6 * probe))
    assert error_after < 0.1 < error_before


def test_sac_bootstraps_value_through_time():
    # A chain: reward 1 only at the terminal; Q of a non-terminal step must approach gamma * 1.
    sac = SAC(1, 1, SACConfig(hidden_sizes=(32, 32), learning_rate=3e-3, alpha=0.0, tau=0.05))
    state = sac.init(jax.random.PRNGKey(0))
    obs = jnp.array([[0.0], [1.0]])
    batch = Transition(
        obs, jnp.zeros((2, 1)), jnp.array([0.0, 1.0]), jnp.array([[1.0], [1.0]]), jnp.array([0.0, 1.0])
    )
    # State 1 is terminal with reward 1; state 0 leads to state 1 with reward 0.
    train = jax.jit(
        lambda s, k: jax.lax.scan(
            lambda s, k: (sac.update(s, batch, k)[0], None), s, jax.random.split(k, 2000)
        )[0]
    )
    state = train(state, jax.random.PRNGKey(1))
    q = sac.q_value(state.critic_params, obs, jnp.zeros((2, 1)))
    np.testing.assert_allclose(q, [0.99, 1.0], atol=0.05)


def test_discriminator_separates_success_from_failure_and_ignores_unlabelled():
    disc = Discriminator(2, 1, DiscriminatorConfig(hidden_sizes=(32, 32), learning_rate=3e-3))
    state = disc.init(jax.random.PRNGKey(0))

    def batch(key):
        obs = jax.random.uniform(key, (256, 2), minval=-1, maxval=1)
        success = (obs[:, 0] > 0).astype(jnp.float32)
        labelled = (jnp.arange(256) % 2 == 0).astype(jnp.float32)
        # Unlabelled samples carry the opposite label: they must have no effect.
        label = jnp.where(labelled > 0, success, 1 - success)
        return obs, jnp.zeros((256, 1)), label, labelled

    @jax.jit
    def train(state, key):
        return jax.lax.scan(
            lambda s, k: (disc.update(s, *batch(k))[0], None), state, jax.random.split(key, 600)
        )[0]

    state = train(state, jax.random.PRNGKey(1))
    grid = jax.random.uniform(jax.random.PRNGKey(2), (1000, 2), minval=-1, maxval=1)
    prob = disc.prob(state, grid, jnp.zeros((1000, 1)))
    far = jnp.abs(grid[:, 0]) > 0.2
    accuracy = jnp.mean(((prob > 0.5) == (grid[:, 0] > 0))[far])
    assert accuracy > 0.95
    assert jnp.mean(prob[grid[:, 0] > 0.2]) > 0.8 and jnp.mean(prob[grid[:, 0] < -0.2]) < 0.2


def test_rnd_bonus_falls_on_visited_states_only():
    rnd = RND(2, RNDConfig(hidden_sizes=(64, 64), embedding_size=16, learning_rate=1e-3))
    state = rnd.init(jax.random.PRNGKey(0))
    visited = jax.random.uniform(jax.random.PRNGKey(1), (512, 2), minval=0.0, maxval=1.0)
    unvisited = jax.random.uniform(jax.random.PRNGKey(2), (512, 2), minval=4.0, maxval=5.0)
    before = float(jnp.mean(rnd.bonus(state, visited)))

    @jax.jit
    def train(state, key):
        def body(s, k):
            batch = jax.random.choice(k, visited, (128,))
            return rnd.update(s, batch)[0], None

        return jax.lax.scan(body, state, jax.random.split(key, 800))[0]

    state = train(state, jax.random.PRNGKey(3))
    after = float(jnp.mean(rnd.bonus(state, visited)))
    novel = float(jnp.mean(rnd.bonus(state, unvisited)))
    assert after < 0.2 * before
    assert novel > 5 * after


@pytest.mark.parametrize("scale", ["all_time", "recent"])
def test_rnd_reward_is_the_bonus_over_the_std_of_recorded_bonuses(scale):
    rnd = RND(2, RNDConfig(hidden_sizes=(16,), embedding_size=4, reward_scale=scale, std_window=50))
    state = rnd.init(jax.random.PRNGKey(0))
    obs = jax.random.normal(jax.random.PRNGKey(1), (200, 2)) * 3
    rewards, bonuses = [], []
    for o in obs:
        r, state, b = rnd.reward(state, o, jnp.bool_(True))
        rewards.append(float(r))
        bonuses.append(float(b))
    bonuses = np.asarray(bonuses)
    if scale == "all_time":
        np.testing.assert_allclose(rewards[-1], bonuses[-1] / np.std(bonuses), rtol=1e-3)
    else:  # exponentially weighted with decay 1 - 1/50: close to the std of the last ~100
        decay = 1 - 1 / 50
        weights = decay ** np.arange(len(bonuses))[::-1]
        mean = np.sum(weights * bonuses) / weights.sum()
        std = np.sqrt(np.sum(weights * (bonuses - mean) ** 2) / weights.sum())
        np.testing.assert_allclose(rewards[-1], bonuses[-1] / std, rtol=0.1)
        assert abs(rewards[-1] - bonuses[-1] / np.std(bonuses)) > 1e-3 * abs(rewards[-1])
    # A state not recorded (record=False) leaves the statistics alone.
    _, same, _ = rnd.reward(state, obs[0] * 100, jnp.bool_(False))
    np.testing.assert_allclose(same.bonus_stats.std(), state.bonus_stats.std())


def test_a_recent_std_keeps_the_reward_scale_as_the_bonus_decays():
    # Bonuses that shrink 10,000x as the predictor learns: divided by the all-time std the reward
    # shrinks with them; divided by the recent std it keeps its scale. The raw reward is the bonus.
    small = 1e-3 * (1 + jnp.sin(jnp.arange(20_000.0)))  # std about 7e-4
    bonuses = jnp.concatenate([jnp.linspace(10.0, 1.0, 500), small])

    def final_reward(window):
        moments = jax.lax.scan(lambda m, b: (m.add(b, window), None), BonusMoments.zeros(), bonuses)[0]
        return 1e-3 / float(moments.std())  # a typical late bonus

    assert 1.0 < final_reward(1000) < 2.0
    assert final_reward(None) < 0.01


def test_rnd_statistics_stay_finite_when_the_first_state_is_not_recorded():
    # A run whose first step is a forward step records nothing first (a 0/0 in a weighted update).
    rnd = RND(2, RNDConfig(hidden_sizes=(8,), embedding_size=4))
    state = rnd.init(jax.random.PRNGKey(0))
    _, state, _ = rnd.reward(state, jnp.ones(2), jnp.bool_(False))
    for o in jax.random.normal(jax.random.PRNGKey(1), (5, 2)):
        reward, state, _ = rnd.reward(state, o, jnp.bool_(True))
        assert np.isfinite(float(reward))
    assert np.isfinite(float(state.bonus_stats.std())) and np.isfinite(float(state.bonus_stats.mean))


def test_alpha_scaled_by_action_size_is_the_mazes_temperature_per_dimension():
    """scale_alpha_by_action_size: alpha x 2 / |A| in the update and in the target's bound; off, the
    paper's alpha for every action size."""
    paper = SAC(27, 9, SACConfig(alpha=0.4))
    scaled = SAC(27, 9, SACConfig(alpha=0.4, scale_alpha_by_action_size=True))
    maze = SAC(4, 2, SACConfig(alpha=0.4, scale_alpha_by_action_size=True))
    assert float(paper.hyper().alpha) == pytest.approx(0.4)
    assert float(scaled.hyper().alpha) == pytest.approx(0.4 * 2 / 9)
    assert float(maze.hyper().alpha) == pytest.approx(0.4)
    assert scaled.target_bound() == pytest.approx((1 + 0.4 * 2 * np.log(2.0)) / 0.01)
