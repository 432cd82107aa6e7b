"""The discriminator's data by maze cell (arl_jax.labels), on a forward buffer written by hand."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from arl_jax import config as config_lib
from arl_jax import evaluate, labels
from arl_jax.algorithm import buffer as buffer_lib
from arl_jax.algorithm.trainer import Trainer
from arl_jax.learners.sac import Transition


def _write(state, transitions):
    """``state`` with ``(xy, trial, label)`` transitions in its forward buffer, in that order."""
    buf = state.forward_buffer
    for xy, trial, label in transitions:
        obs = jnp.asarray([*xy, 0.0, 0.0], jnp.float32)
        tr = Transition(obs, jnp.asarray([0.5, -0.5]), jnp.float32(0.0), obs, jnp.float32(0.0))
        at = buf.ptr
        buf = buffer_lib.add(buf, tr, jnp.int32(trial), jnp.bool_(True))
        if label is not None:
            buf = buffer_lib.relabel(buf, at, jnp.int32(1), jnp.bool_(label), jnp.bool_(True), 1)
    return state.replace(forward_buffer=buf)


def _nearly_still(state):
    """``state`` with a forward policy whose actions are nearly zero (mean 0, std e^-5)."""
    params = jax.tree.map(jnp.zeros_like, state.forward.actor_params)
    head = params["params"]["MLP_0"]["Dense_2"]
    head["bias"] = head["bias"].at[2:].set(-5.0)  # log_std
    return state.replace(forward=state.forward.replace(actor_params=params))


def test_cells_count_each_labelled_transition_where_it_lies(capsys, monkeypatch):
    # Few fresh trials per cell: one small rollout to compile, for the table and the CLI alike.
    monkeypatch.setattr(labels, "cell_table", functools.partial(labels.cell_table, trials=4))
    trainer = Trainer(config_lib.load("tiny"))
    maze = trainer.env.maze
    goal = maze.goal_cell
    near = next(c for c, d in maze.path_lengths().items() if d == 1)
    gx, gy = maze.cell_xy(*goal)
    nx, ny = maze.cell_xy(*near)
    state = _write(
        _nearly_still(jax.tree.map(lambda x: x[0], trainer.init_all())),
        [
            ((nx + 0.2, ny), 0, False),  # trial 0 failed, passing the neighbour
            ((nx - 0.2, ny), 0, False),
            ((gx, gy), 1, True),  # trial 1 won: one step by the goal, one in the neighbour
            ((nx, ny + 0.1), 1, True),
            ((gx + 0.3, gy), 2, True),  # trial 2 won at the goal
            ((nx, ny), 3, None),  # trial 3 still runs: no outcome, not counted
        ],
    )
    state = state.replace(counters=state.counters.replace(trials=jnp.int32(3)))
    table = {row.cell: row for row in labels.cell_table(trainer, state)}

    assert set(table) == set(maze.free_cells)
    assert (table[goal].transitions, table[goal].success_share, table[goal].trials_since) == (2, 1.0, 0)
    assert table[near].transitions == 3 and table[near].success_share == pytest.approx(1 / 3)
    assert table[near].trials_since == 1  # trial 1 was the last finished one there, trial 2 the newest
    far = maze.farthest_cell
    assert (table[far].transitions, table[far].trials_since) == (0, -1) and np.isnan(table[far].disc_prob)
    obs = jnp.asarray([[gx, gy, 0.0, 0.0], [gx + 0.3, gy, 0.0, 0.0]])
    expected = trainer.disc.prob(state.disc, obs, jnp.asarray([[0.5, -0.5]] * 2))
    assert table[goal].disc_prob == pytest.approx(float(jnp.mean(expected)), rel=1e-5)

    # Fresh trials from rest with a policy that barely moves: won at the goal, lost everywhere else.
    assert table[goal].start_success == 1.0
    assert all(row.start_success == 0.0 for cell, row in table.items() if cell != goal)
    assert all(0.0 <= row.start_disc_prob <= 1.0 for row in table.values())

    text = labels.format_table(list(table.values()))
    assert text.splitlines()[2].lstrip().startswith(str(goal))  # under two header lines, nearest first
    assert "never" in text

    # The evaluate CLI's table: a header per seed, then these rows.
    evaluate._print_labels(trainer, jax.tree.map(lambda x: x[None], state), np.asarray([0]), 700, 0)
    out = capsys.readouterr().out
    assert out.startswith("maze2d_1way seed 0 (ours), checkpoint step 700: 3 trials, 0 won\n")
    assert text in out


def test_cells_need_a_maze():
    trainer = Trainer(config_lib.load("tiny", ["env=dclaw_pose"]))
    with pytest.raises(ValueError, match="needs a maze env"):
        labels.require_maze(trainer)
