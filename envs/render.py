"""Offscreen rendering of env trajectories with MuJoCo's renderer.

Headless machines render through EGL by default (``envs`` sets ``MUJOCO_GL=egl`` when there is
no display); ``MUJOCO_GL=osmesa`` selects OSMesa instead. Physics state comes from a rollout in
MJX; only joint positions are needed to draw a frame, since every env's visuals are a function of
qpos.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np

from envs.base import Env


class RenderError(RuntimeError):
    """No OpenGL context could be made for offscreen rendering."""


def _renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as e:  # MuJoCo raises FatalError, ValueError or an OpenGL error here
        backend = os.environ.get("MUJOCO_GL", "(unset)")
        raise RenderError(
            f"offscreen rendering failed with MUJOCO_GL={backend} ({type(e).__name__}: "
            f"{str(e).splitlines()[0] if str(e) else ''}); install EGL (Debian: apt-get install libegl1 "
            "libegl-mesa0 libgl1-mesa-dri) or OSMesa (libosmesa6, then MUJOCO_GL=osmesa)"
        ) from None


def render_frames(env: Env, qpos: np.ndarray, width: int = 320, height: int = 320) -> np.ndarray:
    """RGB frames ``[T, height, width, 3]`` uint8 of the joint positions ``qpos`` ``[T, nq]``."""
    model = env.render_model()
    data = mujoco.MjData(model)
    camera = env.render_camera()
    renderer = _renderer(model, width, height)
    frames = []
    try:
        for q in np.asarray(qpos, np.float64):
            data.qpos[:] = q
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera)
            frames.append(renderer.render())
    finally:
        renderer.close()
    return np.stack(frames)


def write_video(path, frames: np.ndarray, fps: float) -> None:
    """Write ``frames`` as an H.264 MP4 (imageio's ffmpeg ships its own binary)."""
    import warnings

    import imageio.v2 as imageio

    with warnings.catch_warnings():
        # ffmpeg runs as a fork+exec child; Python's warning about forking a threaded (JAX) process
        # concerns code that runs Python in the child, which this does not.
        warnings.filterwarnings("ignore", message=".*os.fork\\(\\) was called", category=RuntimeWarning)
        imageio.mimwrite(path, list(frames), fps=fps, macro_block_size=1)
