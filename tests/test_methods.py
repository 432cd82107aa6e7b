"""Each method's rule inside the real step (ours' band, hand-over and trial outcome; each baseline's
manual resets), on hand-built situations; and a sixth method added as one class."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest
from stepping import T_FORWARD, T_RESET, constant_output, fresh_state, make, run_steps, with_constant_disc

from arl_jax import config as config_lib
from arl_jax.algorithm import buffer as buffer_lib
from arl_jax.algorithm.curriculum import RULES, Rule
from arl_jax.algorithm.trainer import FORWARD, RESET


@dataclasses.dataclass(frozen=True)
class HalfReset(Rule):
    """A sixth method, whole in one class: reset phases of half T_reset, whatever C says."""

    reads_band: bool = False

    def hand_over(self, sig, lim):
        return sig.reset_steps >= lim.max_reset_steps // 2


@pytest.fixture(scope="module")
def program():
    """One compiled single-seed step for the methods below, ours included (a method sweep: each test
    starts a seed of its method), the sixth method registered as a user would."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setitem(RULES, "half_reset", HalfReset("half_reset", "toy: half-length reset phases"))
        trainer, step, _ = make("ours", "sweep_method=ours,r3l,reset_rl,oracle_rl,half_reset")
        yield trainer, step


def start(program, method):
    trainer, step = program
    return trainer, step, fresh_state(trainer, trainer.methods.index(method))


def test_out_of_band_resets_for_t_reset_then_fails_into_a_manual_reset(program):
    trainer, step, state = start(program, "ours")
    state = with_constant_disc(state, -30.0)  # C = 0 < lambda1: never a reason to stop resetting
    state, m = run_steps(step, state, 24)
    expected = [0] * T_RESET + [1] * T_FORWARD + [0] * T_RESET + [1] * T_FORWARD
    np.testing.assert_array_equal(m["curriculum/forward_fraction"], expected)
    np.testing.assert_array_equal(m["curriculum/trial_success"][[11, 23]], [0, 0])
    np.testing.assert_array_equal(m["curriculum/trial_length"][[11, 23]], [T_FORWARD, T_FORWARD])
    assert int(state.counters.manual_resets) == 2 and int(state.counters.trials) == 2
    assert int(state.counters.reset_steps) == 2 * T_RESET
    fb = state.forward_buffer
    np.testing.assert_array_equal(fb.label[: 2 * T_FORWARD], 0)
    np.testing.assert_array_equal(fb.trial[: 2 * T_FORWARD], [0] * T_FORWARD + [1] * T_FORWARD)
    assert int(fb.size) == 2 * T_FORWARD and int(state.reset_buffer.size) == 2 * T_RESET
    # The manual reset put the ball back in the task's initial cell, at rest.
    xy = np.asarray(state.env.obs[:2])
    assert np.abs(xy - np.asarray(trainer.env.initial_xy)).max() <= 0.1 + 1e-6
    assert int(state.curriculum.phase) == RESET and int(state.curriculum.phase_steps) == 0


def test_in_band_hands_over_at_once(program):
    trainer, step, state = start(program, "ours")
    state = with_constant_disc(state, 0.0)  # C = 0.5, inside [0.3, 0.7]
    state, m = run_steps(step, state, 3 * T_FORWARD + 2)
    assert m["curriculum/forward_fraction"].min() == 1.0
    assert int(state.counters.manual_resets) == 3 and int(state.counters.trials) == 3
    np.testing.assert_array_equal(m["curriculum/reset_length"][[0, T_FORWARD, 2 * T_FORWARD]], 0)
    assert int(state.curriculum.phase) == FORWARD and int(state.curriculum.phase_steps) == 2


def test_a_trial_that_ends_in_the_goal_needs_no_manual_reset(program):
    trainer, step, state = start(program, "ours")
    state = with_constant_disc(state, 0.0)
    state = state.replace(env=trainer.env.at_rest(trainer.env.goal_xy))
    state, m = run_steps(step, state, T_FORWARD)  # random pushes for 0.07 s move it < 0.1 m
    assert m["curriculum/trial_success"][-1] == 1.0 and m["curriculum/trial_length"][-1] == T_FORWARD
    assert int(state.counters.manual_resets) == 0 and int(state.counters.successes) == 1
    # The next reset phase starts where the forward phase ended: at the goal.
    assert int(state.curriculum.phase) == RESET
    assert float(jnp.linalg.norm(state.env.obs[:2] - trainer.env.goal_xy)) < 0.5


def test_unfinished_trial_stays_unlabelled(program):
    trainer, step, state = start(program, "ours")
    state = with_constant_disc(state, 0.0)
    state, _ = run_steps(step, state, T_FORWARD - 2)
    np.testing.assert_array_equal(state.forward_buffer.label[: T_FORWARD - 2], buffer_lib.UNLABELLED)


def test_reset_rl_counts_every_episode_success_included(program):
    trainer, step, state = start(program, "reset_rl")
    state = state.replace(env=trainer.env.at_rest(trainer.env.goal_xy))
    state, m = run_steps(step, state, 3 * T_FORWARD)
    assert m["curriculum/forward_fraction"].min() == 1.0  # no reset phase at all
    assert m["curriculum/trial_success"][T_FORWARD - 1] == 1.0  # a success ...
    assert int(state.counters.trials) == 3 and int(state.counters.manual_resets) == 3  # ... is counted too
    xy = np.asarray(state.env.obs[:2])
    assert np.abs(xy - np.asarray(trainer.env.initial_xy)).max() <= 0.1 + 1e-6


def test_oracle_rl_resets_to_uniform_valid_states(program):
    trainer, step, state = start(program, "oracle_rl")
    starts = []
    for _ in range(12):
        state, _ = run_steps(step, state, T_FORWARD)
        starts.append(np.asarray(state.env.obs[:2]))
    assert int(state.counters.manual_resets) == 12
    cells = {trainer.env.maze.xy_cell(p) for p in starts}
    assert len(cells) >= 4  # not the single initial cell
    assert all(bool(trainer.env.maze.in_free_cell(jnp.asarray(p))) for p in starts)


def test_r3l_resets_for_exactly_t_reset_steps_whatever_c_says(program):
    trainer, step, state = start(program, "r3l")
    state, m = run_steps(step, state, 2 * (T_RESET + T_FORWARD))
    expected = ([0] * T_RESET + [1] * T_FORWARD) * 2
    np.testing.assert_array_equal(m["curriculum/forward_fraction"], expected)
    assert int(state.counters.manual_resets) == 2  # both trials failed from the far start


@pytest.fixture(scope="module")
def lnt_program():
    """One compiled LNT step without a warm-up (so that its abort check acts); each test sets the reset
    critic's value. No batch fills within these tests' few steps, so nothing is updated."""
    return make("lnt", warmup=0)


def with_constant_reset_q(state, value):
    """Make both reset critics Q_reset(s, a) = ``value`` everywhere."""
    critic_params = constant_output(state.reset.critic_params, value)
    return state.replace(reset=state.reset.replace(critic_params=critic_params))


def test_lnt_aborts_early_without_a_manual_reset(lnt_program):
    # A reset value below q_min everywhere: every forward phase aborts before its second action.
    trainer, step, state = lnt_program
    state, m = run_steps(step, with_constant_reset_q(state, -1e9), 8)
    np.testing.assert_array_equal(m["curriculum/forward_fraction"], [1, 0] * 4)
    np.testing.assert_array_equal(m["curriculum/abort"][1::2], 1)
    assert int(state.counters.trials) == 4 and int(state.counters.manual_resets) == 0


def test_lnt_aborts_below_the_configured_q_min_or_the_derived_one():
    set_here = config_lib.load("tiny", ["method=lnt", "lnt.q_min=2.5"])
    assert RULES["lnt"].abort_threshold(set_here, T_RESET) == 2.5
    derived = config_lib.load("tiny", ["method=lnt"])
    never_back = sum(derived.reset.discount**t for t in range(T_RESET))
    assert RULES["lnt"].abort_threshold(derived, T_RESET) == pytest.approx(
        -(1 - derived.lnt.safety) * never_back
    )


def test_lnt_resets_manually_when_the_reset_policy_does_not_return(lnt_program):
    trainer, step, state = lnt_program
    # A forward phase that ended at the goal, far from the initial region; a reset value above q_min
    # everywhere, so that no trial aborts.
    state = with_constant_reset_q(state, 1e9).replace(env=trainer.env.at_rest(trainer.env.goal_xy))
    state, m = run_steps(step, state, T_RESET + 1)
    np.testing.assert_array_equal(m["curriculum/forward_fraction"], [0] * T_RESET + [1])
    np.testing.assert_array_equal(m["reset/reward"][:T_RESET], -1)  # not home: in region - 1
    assert int(state.counters.manual_resets) == 1
    assert int(state.curriculum.phase) != RESET  # back in the initial region: forward again


def test_a_sixth_method_is_one_class(program):
    trainer, step, state = start(program, "half_reset")
    state, m = run_steps(step, state, 2 * (T_RESET // 2 + T_FORWARD))
    expected = ([0] * (T_RESET // 2) + [1] * T_FORWARD) * 2
    np.testing.assert_array_equal(m["curriculum/forward_fraction"], expected)
    assert int(state.counters.manual_resets) == 2  # the inherited rule: a failed trial is reset
