"""Algorithm 1's forward phase: a trial lasts T_forward steps, pays 1(s' in G) on every step, has no
terminal, and its outcome (the label of all its transitions, and whether a manual reset follows) is
whether its last state is in the goal."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from stepping import T_FORWARD, make, run_steps, with_constant_disc

from arl_jax import config as config_lib
from arl_jax.algorithm.trainer import RESET, Trainer
from envs.maze2d import Maze2d


class Coasting(Maze2d):
    """maze2d_1way in which actions push nothing: the ball coasts, so a test chooses its path."""

    def _ctrl(self, data, action):
        return jnp.zeros_like(action)


@pytest.fixture(scope="module")
def coasting():
    trainer, step, state = make("ours", env=Coasting("1way"))
    return trainer, step, with_constant_disc(state, 0.0)  # C = 0.5: every reset phase hands over at once


def moving(trainer, state, distance, speed):
    """The ball ``distance`` m to the right of the goal's centre (into the free cell next to it), moving
    right at ``speed`` m/s (left if negative)."""
    goal = np.asarray(trainer.env.goal_xy)
    qpos = jnp.asarray([goal[0] + distance, goal[1]], jnp.float32)
    return state.replace(env=trainer.env.set_state(qpos, jnp.asarray([speed, 0.0], jnp.float32)))


def test_a_trial_in_the_goal_lasts_t_forward_steps_and_pays_every_one(coasting):
    trainer, step, state = coasting
    state, m = run_steps(step, moving(trainer, state, 0.0, 0.0), T_FORWARD)
    np.testing.assert_array_equal(m["train/reward"], 1.0)
    np.testing.assert_array_equal(m["curriculum/trial_length"][-1], T_FORWARD)
    assert np.isnan(m["curriculum/trial_length"][:-1]).all()  # reaching the goal ended nothing
    fb = state.forward_buffer
    np.testing.assert_array_equal(fb.reward[:T_FORWARD], 1.0)
    np.testing.assert_array_equal(fb.terminal[:T_FORWARD], 0.0)
    np.testing.assert_array_equal(fb.label[:T_FORWARD], 1.0)
    assert int(state.counters.successes) == 1 and int(state.counters.manual_resets) == 0
    assert int(state.curriculum.phase) == RESET  # the next reset phase starts at the goal


def test_leaving_the_goal_before_the_end_is_a_failed_trial(coasting):
    trainer, step, state = coasting
    # 0.32 m out at 5 m/s: in the goal for three steps, out of it (> 0.5 m) from the fourth on.
    state, m = run_steps(step, moving(trainer, state, 0.32, 5.0), T_FORWARD)
    np.testing.assert_array_equal(m["train/reward"], [1, 1, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(state.forward_buffer.label[:T_FORWARD], 0.0)
    assert m["curriculum/trial_success"][-1] == 0.0
    assert int(state.counters.manual_resets) == 1 and int(state.counters.successes) == 0


def test_arriving_at_the_last_step_is_a_successful_trial(coasting):
    trainer, step, state = coasting
    # 0.82 m out, coming back at 5 m/s: inside the goal only at the seventh (last) step.
    state, m = run_steps(step, moving(trainer, state, 0.82, -5.0), T_FORWARD)
    np.testing.assert_array_equal(m["train/reward"], [0, 0, 0, 0, 0, 0, 1])
    np.testing.assert_array_equal(state.forward_buffer.label[:T_FORWARD], 1.0)
    assert int(state.counters.manual_resets) == 0 and int(state.counters.successes) == 1


@pytest.mark.heavy  # the earlier reading, its own compile (about 20 s on two cores): after the default suite
def test_first_success_trials_end_at_the_goal_with_a_terminal():
    trainer, step, state = make("ours", "curriculum.trial_end=first_success")
    state = with_constant_disc(state, 0.0).replace(env=trainer.env.at_rest(trainer.env.goal_xy))
    state, m = run_steps(step, state, 1)
    assert m["curriculum/trial_success"][0] == 1.0 and m["curriculum/trial_length"][0] == 1
    assert int(state.counters.manual_resets) == 0 and int(state.counters.successes) == 1
    assert float(state.forward_buffer.label[0]) == 1.0 and float(state.forward_buffer.terminal[0]) == 1.0
    assert float(trainer.forward_sac.hyper().entropy_backup) == 0.0


def test_critics_keep_the_entropy_term_except_lnt_reset_and_first_success():
    def backups(*overrides):
        t = Trainer(config_lib.load("tiny", list(overrides)))
        return float(t.forward_sac.hyper().entropy_backup), float(t.reset_sac.hyper().entropy_backup)

    assert backups() == (1.0, 1.0)
    assert backups("method=lnt") == (1.0, 0.0)
    assert backups("curriculum.trial_end=first_success") == (0.0, 1.0)
    assert backups("forward.entropy_backup=false", "method=lnt", "reset.entropy_backup=true") == (0.0, 1.0)
    with pytest.raises(config_lib.ConfigError, match="trial_end must be one of horizon, first_success"):
        config_lib.load("tiny", ["curriculum.trial_end=never"])


def _run(method, *overrides, chunks=4):
    trainer = Trainer(config_lib.load("tiny", [f"method={method}", *overrides]))
    chunk = jax.jit(jax.vmap(trainer.chunk))
    state, history = trainer.init_all(), []
    for _ in range(chunks):
        state, metrics = chunk(state)
        history.append(jax.device_get(metrics))
    return trainer, state, {k: np.concatenate([h[k] for h in history], axis=1) for k in history[0]}


def test_lnt_aborts_once_its_plain_reset_critic_has_learned_that_home_is_far():
    # A short horizon (discount 0.8) and fast critics, so values settle within a few hundred steps:
    # away from home the reward is -1 per step, the plain value -1 / (1 - 0.8) = -5, below
    # q_min = -0.7 * sum_{t < 50} 0.8^t = -3.5. A soft critic's values carry +alpha * H per step
    # (about -2.8 here) and stay above it.
    overrides = ["reset.discount=0.8", "reset.tau=0.1", "reset.learning_rate=1e-3", "steps=800"]
    trainer, state, m = _run("lnt", *overrides, "buffer.capacity=800", chunks=8)
    q_min = trainer.methods.rules[0].abort_threshold(trainer.cfg, trainer.derived.reset_steps)
    assert q_min == pytest.approx(-3.5, abs=1e-3)
    aborted = m["curriculum/trial_aborted"][:, 300:]
    assert np.nansum(m["curriculum/abort"][:, 300:]) >= 10 and np.nanmean(aborted) > 0.2
    assert np.nanmean(m["reset/q"][:, 300:]) < q_min
    np.testing.assert_array_equal(state.counters.manual_resets < state.counters.trials, True)


def test_the_diagnostics_of_a_trial_that_starts_in_the_goal(coasting):
    trainer, step, state = coasting
    state, m = run_steps(step, moving(trainer, state, 0.0, 0.0), T_FORWARD)
    np.testing.assert_array_equal(m["curriculum/forward_in_goal"], 1.0)  # every new transition
    assert m["curriculum/start_distance"][0] == 0.0  # the goal cell itself
    assert np.isnan(m["curriculum/start_distance"][1:]).all()
    start_c = m["curriculum/disc_prob"][0]
    np.testing.assert_allclose(m["curriculum/trial_start_prob"][-1], start_c)
    np.testing.assert_allclose(m["curriculum/calibration_gap"][-1], start_c - 1.0)
    assert np.isnan(m["curriculum/calibration_gap"][:-1]).all()
