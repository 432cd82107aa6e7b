"""How long each point-mass maze is in steps, against the paper's Table II: a scripted controller
that drives the ball along the shortest path, and the random policy's reach from the initial state.

    python benchmarks/maze_scale.py [--env maze2d_umaze,maze2d_1way,...] [--episodes 500]

The paper gives its mazes' names, not their layouts (ours are our own), but Table II gives the
average steps to the goal (AS) of OracleRL, a policy trained from uniform starts to SR 1.00. A
learned policy is not much faster than a controller that follows the shortest path at full
thrust, so the controller's AS here is about the least AS a maze allows: where it is well above
Table II's, the maze takes more steps than the paper's did. A random policy (tanh of a unit
Gaussian; the trainer's warm-up acts uniformly in [-1, 1], and its freshly initialised actor is
wider still) started at the initial state says whether a trial can find the goal before anything
is learned, what ResetRL and a reset-free start depend on.

One JSON line per env, then a table. Deterministic (fixed keys); CPU is fine.
"""

from __future__ import annotations

import argparse
import json
import sys

import jax
import jax.numpy as jnp
import numpy as np

import envs
from arl_jax.rollout import evaluate_policy

# Table II's OracleRL average steps (AS) per task, for the mazes whose names ours share.
PAPER_ORACLE_AS = {"maze2d_1way": 81.5, "maze2d_2way": 41.2, "maze2d_4way": 30.9}
GAIN, DAMPING = 10.0, 1.0  # of the controller (saturating: more changes its AS by under 1%)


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


def measure(name: str, episodes: int) -> dict:
    env = envs.make(name)
    # AS and SR as the trainer's evaluation computes them, from uniform valid starts.
    policy, horizon = shortest_path_policy(env), env.max_episode_steps
    evaluate = jax.jit(lambda key: evaluate_policy(env, policy, {"valid": key}, episodes, horizon))
    controller = evaluate(jax.random.PRNGKey(0))["valid"]
    initial = jax.vmap(env.sample_initial_state)(jax.random.split(jax.random.PRNGKey(0), episodes))
    wandered = random_walk_successes(env, initial, jax.random.PRNGKey(2))
    return {
        "env": name,
        "cells": len(env.maze.free_cells),
        "initial_cell_distance": env.maze.path_lengths()[env.maze.farthest_cell],
        "controller_as": float(controller["avg_steps"]),
        "controller_sr": float(controller["success_rate"]),
        "paper_oracle_as": PAPER_ORACLE_AS.get(name),
        "random_from_initial_reach": float(wandered.any(1).mean()),
        "random_from_initial_end": float(wandered[:, -1].mean()),
        "episodes": episodes,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    mazes = [n for n in envs.names() if n.startswith("maze2d_")]
    parser.add_argument("--env", default=",".join(mazes), help=f"comma-separated, of {', '.join(mazes)}")
    parser.add_argument("--episodes", type=int, default=500)
    args = parser.parse_args(argv)
    names = args.env.split(",")
    unknown = [n for n in names if n not in mazes]
    if unknown:
        valid = ", ".join(mazes)
        print(f"maze_scale: not a point-mass maze: {', '.join(unknown)} (valid: {valid})", file=sys.stderr)
        return 2
    rows = [measure(n, args.episodes) for n in names]
    for row in rows:
        print(json.dumps(row))
    print(
        "\n| env | free cells | initial cell's path to the goal | shortest-path controller AS (SR) "
        "| Table II OracleRL AS | random policy from the initial state: reaches / ends in the goal |"
    )
    print("| --- | --- | --- | --- | --- | --- |")
    for r in rows:
        paper = f"{r['paper_oracle_as']}" if r["paper_oracle_as"] else "-"
        print(
            f"| {r['env']} | {r['cells']} | {r['initial_cell_distance']} cells | {r['controller_as']:.1f} "
            f"({r['controller_sr']:.2f}) | {paper} | {r['random_from_initial_reach']:.3f} / "
            f"{r['random_from_initial_end']:.3f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
