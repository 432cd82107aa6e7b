"""What every maze env shares: an agent that must reach the goal cell of a maze layout.

Subclasses give the MJCF (``model_xml(maze, visuals)``), the agent at rest at a point
(``at_rest``), the observation (its first two values are the agent's x, y) and their valid and
initial distributions; this base holds the layout, the goal and initial cells, the success and
initial-region tests, the probe grid of the curriculum figure and the rendering setup.
"""

from __future__ import annotations

import abc
from collections.abc import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from envs.base import Env, EnvState, PhysicsOptions
from envs.maze import LAYOUTS, Maze

SUCCESS_RADIUS = 0.5  # metres from a cell's centre: the goal region, and LNT's initial region


class MazeTask(Env):
    camera_distance: float = 2.0  # times the maze's larger half-size
    camera_elevation: float = -90.0  # degrees; -90 looks straight down
    probe_resolution: float = 0.1  # metres between probe states

    def __init__(
        self,
        prefix: str,
        layout: str | tuple[str, ...],
        scale: float,
        model_xml: Callable[..., str],
        name: str | None = None,
        options: PhysicsOptions | None = None,
    ):
        """``layout``: a name in ``LAYOUTS``, or the rows of a layout of one's own. ``name``: the
        env's name, by default ``{prefix}_{layout}`` (``{prefix}_custom`` for one's own rows)."""
        if isinstance(layout, tuple):
            rows, default_name = layout, f"{prefix}_custom"
        elif layout in LAYOUTS:
            rows, default_name = LAYOUTS[layout], f"{prefix}_{layout}"
        else:
            raise ValueError(f"unknown maze layout {layout!r}; valid: {sorted(LAYOUTS)}")
        self.name = name or default_name
        self.maze = Maze(rows, scale=scale)
        self._model_xml = model_xml
        super().__init__(model_xml(self.maze), options)
        self.goal_xy = jnp.asarray(self.maze.goal_xy)
        self.initial_xy = jnp.asarray(self.maze.cell_xy(*self.maze.farthest_cell))
        # [n_rows, n_cols] path cells to the goal; a wall cell (reached only by noise at its edge)
        # counts as its nearest free neighbour would, about one more than the cell beside it.
        lengths = self.maze.path_lengths()
        table = np.zeros((self.maze.n_rows, self.maze.n_cols), np.float32)
        for r, c in np.ndindex(table.shape):
            near = [lengths[n] for n in self.maze.neighbours((r, c)) if n in lengths]
            table[r, c] = lengths.get((r, c), min(near, default=0) + 1)
        self._path_cells = jnp.asarray(table)

    @abc.abstractmethod
    def at_rest(self, xy: jax.Array) -> EnvState:
        """The agent at rest, without noise, at ``xy``."""

    def success(self, state: EnvState) -> jax.Array:
        return jnp.linalg.norm(state.obs[..., :2] - self.goal_xy, axis=-1) <= SUCCESS_RADIUS

    def goal_distance(self, state: EnvState) -> jax.Array:
        """Shortest-path cells from the goal cell to the cell whose centre is nearest the agent
        (``Maze.path_lengths``)."""
        row, col = self.maze.cells_of(state.obs[..., :2])
        row = jnp.clip(row, 0, self.maze.n_rows - 1)
        col = jnp.clip(col, 0, self.maze.n_cols - 1)
        return self._path_cells[row, col]

    def in_initial_region(self, state: EnvState) -> jax.Array:
        return jnp.linalg.norm(state.obs[..., :2] - self.initial_xy, axis=-1) <= SUCCESS_RADIUS

    def describe(self) -> dict:
        return {**super().describe(), "layout": list(self.maze.layout), "cell_size": self.maze.scale}

    def probe_states(self) -> tuple[EnvState, dict]:
        """The agent at rest on a grid over the free cells, and the grid (for curriculum figures): its
        x and y in metres, which points are free, and the goal's and the initial state's xy."""
        xs, ys, free = self.maze.grid(self.probe_resolution)
        xx, yy = np.meshgrid(xs, ys)
        points = jnp.asarray(np.stack([xx[free], yy[free]], axis=-1))
        marks = {"goal": self.maze.goal_xy, "initial": np.asarray(self.initial_xy)}
        grid = {"x": xs, "y": ys, "free": free, **marks}
        return jax.vmap(self.at_rest)(points), grid

    def render_model(self) -> mujoco.MjModel:
        if not hasattr(self, "_render_model"):
            self._render_model = mujoco.MjModel.from_xml_string(self._model_xml(self.maze, visuals=True))
        return self._render_model

    def render_camera(self) -> mujoco.MjvCamera:
        """Looking down on the whole maze."""
        (cx, cy), (hx, hy) = self.maze.extent()
        camera = mujoco.MjvCamera()
        camera.lookat[:] = (cx, cy, 0.0)
        camera.distance = self.camera_distance * max(hx, hy)
        camera.elevation, camera.azimuth = self.camera_elevation, 90.0
        return camera
