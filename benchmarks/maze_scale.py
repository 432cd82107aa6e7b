"""How long each maze is in steps, against the paper's Table II, and a picture of every maze.

    python benchmarks/maze_scale.py [--env maze2d_1way,antmaze_4way,...] [--episodes 500]
                                    [--figure mazes.png]

The paper gives its mazes' names, not their layouts (ours are our own), but Table II gives the
average steps to the goal (AS) of OracleRL, a policy trained from uniform starts to SR 1.00. A
learned policy is not much faster than a controller that follows the shortest path at full
thrust, so the controller's AS here is about the least AS a maze allows: where it is well above
Table II's, the maze takes more steps than the paper's did. A random policy (tanh of a unit
Gaussian; the trainer's warm-up acts uniformly in [-1, 1], and its freshly initialised actor is
wider still) started at the initial state says whether a trial can find the goal before anything
is learned, what ResetRL and a reset-free start depend on.

The ant has no such controller: its scale is the maze's mean shortest route from uniform starts
(cell centre to cell centre, less the goal's radius) over the speed of the fastest open-loop gait
found by random search (each joint a sinusoid of one shared frequency: amplitude, phase and offset
per joint; 512 candidates, then rounds keeping the best 16 and perturbing them) in an open arena,
measured over 8 s after a 2 s start and only where the ant stays upright. A learned gait that
also steers may be faster or slower, so the ant's figure is an estimate, not a bound.

One JSON line per env, then a table. Deterministic (fixed keys); CPU is fine (the ant's gait
search takes a few minutes there).
"""

from __future__ import annotations

import argparse
import json
import sys

import jax
import jax.numpy as jnp
import numpy as np

import envs
from arl_jax.algorithm.rollout import evaluate_policy
from envs.antmaze import AntMaze
from envs.maze_task import SUCCESS_RADIUS

# Table II's OracleRL average steps (AS) per task, for the mazes whose names ours share.
PAPER_ORACLE_AS = {"maze2d_1way": 81.5, "maze2d_2way": 41.2, "maze2d_4way": 30.9, "antmaze_4way": 198.3}
GAIN, DAMPING = 10.0, 1.0  # of the controller (saturating: more changes its AS by under 1%)
# An open room of 4 m cells for the ant's gait search: 14 m from its centre to the walls.
ARENA = ("#########",) + ("#.......#",) * 3 + ("#...G...#",) + ("#.......#",) * 3 + ("#########",)
GAIT_STEPS, GAIT_SETTLE = 200, 40  # env steps of 0.05 s: 10 s, the first 2 s not timed


def next_cell_centres(maze) -> jax.Array:
    """``[rows, cols, 2]``: for each free cell, the centre of its neighbour one step nearer the goal
    (the goal's own centre for the goal cell)."""
    lengths = maze.path_lengths()
    table = np.zeros((maze.n_rows, maze.n_cols, 2), np.float32)
    for (row, col), length in lengths.items():
        nearer = [(row + dr, col + dc) for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1))]
        shorter = [c for c in nearer if lengths.get(c, length) < length]
        best = min(shorter, key=lengths.get, default=(row, col))
        table[row, col] = maze.cell_xy(*best)
    return jnp.asarray(table)


def shortest_path_policy(env: envs.Env):
    """Thrust toward the centre of the next cell on the shortest path, damped by the velocity
    (observations ``[..., 4]``)."""
    maze, table = env.maze, next_cell_centres(env.maze)

    def policy(obs: jax.Array) -> jax.Array:
        row, col = maze.cells_of(obs[..., :2])
        target = table[jnp.clip(row, 0, maze.n_rows - 1), jnp.clip(col, 0, maze.n_cols - 1)]
        return jnp.clip(GAIN * (target - obs[..., :2]) - DAMPING * obs[..., 2:4], -1.0, 1.0)

    return policy


def random_walk_successes(env: envs.Env, starts: envs.EnvState, key: jax.Array) -> np.ndarray:
    """``[episodes, horizon]`` bool: success after each step of a random policy (tanh of a
    unit Gaussian) from ``starts``."""

    def episode(state, key):
        def body(s, k):
            s = env.step(s, jnp.tanh(jax.random.normal(k, (env.action_size,))))
            return s, env.success(s)

        return jax.lax.scan(body, state, jax.random.split(key, env.max_episode_steps))[1]

    n = starts.obs.shape[0]
    return np.asarray(jax.jit(jax.vmap(episode))(starts, jax.random.split(key, n)))


def measure_point_mass(env: envs.Env, episodes: int) -> dict:
    # AS and SR as the trainer's evaluation computes them, from uniform valid starts.
    policy, horizon = shortest_path_policy(env), env.max_episode_steps
    evaluate = jax.jit(lambda key: evaluate_policy(env, policy, {"valid": key}, episodes, horizon))
    controller = evaluate(jax.random.PRNGKey(0))["valid"]
    initial = jax.vmap(env.sample_initial_state)(jax.random.split(jax.random.PRNGKey(0), episodes))
    wandered = random_walk_successes(env, initial, jax.random.PRNGKey(2))
    return {
        "scale_as": float(controller["avg_steps"]),
        "scale_by": "shortest-path controller",
        "controller_sr": float(controller["success_rate"]),
        "random_from_initial_reach": float(wandered.any(1).mean()),
        "random_from_initial_end": float(wandered[:, -1].mean()),
    }


def gait_actions(params: jax.Array, step: jax.Array, dt: float) -> jax.Array:
    """``params [25]``: frequency (Hz), then amplitude, phase and offset of each of the 8 joints."""
    frequency, amplitude, phase, offset = params[0], params[1:9], params[9:17], params[17:25]
    return jnp.clip(amplitude * jnp.sin(2 * jnp.pi * frequency * step * dt + phase) + offset, -1.0, 1.0)


def gait_speeds(arena: AntMaze, params: jax.Array) -> jax.Array:
    """``[n]`` m/s: the torso's straight-line speed under each open-loop gait (0 where it flips)."""

    def speed(p):
        def body(state, step):
            state = arena.step(state, gait_actions(p, step, arena.dt))
            return state, (state.obs[:2], arena.flipped(state))

        _, (xy, flipped) = jax.lax.scan(body, arena.at_rest(arena.goal_xy), jnp.arange(GAIT_STEPS))
        metres = jnp.linalg.norm(xy[-1] - xy[GAIT_SETTLE])
        v = metres / ((GAIT_STEPS - 1 - GAIT_SETTLE) * arena.dt)
        return jnp.where(flipped.any() | ~jnp.isfinite(v), 0.0, v)

    return jax.jit(jax.vmap(speed))(params)


def fastest_gait(rounds: int, candidates: int) -> float:
    """The best speed (m/s) of a random search over open-loop gaits (see the module's docstring)."""
    arena = AntMaze(ARENA)
    key = jax.random.PRNGKey(0)
    low = jnp.concatenate([jnp.array([0.5]), jnp.zeros(8), jnp.zeros(8), -0.5 * jnp.ones(8)])
    high = jnp.concatenate([jnp.array([3.0]), jnp.ones(8), 2 * jnp.pi * jnp.ones(8), 0.5 * jnp.ones(8)])
    spread = 0.1 * jnp.concatenate([jnp.array([2.0]), jnp.ones(8), 3 * jnp.ones(8), jnp.ones(8)])
    params = jax.random.uniform(key, (candidates, 25), minval=low, maxval=high)
    speeds = gait_speeds(arena, params)
    for round_key in jax.random.split(key, rounds):
        best = params[jnp.argsort(-speeds)[:16]]
        noise = spread * jax.random.normal(round_key, (candidates - 16, 25))
        children = jnp.repeat(best, -(-(candidates - 16) // 16), axis=0)[: candidates - 16] + noise
        children = children.at[:, 0].set(jnp.clip(children[:, 0], 0.3, 4.0))
        children = children.at[:, 1:9].set(jnp.clip(children[:, 1:9], 0.0, 1.5))
        params = jnp.concatenate([best, children])
        speeds = gait_speeds(arena, params)
    return float(speeds.max())


def mean_route_metres(maze) -> float:
    """Mean over free cells (uniform starts) of the shortest route to the goal region: cell centre
    to cell centre along the path, less the goal's radius."""
    lengths = np.array(list(maze.path_lengths().values()), np.float64)
    return float(np.maximum(lengths * maze.scale - SUCCESS_RADIUS, 0.0).mean())


def measure_ant(env: AntMaze, rounds: int, candidates: int) -> dict:
    speed, route = fastest_gait(rounds, candidates), mean_route_metres(env.maze)
    return {
        "scale_as": route / (speed * env.dt),
        "scale_by": "mean shortest route / fastest sampled gait",
        "gait_speed_m_per_s": speed,
        "mean_route_m": route,
    }


def measure(name: str, episodes: int, gait_rounds: int, gait_candidates: int) -> dict:
    env = envs.make(name)
    maze = env.maze
    row = {
        "env": name,
        "cells": len(maze.free_cells),
        "goal_routes": maze.goal_routes,
        "initial_cell_distance": maze.path_lengths()[maze.farthest_cell],
        "initial_shortest_paths": maze.shortest_path_count(maze.farthest_cell),
        "paper_oracle_as": PAPER_ORACLE_AS.get(name),
    }
    if isinstance(env, AntMaze):
        row |= measure_ant(env, gait_rounds, gait_candidates)
    else:
        row |= measure_point_mass(env, episodes) | {"episodes": episodes}
    if row["paper_oracle_as"]:
        row["ratio_to_paper"] = row["scale_as"] / row["paper_oracle_as"]
    return row


def draw_mazes(names: list[str], path: str) -> None:
    """Every maze from above: walls, the goal region, the initial state (ResetRL's and LNT's start)
    and an arrow from each free cell to the next cell of its shortest route."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns = min(4, len(names))
    rows = -(-len(names) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(3.4 * columns, 3.4 * rows + 0.6), squeeze=False)
    for ax in axes.flat[len(names) :]:
        ax.set_visible(False)
    for ax, name in zip(axes.flat, names, strict=False):
        maze = envs.make(name).maze
        walls = np.array([[ch == "#" for ch in row] for row in maze.layout], np.float32)[::-1]
        half = maze.scale / 2
        extent = (-half, (maze.n_cols - 1) * maze.scale + half, -half, (maze.n_rows - 1) * maze.scale + half)
        ax.imshow(walls, origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=1.4)
        table = np.asarray(next_cell_centres(maze))
        for cell in maze.free_cells:
            start, end = maze.cell_xy(*cell), table[cell]
            if cell != maze.goal_cell:
                ax.annotate("", end, start, arrowprops={"arrowstyle": "->", "color": "tab:blue", "lw": 1.2})
        ax.add_patch(plt.Circle(maze.goal_xy, SUCCESS_RADIUS, color="tab:green", alpha=0.5))
        ax.plot(*maze.goal_xy, marker="*", color="darkgreen", markersize=14, linestyle="none", label="goal")
        initial = maze.cell_xy(*maze.farthest_cell)
        ax.plot(*initial, marker="X", color="tab:red", markersize=11, linestyle="none", label="initial state")
        ax.set_title(name)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=2)
    fig.suptitle("walls (grey), goal region (green), initial state of ResetRL and LNT (red), shortest routes")
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def print_table(rows: list[dict]) -> None:
    print(
        "\n| env | free cells | routes into the goal | initial cell: path to the goal (shortest paths) "
        "| our scale AS | Table II OracleRL AS | ratio | measured by "
        "| random policy from the initial state: reaches / ends in the goal |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        paper = f"{r['paper_oracle_as']}" if r["paper_oracle_as"] else "-"
        ratio = f"{r['ratio_to_paper']:.2f}" if "ratio_to_paper" in r else "-"
        if "controller_sr" in r:
            scale = f"{r['scale_as']:.1f} (SR {r['controller_sr']:.2f})"
            how = r["scale_by"]
            wander = f"{r['random_from_initial_reach']:.3f} / {r['random_from_initial_end']:.3f}"
        else:
            scale = f"{r['scale_as']:.1f}"
            how = f"{r['mean_route_m']:.1f} m at {r['gait_speed_m_per_s']:.2f} m/s (gait search)"
            wander = "-"
        print(
            f"| {r['env']} | {r['cells']} | {r['goal_routes']} | {r['initial_cell_distance']} cells "
            f"({r['initial_shortest_paths']}) | {scale} | {paper} | {ratio} | {how} | {wander} |"
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    # The Table II-sized mazes first, then the U-maze and the long layouts.
    mazes = sorted(
        (n for n in envs.names() if n.startswith(("maze2d_", "antmaze_"))),
        key=lambda n: (n not in PAPER_ORACLE_AS, n.endswith("_long"), n.startswith("antmaze"), n),
    )
    parser.add_argument("--env", default=",".join(mazes), help=f"comma-separated, of {', '.join(mazes)}")
    parser.add_argument("--episodes", type=int, default=500, help="controller episodes (point mass)")
    parser.add_argument("--gait-rounds", type=int, default=4, help="ant gait search: rounds after the first")
    parser.add_argument("--gait-candidates", type=int, default=512, help="ant gait search: gaits per round")
    parser.add_argument("--figure", help="also draw the mazes (PNG) to this path")
    parser.add_argument("--figure-only", action="store_true", help="draw the figure, measure nothing")
    args = parser.parse_args(argv)
    names = args.env.split(",")
    unknown = [n for n in names if n not in mazes]
    if unknown:
        valid = ", ".join(mazes)
        print(f"maze_scale: not a maze: {', '.join(unknown)} (valid: {valid})", file=sys.stderr)
        return 2
    if args.gait_candidates < 32 or args.gait_rounds < 0 or args.episodes < 1:
        need = "--gait-candidates >= 32, --gait-rounds >= 0, --episodes >= 1"
        print(f"maze_scale: needs {need}", file=sys.stderr)
        return 2
    if args.figure:
        draw_mazes(names, args.figure)
        print(f"figure: {args.figure}")
    if args.figure_only:
        return 0
    rows = [measure(n, args.episodes, args.gait_rounds, args.gait_candidates) for n in names]
    for row in rows:
        print(json.dumps(row))
    print_table(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
