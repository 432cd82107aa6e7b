"""Shared by the env tests: a batch of states stepped by MJX under a model's XML, and by C MuJoCo's
converged solve, to compare solver settings."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from envs.base import mjx

FIELDS = ("qpos", "qvel", "ctrl", "qacc_warmstart")
State = tuple[np.ndarray, ...]  # the FIELDS of one state


def record(data: mujoco.MjData) -> State:
    """The fields of ``data`` a step starts from (``FIELDS``), copied."""
    return tuple(getattr(data, f).copy() for f in FIELDS)


def mjx_steps(model_xml: str, states: list[State], steps: int) -> np.ndarray:
    """qpos ``[N, nq]`` after ``steps`` MJX physics steps of ``model_xml`` from each recorded state."""
    model = mjx.put_model(mujoco.MjModel.from_xml_string(model_xml))
    blank = mjx.make_data(model)

    def one(*fields):
        data = blank.replace(**dict(zip(FIELDS, fields, strict=True)))
        return jax.lax.fori_loop(0, steps, lambda _, d: mjx.step(model, d), data).qpos

    batch = [jnp.asarray(np.array(f), jnp.float32) for f in zip(*states, strict=True)]
    return np.asarray(jax.jit(jax.vmap(one))(*batch))


def converged_steps(model_xml: str, solver: str, states: list[State], steps: int) -> np.ndarray:
    """qpos ``[N, nq]`` after ``steps`` C MuJoCo physics steps from each recorded state, with the
    model's ``solver`` option text replaced by 100 Newton iterations and 50 line-search steps."""
    assert solver in model_xml
    model = mujoco.MjModel.from_xml_string(model_xml.replace(solver, 'iterations="100" ls_iterations="50"'))
    data = mujoco.MjData(model)
    out = []
    for state in states:
        mujoco.mj_resetData(model, data)
        for name, value in zip(FIELDS, state, strict=True):
            getattr(data, name)[:] = value
        for _ in range(steps):
            mujoco.mj_step(model, data)
        out.append(data.qpos.copy())
    return np.array(out)
