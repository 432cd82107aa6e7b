"""MJX environments for autonomous RL. Never imports arl_jax.

``envs.make(name)`` builds an env by name; ``envs.names()`` lists them.
"""

from __future__ import annotations

import os
from collections.abc import Callable

# MuJoCo picks its OpenGL backend when first imported. Without a display, render offscreen
# through EGL (Mesa's software EGL on a CPU machine, the driver's on a GPU one), else OSMesa,
# unless the user chose a backend (MUJOCO_GL=...). A machine with neither (a bare GPU image) must
# still simulate and train: MuJoCo's EGL import fails outright without libEGL, so leave GL off
# there; rendering then says why it cannot run.
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    import ctypes.util

    if ctypes.util.find_library("EGL"):
        os.environ["MUJOCO_GL"] = "egl"
    elif ctypes.util.find_library("OSMesa"):
        os.environ["MUJOCO_GL"] = "osmesa"
    else:
        os.environ["MUJOCO_GL"] = "disable"

from envs.antmaze import AntMaze
from envs.base import Env, EnvState, Physics, PhysicsOptions
from envs.dclaw import DClawPose, DClawTurn
from envs.maze2d import Maze2d

# name: a factory of the env; it takes PhysicsOptions where the env's physics can be set (a factory
# of no arguments registers an env that has only its own physics).
_REGISTRY: dict[str, Callable[..., Env]] = {
    "maze2d_umaze": lambda o=None: Maze2d("umaze", options=o),
    "maze2d_1way": lambda o=None: Maze2d("1way", options=o),
    "maze2d_2way": lambda o=None: Maze2d("2way", options=o),
    "maze2d_4way": lambda o=None: Maze2d("4way", options=o),
    "maze2d_4way_diamond": lambda o=None: Maze2d("4way_diamond", options=o),
    "maze2d_4way_plus": lambda o=None: Maze2d("4way_plus", options=o),
    "maze2d_4way_room": lambda o=None: Maze2d("4way_room", options=o),
    "maze2d_4way_room_tail": lambda o=None: Maze2d("4way_room_tail", options=o),
    "maze2d_1way_long": lambda o=None: Maze2d("1way_long", options=o),
    "maze2d_2way_long": lambda o=None: Maze2d("2way_long", options=o),
    "maze2d_4way_long": lambda o=None: Maze2d("4way_long", options=o),
    # The ant's maze stays the one it always had: at the ant's speed it is within 1.2x of Table II's
    # scale (benchmarks/maze_scale.py --ant), where the point mass's old 4way was 1.6x.
    "antmaze_4way": lambda o=None: AntMaze("4way_long", name="antmaze_4way", options=o),
    "dclaw_pose": DClawPose,
    # The turn starts where the paper says ("from randomly initialized orientations"); ROBEL's
    # DClawTurnFixed-v0 starts the valve at 0, the farthest from the goal.
    "dclaw_turn": DClawTurn,
    "dclaw_turn_robel_start": lambda o=None: DClawTurn(o, initial="zero", name="dclaw_turn_robel_start"),
}


def names() -> list[str]:
    """Names accepted by :func:`make`."""
    return sorted(_REGISTRY)


def make(name: str, options: PhysicsOptions | None = None) -> Env:
    """Build the env called ``name``, its physics overridden by ``options``; unknown names raise
    ValueError listing the valid ones."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown env {name!r}; valid envs: {', '.join(names())}")
    factory = _REGISTRY[name]
    if options is None or options == PhysicsOptions():
        return factory()
    return factory(options)


__all__ = ["Env", "EnvState", "Physics", "PhysicsOptions", "make", "names"]
