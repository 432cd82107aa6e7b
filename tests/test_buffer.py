import jax
import jax.numpy as jnp
import numpy as np

from arl_jax.algorithm import buffer as buffer_lib
from arl_jax.learners.sac import Transition


def transition(i):
    v = jnp.float32(i)
    return Transition(jnp.full(2, v), jnp.full(1, v), v, jnp.full(2, v + 0.5), jnp.float32(0))


def run(buf, trials, capacity_window):
    """Write hand-built trials: each is (length, success or None for unfinished)."""
    add = jax.jit(buffer_lib.add)
    relabel = jax.jit(buffer_lib.relabel, static_argnums=5)
    step = 0
    for trial_id, (length, success) in enumerate(trials):
        start = buf.ptr
        for t in range(length):
            buf = add(buf, transition(step), jnp.int32(trial_id), jnp.bool_(True))
            step += 1
            ends = success is not None and t == length - 1
            buf = relabel(
                buf, start, jnp.int32(t + 1), jnp.bool_(bool(success)), jnp.bool_(ends), capacity_window
            )
    return buf


def test_relabel_gives_every_transition_its_trials_outcome():
    buf = buffer_lib.init(capacity=16, obs_size=2, action_size=1)
    buf = run(buf, [(3, True), (2, False), (4, True), (2, None)], capacity_window=5)
    np.testing.assert_array_equal(buf.label[:11], [1, 1, 1, 0, 0, 1, 1, 1, 1, -1, -1])
    np.testing.assert_array_equal(buf.trial[:11], [0, 0, 0, 1, 1, 2, 2, 2, 2, 3, 3])
    assert int(buf.size) == 11 and int(buf.ptr) == 11
    np.testing.assert_array_equal(buf.label[11:], -1)


def test_relabel_across_the_ring_wrap():
    buf = buffer_lib.init(capacity=6, obs_size=2, action_size=1)
    buf = run(buf, [(4, False), (4, True)], capacity_window=4)
    # Slots 4, 5, 0, 1 hold the second trial; 2 and 3 are the first trial's survivors.
    np.testing.assert_array_equal(buf.label, [1, 1, 0, 0, 1, 1])
    np.testing.assert_array_equal(buf.trial, [1, 1, 0, 0, 1, 1])
    assert int(buf.size) == 6 and int(buf.ptr) == 2


def test_skipped_write_keeps_a_full_ring_intact():
    buf = buffer_lib.init(capacity=3, obs_size=2, action_size=1)
    buf = run(buf, [(3, True)], capacity_window=3)
    before = jax.tree.map(np.asarray, buf)
    after = buffer_lib.add(buf, transition(99), jnp.int32(7), jnp.bool_(False))
    for a, b in zip(jax.tree.leaves(before), jax.tree.leaves(after), strict=True):
        np.testing.assert_array_equal(a, b)


def test_sample_draws_only_filled_slots():
    buf = buffer_lib.init(capacity=100, obs_size=2, action_size=1)
    buf = run(buf, [(5, True)], capacity_window=5)
    batch, labels = buffer_lib.sample(buf, jax.random.PRNGKey(0), 256)
    assert set(np.asarray(batch.reward).tolist()) == {0.0, 1.0, 2.0, 3.0, 4.0}
    np.testing.assert_allclose(batch.next_obs[:, 0], batch.obs[:, 0] + 0.5)
    assert np.all(np.asarray(labels) == 1)
