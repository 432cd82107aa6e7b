"""Several methods in one compiled program: each seed follows its own method's rule exactly."""

import jax
import numpy as np
import pytest

from arl_jax import config as config_lib
from arl_jax.algorithm.curriculum import Group, Methods, group_labels, program_groups
from arl_jax.algorithm.trainer import Trainer
from envs import EnvState

# LNT (plain reset critic, early abort, home reward, manual reset after a reset phase), oracle_rl
# (no reset phase, resets to valid states), ours (C's band) and reset_rl (no reset phase, resets to
# the initial state): every answer a rule gives differs. The program also serves the checks of a
# training run's forward transitions below.
METHODS = ("ours", "lnt", "oracle_rl", "reset_rl")
# A band the untrained C (about 0.5) misses, so that ours' reset phases run in these 300 steps.
BAND = ["curriculum.lambda1=0.8", "curriculum.lambda2=0.9"]
OVERRIDES = ["seeds=2", "steps=300", "buffer.capacity=300", "lnt.q_min=0.0", *BAND]


def _trained(overrides):
    trainer = Trainer(config_lib.load("tiny", [*OVERRIDES, *overrides]))
    chunk = jax.jit(jax.vmap(trainer.chunk))
    state, history = trainer.init_all(), []
    for _ in range(3):
        state, metrics = chunk(state)
        history.append(metrics)
    metrics = jax.tree.map(lambda *xs: np.concatenate(xs, axis=1), *history)
    return trainer, jax.device_get(state), metrics


def _seeds(tree, rows):
    return jax.tree.map(lambda x: np.asarray(x)[rows], tree)


def _rows_of(trainer, method):
    """The program's seed rows that follow ``method``."""
    return [i for i, g in enumerate(trainer.seed_groups()) if g.method == method]


@pytest.fixture(scope="module")
def together():
    return _trained([f"sweep_method={','.join(METHODS)}"])


# LNT, the second of the program's rules, differs from ours in every answer: heavy (its own program,
# about 35 s on two cores), after the default suite; the other two are slow only for the compile each needs.
SLOW = pytest.mark.slow


ALONE = [
    pytest.param("ours", marks=SLOW),
    pytest.param("lnt", marks=pytest.mark.heavy),
    pytest.param("oracle_rl", marks=SLOW),
]


@pytest.mark.parametrize("method", ALONE)
def test_a_seed_inside_a_several_method_program_equals_it_in_a_program_of_its_own(together, method):
    trainer, state, metrics = together
    rows = _rows_of(trainer, method)
    alone_trainer, alone_state, alone_metrics = _trained([f"method={method}"])
    assert len(rows) == alone_trainer.n_seeds == 2
    mine = _seeds(state, rows).replace(curriculum=_seeds(state, rows).curriculum.replace(method=None))
    alone = alone_state.replace(curriculum=alone_state.curriculum.replace(method=None))
    # Equal to float32 rounding: XLA may vectorise a sum (a loss, a contact force) in another order
    # for another seed count, which moves a last bit; a seed following another rule differs at once.
    close = dict(rtol=1e-5, atol=1e-6)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, **close), mine, alone)  # all of it
    for key, values in alone_metrics.items():
        np.testing.assert_allclose(_seeds(metrics[key], rows), values, **close, err_msg=key)
    assert int(state.counters.env_steps[rows[0]]) == 300
    if method == "lnt":  # the test means something only if the rules did their own things
        assert np.nansum(metrics["curriculum/abort"][rows]) > 0
    if method == "oracle_rl":
        assert np.all(metrics["curriculum/forward_fraction"][rows] == 1.0)


def test_each_seed_follows_its_own_rule_inside_the_program(together):
    trainer, _, metrics = together
    method = np.asarray([g.method for g in trainer.seed_groups()])
    forward = metrics["curriculum/forward_fraction"]
    no_reset_phase = np.isin(method, ["oracle_rl", "reset_rl"])
    assert np.all(forward[no_reset_phase] == 1.0)
    assert np.all(forward[~no_reset_phase].mean(axis=1) < 1.0)  # the others reset
    assert np.nansum(metrics["curriculum/abort"][method == "lnt"]) > 0
    assert np.nansum(metrics["curriculum/abort"][method != "lnt"]) == 0


def test_forward_transitions_of_a_training_run(together):
    """Algorithm 1's forward phase in training: every trial lasts T_forward steps, pays 1(s' in G)
    on each step with no terminal, and labels all its transitions with its last reward."""
    trainer, state, m = together
    rows = _rows_of(trainer, "ours")
    lengths = _seeds(m["curriculum/trial_length"], rows)
    assert (~np.isnan(lengths)).sum() >= 4
    np.testing.assert_array_equal(lengths[~np.isnan(lengths)], trainer.derived.forward_steps)
    fb = _seeds(state.forward_buffer, rows)
    for i in range(len(rows)):
        n = int(fb.size[i])
        np.testing.assert_array_equal(fb.terminal[i, :n], 0.0)
        in_goal = trainer.env.success(EnvState(data=None, obs=fb.next_obs[i, :n]))  # reads obs alone
        np.testing.assert_array_equal(fb.reward[i, :n], np.asarray(in_goal, np.float32))
        # Each finished trial's label is the reward of its last transition: 1(s_T in G).
        for trial in np.unique(fb.trial[i, :n]):
            steps = np.flatnonzero(fb.trial[i, :n] == trial)
            if fb.label[i, steps[0]] >= 0:
                np.testing.assert_array_equal(fb.label[i, steps], fb.reward[i, steps[-1]])


def test_reset_rl_resets_once_per_t_forward_steps(together):
    trainer, state, _ = together
    rows = _rows_of(trainer, "reset_rl")
    counters = _seeds(state.counters, rows)
    assert counters.env_steps.shape == (2,)
    np.testing.assert_array_equal(counters.manual_resets, counters.env_steps // trainer.derived.forward_steps)
    np.testing.assert_array_equal(counters.trials, counters.env_steps // trainer.derived.forward_steps)


def test_groups_labels_and_the_method_index():
    cfg = config_lib.load(
        "tiny",
        ["sweep_method=r3l,ours", "curriculum.sweep_lambda1=none,0.2", "curriculum.sweep_lambda2=none,0.6"],
    )
    groups = program_groups(cfg)
    assert groups == [Group("r3l", 0.3, 0.7), Group("ours", None, None), Group("ours", 0.2, 0.6)]
    assert group_labels(groups) == ["r3l", "ours none", "ours 0.2/0.6"]
    assert group_labels([Group("ours", 0.3, 0.7)]) == ["ours"]
    assert [r.name for r in Methods.of(groups).rules] == ["r3l", "ours"]
    trainer = Trainer(cfg)
    assert trainer.n_seeds == 3 * cfg.seeds
    np.testing.assert_array_equal(trainer.seed_methods(), [0, 0, 1, 1, 1, 1])


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["sweep_method=ours,ppo"], "unknown method 'ppo'"),
        (["sweep_method=ours,ours"], "names a method twice"),
        (["sweep_method=r3l,lnt", "curriculum.sweep_lambda1=0.1,0.2"], "lambda sweep changes only"),
    ],
)
def test_bad_method_sweeps_are_one_line_errors(overrides, message):
    with pytest.raises(config_lib.ConfigError, match=message):
        program_groups(config_lib.load("tiny", overrides))
