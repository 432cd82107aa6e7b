"""What the success discriminator trains on (``disc.window``, ``disc.balance``) and the forward
critic's target guard (``forward.clip_target``); the stall diagnostics are in test_trials.py."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from arl_jax import config as config_lib
from arl_jax.algorithm import buffer as buffer_lib
from arl_jax.algorithm.trainer import Trainer
from arl_jax.learners.sac import SAC, Transition


def write_trials(trials, capacity=64, window=8):
    """A forward buffer holding hand-built trials, each a list of rewards (1: that step ends in the
    goal) and whether it has ended; a transition's obs is its running index."""
    buf = buffer_lib.init(capacity=capacity, obs_size=2, action_size=1)
    add = jax.jit(buffer_lib.add)
    relabel = jax.jit(buffer_lib.relabel, static_argnums=5)
    index = 0
    for trial_id, (rewards, ended) in enumerate(trials):
        start = buf.ptr
        for t, reward in enumerate(rewards):
            v = jnp.float32(index)
            tr = Transition(jnp.full(2, v), jnp.zeros(1), jnp.float32(reward), jnp.full(2, v), jnp.float32(0))
            buf = add(buf, tr, jnp.int32(trial_id), jnp.bool_(True), jnp.int32(t))
            index += 1
        if ended:
            success = jnp.bool_(rewards[-1] > 0)
            buf = relabel(buf, start, jnp.int32(len(rewards)), success, jnp.bool_(True), window)
    return buf


def drawn(buf, end, window, by_trial, n=4000):
    batch, label, weight = buffer_lib.sample_labelled(buf, jax.random.PRNGKey(0), n, end, window, by_trial)
    return np.asarray(batch.obs[:, 0]).astype(int), np.asarray(label), np.asarray(weight)


def test_relabel_records_the_steps_that_decided_each_trial():
    buf = write_trials([([0, 0, 1, 1, 1], True), ([0, 0, 0, 0, 0], True), ([1, 0, 0, 1, 0], True)])
    np.testing.assert_array_equal(buf.step[:15], [0, 1, 2, 3, 4] * 3)
    # First step into the goal at 2 (3 decisive steps), never (all 5), at 0 (1).
    np.testing.assert_array_equal(buf.decisive[:15], [3] * 5 + [5] * 5 + [1] * 5)
    np.testing.assert_array_equal(buf.label[:15], [1] * 5 + [0] * 5 + [0] * 5)


def test_the_window_keeps_exactly_the_newest_labelled_transitions():
    trials = [([0] * 4, True)] * 5 + [([0, 0], False)]  # slots 0-19 labelled, 20-21 running
    buf = write_trials(trials)
    running_start = jnp.int32(20)
    slots, _, weight = drawn(buf, running_start, window=6, by_trial=False)
    assert set(slots.tolist()) == set(range(14, 20))  # the six newest labelled, none running
    np.testing.assert_array_equal(weight, 1.0)
    slots, _, _ = drawn(buf, running_start, window=0, by_trial=False)
    assert set(slots.tolist()) == set(range(20))  # 0: every labelled transition
    slots, _, _ = drawn(buf, buf.ptr, window=6, by_trial=False)  # between trials: up to ptr
    assert set(slots.tolist()) == set(range(16, 22))


def test_the_window_follows_the_ring_when_it_wraps():
    buf = write_trials([([0] * 5, True)] * 3, capacity=8, window=5)  # 15 written: slots hold 7-14
    slots, _, _ = drawn(buf, buf.ptr, window=4, by_trial=False)
    assert set(slots.tolist()) == {11, 12, 13, 14}
    slots, _, _ = drawn(buf, buf.ptr, window=0, by_trial=False)
    assert set(slots.tolist()) == set(range(7, 15))


def test_nothing_labelled_weighs_nothing():
    buf = write_trials([([0, 0, 0], False)])
    _, _, weight = drawn(buf, jnp.int32(0), window=0, by_trial=True, n=64)
    np.testing.assert_array_equal(weight, 0.0)


def test_by_trial_weighs_trials_alike_and_draws_only_their_decisive_steps():
    # A success that reaches the goal at its third step and sits there, and a failure.
    buf = write_trials([([0, 0, 1] + [1] * 17, True), ([0] * 20, True)], window=20)
    slots, label, _ = drawn(buf, buf.ptr, window=0, by_trial=True)
    success = slots < 20
    assert set(slots[success].tolist()) == {0, 1, 2}  # never the steps spent sitting in the goal
    np.testing.assert_array_equal(label[success], 1.0)
    np.testing.assert_array_equal(label[~success], 0.0)
    assert abs(success.mean() - 0.5) < 0.03  # each trial half of the batch
    counts = np.bincount(slots[success], minlength=3)
    assert counts.min() > 0.28 * success.sum()  # uniform over its decisive steps
    assert set(slots[~success].tolist()) == set(range(20, 40))
    # The paper's weighing: each transition alike, so the sitting steps are 17 of 40.
    slots, _, _ = drawn(buf, buf.ptr, window=0, by_trial=False)
    assert abs((slots < 20).mean() - 0.5) < 0.03 and abs((slots[slots < 20] >= 3).mean() - 0.85) < 0.03


def sac(clip: bool) -> SAC:
    cfg = config_lib.SACConfig(hidden_sizes=(8,), clip_target=clip)
    return SAC(obs_size=2, action_size=2, cfg=cfg)


def test_the_clipped_target_never_exceeds_what_the_task_can_pay():
    learner = sac(clip=True)
    state = learner.init(jax.random.PRNGKey(0))
    # A critic that overestimates: its output layer's bias far above any return.
    state = state.replace(target_critic_params=jax.tree.map(lambda p: p + 1e4, state.target_critic_params))
    zeros = jnp.zeros((32, 2))
    batch = Transition(zeros, zeros, jnp.ones(32), zeros, jnp.zeros(32))
    bound = (1 + 0.4 * 2 * np.log(2)) / (1 - 0.99)
    target = learner.td_target(state, batch, jax.random.PRNGKey(1), learner.hyper())
    assert np.isfinite(bound) and np.all(np.asarray(target) <= np.float32(bound))
    np.testing.assert_allclose(target, bound, rtol=1e-6)
    _, metrics = learner.update(state, batch, jax.random.PRNGKey(1))
    assert float(metrics["target_clipped"]) == 1.0
    plain = sac(clip=False)
    unclipped = plain.td_target(state, batch, jax.random.PRNGKey(1), plain.hyper())
    assert np.all(np.asarray(unclipped) > 1e3)  # off (the paper's): the target as it is


def test_the_reset_critic_cannot_be_clipped():
    with pytest.raises(config_lib.ConfigError, match="reset.clip_target"):
        config_lib.validate(config_lib.Config(reset=config_lib.SACConfig(clip_target=True)))


@pytest.mark.parametrize(
    "key, value", [("disc.window", "-1"), ("disc.balance", "goal")], ids=["window", "balance"]
)
def test_bad_disc_options_are_refused_in_one_line(key, value):
    with pytest.raises(config_lib.ConfigError, match=key):
        config_lib.load("tiny", [f"{key}={value}"])


def test_the_default_window_binds_inside_a_paper_run_and_zero_is_the_papers_data():
    cfg = config_lib.Config()
    # 50,000 labelled transitions: the newest 100 trials of T_forward = 500, far fewer than a run
    # of 1M steps labels.
    assert cfg.disc.window == 50_000 < cfg.steps // 2


def test_with_the_papers_data_c_trains_on_the_forward_batch():
    trainer = Trainer(config_lib.load("tiny", ["disc.window=0"]))
    assert (trainer.cfg.disc.window, trainer.cfg.disc.balance) == (0, "transition")
    obs = jnp.arange(8.0).reshape(4, 2)
    batch = Transition(obs, jnp.ones((4, 2)), jnp.zeros(4), obs, jnp.zeros(4))
    labels = jnp.asarray([1.0, 0.0, -1.0, 1.0])
    got = trainer._disc_batch(None, None, None, None, batch, labels)
    np.testing.assert_array_equal(got[0], obs)
    np.testing.assert_array_equal(got[2], [1, 0, 0, 1])
    np.testing.assert_array_equal(got[3], [1, 1, 0, 1])
