"""The success discriminator's training data, cell by cell of a maze.

C(s, a) is trained on the forward buffer, each transition labelled with its trial's outcome c_T,
and the buffer keeps every trial (5M transitions at the paper's settings). Where the curriculum
stops sending forward trials, C rests on old labels. This table shows, per free cell of the
maze, how many labelled forward transitions lie there, what share of them succeeded, how many
trials ago a trial last reached the cell, and C on those same (s, a); then, from fresh starts at
rest in the cell, C(s, a) at a ~ pi_f against the share of forward trials (T_forward steps of the
stochastic forward policy) that end in the goal, which is what C is trained to predict. A cell
whose C lies far below its measured success, and which no trial has reached for long, is a
discriminator that lags the policy.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from arl_jax.algorithm.rollout import trial_outcome
from envs.maze_task import MazeTask

START_SPREAD = 0.3  # fresh starts: the cell's centre plus up to this many cell widths per axis


@dataclasses.dataclass(frozen=True)
class CellRow:
    cell: tuple[int, int]  # (row, col) of the layout
    path: int  # cells from the goal along the maze
    transitions: int  # labelled forward transitions whose state lies in the cell
    success_share: float  # of them, the share labelled 1 (NaN: none)
    trials_since: int  # trials finished since the newest one that reached the cell (-1: none did)
    disc_prob: float  # mean C(s, a) over them, or over ``per_cell`` drawn at random (NaN: none)
    start_disc_prob: float  # mean C(s, a), a ~ pi_f, at the fresh starts
    start_success: float  # share of the forward trials from the fresh starts that end in the goal


def require_maze(trainer) -> MazeTask:
    """The trainer's env, or ValueError saying that the table needs a maze."""
    if not isinstance(trainer.env, MazeTask):
        raise ValueError(f"--labels needs a maze env (the table is by cell); {trainer.cfg.env} has none")
    return trainer.env


def cell_table(trainer, state, per_cell: int = 4096, trials: int = 50, seed: int = 0) -> list[CellRow]:
    """One seed's rows, the maze's free cells in reading order. ``state`` is that seed's TrainState
    with its forward buffer; C on the data is averaged over at most ``per_cell`` of each cell's
    transitions, and ``trials`` fresh starts per cell are tried; both are drawn with ``seed``."""
    maze = require_maze(trainer).maze
    buffer = state.forward_buffer
    size = int(buffer.size)
    rows = np.asarray(buffer.rows[:size])
    obs = rows[:, buffer.span("obs")]
    action = rows[:, buffer.span("action")]
    label = rows[:, buffer.span("label")][:, 0]
    trial = rows[:, buffer.span("trial")][:, 0].astype(np.int64)
    labelled = label >= 0  # the running trial's transitions have no outcome yet
    row_of, col_of = (np.asarray(x) for x in maze.cells_of(jnp.asarray(obs[:, :2])))
    finished = int(state.counters.trials)
    paths = maze.path_lengths()
    rng = np.random.default_rng(seed)
    cells = maze.free_cells
    inside = [np.flatnonzero(labelled & (row_of == r) & (col_of == c)) for r, c in cells]
    drawn = [i if i.size <= per_cell else rng.choice(i, per_cell, replace=False) for i in inside]
    # C on every cell's drawn transitions in one call (one program, whatever the cells' sizes).
    every = np.concatenate(drawn)
    prob = np.asarray(trainer.disc.prob(state.disc, jnp.asarray(obs[every]), jnp.asarray(action[every])))
    prob_of = np.split(prob, np.cumsum([d.size for d in drawn])[:-1])
    fresh = _fresh_trials(trainer, state, cells, trials, jax.random.PRNGKey(seed))
    start_c, start_won = jax.device_get(fresh)
    return [
        CellRow(
            cell=cell,
            path=paths.get(cell, -1),
            transitions=int(here.size),
            success_share=float(np.mean(label[here] == 1)) if here.size else float("nan"),
            trials_since=finished - 1 - int(trial[here].max()) if here.size else -1,
            disc_prob=float(np.mean(c)) if c.size else float("nan"),
            start_disc_prob=float(start_c[i]),
            start_success=float(start_won[i]),
        )
        for i, (cell, here, c) in enumerate(zip(cells, inside, prob_of, strict=True))
    ]


def _fresh_trials(trainer, state, cells, trials: int, key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Per cell, mean C(s, a) at ``trials`` starts at rest in it (a ~ pi_f) and the share of forward
    trials from those (s, a) that end in the goal."""
    env, sac, maze = trainer.env, trainer.forward_sac, trainer.env.maze
    params = state.forward.actor_params
    key_xy, key_act, key_trial = jax.random.split(key, 3)
    centres = jnp.asarray(np.stack([maze.cell_xy(*cell) for cell in cells]))
    spread = START_SPREAD * maze.scale
    offsets = jax.random.uniform(key_xy, (len(cells), trials, 2), minval=-spread, maxval=spread)

    @jax.jit
    def run(offsets, key_act, key_trial):
        starts = jax.vmap(env.at_rest)((centres[:, None] + offsets).reshape(-1, 2))
        first = sac.sample_action(params, starts.obs, key_act)
        won = trial_outcome(
            env,
            lambda obs, k: sac.sample_action(params, obs, k),
            starts,
            first,
            key_trial,
            trainer.derived.forward_steps,
        )
        prob = trainer.disc.prob(state.disc, starts.obs, first)
        return prob.reshape(len(cells), trials).mean(1), won.reshape(len(cells), trials).mean(1)

    return run(offsets, key_act, key_trial)


def format_table(table: list[CellRow]) -> str:
    """The rows as text, nearest the goal first."""
    lines = [
        f"{'':>14} {'forward data in the cell':^45}   {'fresh starts in the cell':^22}",
        f"{'cell':>8} {'path':>5} {'transitions':>12} {'label 1':>8} {'trials since':>13} {'C(s, a)':>8}"
        f"   {'C(s, a)':>8} {'trials won':>11}",
    ]
    for r in sorted(table, key=lambda r: (r.path, r.cell)):
        since = "never" if r.trials_since < 0 else f"{r.trials_since:,}"
        lines.append(
            f"{str(r.cell):>8} {r.path:>5} {r.transitions:>12,} {r.success_share:>8.2f} {since:>13}"
            f" {r.disc_prob:>8.2f}   {r.start_disc_prob:>8.2f} {r.start_success:>11.2f}"
        )
    return "\n".join(lines)
