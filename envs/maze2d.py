"""maze2d: D4RL's point mass in a maze, written for MJX."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from envs.base import EnvState, PhysicsOptions, mjx
from envs.maze import Maze
from envs.maze_task import SUCCESS_RADIUS, MazeTask

BALL_RADIUS = 0.1
MAX_SPEED = 5.0
CELL_NOISE = 0.1


def point_mass_xml(maze: Maze, visuals: bool = False) -> str:
    """MJCF of the point mass and the maze's walls.

    Physics as D4RL's point maze: ball of radius 0.1 and density 1000 on two
    slide joints (damping 1), motors of gear 100 with control range [-1, 1],
    time step 0.01 s. For MJX speed: walls merged into few boxes, only
    ball-wall contacts (contype/conaffinity), frictionless (condim 1: one
    constraint per contact instead of four), no gravity and no floor (the ball
    has no vertical joint), Newton with one iteration from the unconstrained
    acceleration (no warm start: it lands on C MuJoCo's converged answer, 1e-4 m
    mean error over contact-heavy rollouts; from the last step's acceleration it
    missed by 0.02 m on average and by metres at worst) and one line-search step
    (MJX runs every allowed step under vmap; from there a second or fourth never
    changes a bit), and Euler damping off (damping 1 on a 4.19 kg ball at 0.01 s is far from
    needing implicit integration). ``visuals`` adds, for rendering only, a floor and the goal
    region as a translucent disc (neither collides).
    """
    walls = "\n".join(
        f'    <geom name="wall{i}" type="box" pos="{cx:.4f} {cy:.4f} 0" size="{hx:.4f} {hy:.4f} 0.5"'
        ' contype="0" conaffinity="1" condim="1" rgba="0.7 0.5 0.3 1"/>'
        for i, ((cx, cy), (hx, hy)) in enumerate(maze.wall_boxes())
    )
    extras = ""
    if visuals:
        (cx, cy), (hx, hy) = maze.extent()
        gx, gy = maze.goal_xy
        extras = (
            f'    <geom name="floor" type="plane" pos="{cx} {cy} -0.1" size="{hx} {hy} 0.1" contype="0"'
            ' conaffinity="0" rgba="0.9 0.9 0.85 1"/>\n'
            f'    <geom name="goal" type="cylinder" pos="{gx} {gy} -0.09" size="{SUCCESS_RADIUS} 0.005"'
            ' contype="0" conaffinity="0" rgba="0.2 0.8 0.2 0.5"/>\n'
        )
    return f"""
<mujoco model="maze2d">
  <compiler angle="radian"/>
  <option timestep="0.01" gravity="0 0 0" iterations="1" ls_iterations="1">
    <flag eulerdamp="disable" warmstart="disable"/>
  </option>
  <worldbody>
    <light pos="0 0 10" dir="0 0 -1"/>
{extras}{walls}
    <body name="ball" pos="0 0 0">
      <joint name="ball_x" type="slide" axis="1 0 0" damping="1" limited="false"/>
      <joint name="ball_y" type="slide" axis="0 1 0" damping="1" limited="false"/>
      <geom name="ball" type="sphere" size="{BALL_RADIUS}" density="1000" contype="1" conaffinity="0"
            condim="1" rgba="0.2 0.4 0.9 1"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="ball_x" gear="100" ctrllimited="true" ctrlrange="-1 1"/>
    <motor joint="ball_y" gear="100" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
"""


class Maze2d(MazeTask):
    """A point mass that must reach the goal cell of a maze.

    Observation ``[4]``: (x, y, vx, vy) in metres and m/s; cell (row, col) is
      centred at x = col, y = n_rows - 1 - row (1 m cells, row 0 on top).
    Action ``[2]``: force commands in [-1, 1] on x and y (gear 100, so up to
      100 N); values outside are clipped.
    Reward: 1.0 on every step whose resulting state is a ``success``, else 0.0
      (sparse, as D4RL's sparse maze2d). ``success``: the ball's centre is within 0.5 m of the goal
      cell's centre. Nothing terminates: in training a trial runs its T_forward steps (default the
      horizon) and succeeds if its last state is a success; in evaluation an episode ends at the
      first success (AS counts the steps to it, the horizon on failure).
    Time step: 0.01 s, one physics step per env step; velocity is clipped to
      [-5, 5] m/s after each step, as D4RL does. Episode horizon: 500 steps.
    ``sample_valid_state``: a uniformly chosen free cell (goal included) plus
      U(-0.1, 0.1) per coordinate, zero velocity.
    ``sample_initial_state``: the free cell farthest from the goal by path
      length (first in reading order on ties) plus the same noise, zero
      velocity. ``reset`` is the same distribution. ``in_initial_region``: within
      0.5 m of that cell's centre (LNT's reset goal). ``goal_distance``:
      shortest-path cells from the goal cell to the cell nearest the ball.
    State: ``EnvState.data`` (``Physics``, the integration state; qpos = (x, y), qvel = (vx, vy))
      and ``EnvState.obs``. The env never resets itself.
    """

    observation_size = 4
    action_size = 2
    max_episode_steps = 500
    n_substeps = 1
    max_contacts = 8

    def __init__(
        self, layout: str | tuple[str, ...], name: str | None = None, options: PhysicsOptions | None = None
    ):
        super().__init__("maze2d", layout, scale=1.0, model_xml=point_mass_xml, name=name, options=options)

    def _post_physics(self, data: mjx.Data) -> mjx.Data:
        return data.replace(qvel=jnp.clip(data.qvel, -MAX_SPEED, MAX_SPEED))

    def _observe(self, data: mjx.Data) -> jax.Array:
        return jnp.concatenate([data.qpos, data.qvel]).astype(jnp.float32)

    def at_rest(self, xy: jax.Array) -> EnvState:
        """The ball at rest at ``xy``."""
        return self.set_state(xy.astype(jnp.float32), jnp.zeros(2, jnp.float32))

    def sample_valid_state(self, key: jax.Array) -> EnvState:
        return self.at_rest(self.maze.sample_free_xy(key, CELL_NOISE))

    def sample_initial_state(self, key: jax.Array) -> EnvState:
        noise = jax.random.uniform(key, (2,), minval=-CELL_NOISE, maxval=CELL_NOISE)
        return self.at_rest(self.initial_xy + noise)
