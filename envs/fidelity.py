"""How far an env's MJX physics moves from C MuJoCo's converged solve in one env step.

States come from random-action rollouts of a reference model (uniform valid starts, each action
held ``hold`` env steps). From each state the same controls (the env's own mapping of the action)
step the reference for one control period and a candidate env (any ``PhysicsOptions``) for one
env step; the error is |qpos difference| after it, in the env's own units (``PARTS``), and each
env's ``TOLERANCE`` says how large it may be. The reference is C MuJoCo at ``REFERENCE_TIMESTEP``
(a quarter of the env's original physics step), with the implicitfast integrator and a converged
Newton solve (100 iterations, 50 line-search steps, tolerance 1e-10). Used by
``benchmarks/physics_fidelity.py`` and the env tests.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from envs.base import Env, Physics, mjx

# Named slices of qpos, each in its own unit, so an error is read against the task's tolerances.
PARTS = {
    "antmaze": {"torso_xyz_m": slice(0, 3), "joints_rad": slice(7, 15)},
    "dclaw_pose": {"joints_rad": slice(0, 9)},
    "dclaw_turn": {"joints_rad": slice(0, 9), "valve_rad": slice(9, 10)},
    "maze2d": {"xy_m": slice(0, 2)},
}


def parts_of(env: Env) -> dict[str, slice]:
    return next(v for k, v in PARTS.items() if env.name.startswith(k))


REFERENCE_TIMESTEP = {"antmaze": 0.0025, "dclaw": 0.000625, "maze2d": 0.0025}  # seconds


def reference_model(env: Env) -> mujoco.MjModel:
    model = mujoco.MjModel.from_xml_string(env.xml)
    model.opt.timestep = next(v for k, v in REFERENCE_TIMESTEP.items() if env.name.startswith(k))
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    model.opt.iterations, model.opt.ls_iterations, model.opt.tolerance = 100, 50, 1e-10
    return model


def record_states(env: Env, model: mujoco.MjModel, n: int, hold: int, seed: int):
    """``n`` (qpos, qvel, ctrl) triples of the reference model's random-action rollouts, and the
    reference state one control period later from each."""
    key = jax.random.key(seed)
    data = mujoco.MjData(model)
    substeps = round(env.dt / model.opt.timestep)
    ctrl_of = jax.jit(env._ctrl)
    starts, after = [], []
    rollout_steps = 4 * hold
    while len(starts) < n:
        key, key_start, key_actions = jax.random.split(key, 3)
        state = env.sample_valid_state(key_start)
        mujoco.mj_resetData(model, data)
        data.qpos[:], data.qvel[:] = np.asarray(state.data.qpos), np.asarray(state.data.qvel)
        data.ctrl[:] = np.asarray(state.data.ctrl)
        actions = np.asarray(jax.random.uniform(key_actions, (4, env.action_size), minval=-1.0, maxval=1.0))
        for t in range(rollout_steps):
            physics = state.data.replace(qpos=jnp.asarray(data.qpos, jnp.float32))
            data.ctrl[:] = np.asarray(ctrl_of(physics, jnp.asarray(actions[t // hold])))
            starts.append((data.qpos.copy(), data.qvel.copy(), data.ctrl.copy()))
            for _ in range(substeps):
                mujoco.mj_step(model, data)
            after.append(data.qpos.copy())
            if len(starts) == n:
                break
    return starts, np.array(after)


def candidate_steps(env: Env, starts, chunk: int = 128) -> np.ndarray:
    """qpos ``[N, nq]`` after one env step of ``env``'s physics from each start, its controls as
    given; ``chunk`` states at a time (one compile; on this project's 2-core CPU an implicitfast
    step hung at batches of 255 and more, in OpenBLAS's threads)."""
    qpos, qvel, ctrl = (np.array(x, np.float32) for x in zip(*starts, strict=True))

    def one(q, v, c):
        physics = Physics.of(env._data_template.replace(qpos=q, qvel=v, ctrl=c))

        def advance(p, _):
            return Physics.of(env._post_physics(mjx.step(env.mjx_model, env.mjx_data(p)))), None

        return jax.lax.scan(advance, physics, None, env.n_substeps)[0].qpos

    step = jax.jit(jax.vmap(one))
    n, out = len(qpos), []
    for begin in range(0, n, chunk):
        part = [np.resize(x[begin : begin + chunk], (chunk, *x.shape[1:])) for x in (qpos, qvel, ctrl)]
        out.append(np.asarray(step(*map(jnp.asarray, part)))[: min(chunk, n - begin)])
    return np.concatenate(out)


def errors(env: Env, got: np.ndarray, want: np.ndarray, start_qpos: np.ndarray) -> dict:
    out = {}
    for name, part in parts_of(env).items():
        err = np.abs(got[:, part] - want[:, part]).max(axis=1)
        moved = np.abs(want[:, part] - start_qpos[:, part]).max(axis=1)
        out[name] = {
            "mean": float(err.mean()),
            "p99": float(np.quantile(err, 0.99)),
            "max": float(err.max()),
            "moved_mean": float(moved.mean()),
            "finite": bool(np.isfinite(got).all()),
        }
    return out


# Per env (by name prefix), per part: (statistic of the per-state error, its bound). Each bound is
# small against the task's own precision: the claw's joints 5e-3 rad (1/35 of dclaw_pose's 10
# degree success tolerance), the valve 1e-3 rad (1% of dclaw_turn's 0.1 rad), the ant's torso 1 cm
# (2% of the 0.5 m goal radius). Contact makes a few states jump (a contact made or not within the
# step), so contact envs bound the mean, the contact-free pose its worst state.
TOLERANCE = {
    "antmaze": {"torso_xyz_m": ("mean", 1e-2), "joints_rad": ("mean", 1.5e-2)},
    "dclaw_pose": {"joints_rad": ("max", 5e-3)},
    "dclaw_turn": {"joints_rad": ("mean", 5e-3), "valve_rad": ("mean", 1e-3)},
    "maze2d": {"xy_m": ("max", 1e-3)},
}


def tolerance_of(env: Env) -> dict[str, tuple[str, float]]:
    return next(v for k, v in TOLERANCE.items() if env.name.startswith(k))


def within_tolerance(env: Env, errs: dict) -> dict[str, bool]:
    """Per part of ``errors``' result: whether it is inside the env's ``TOLERANCE``."""
    return {
        part: errs[part]["finite"] and errs[part][stat] <= bound
        for part, (stat, bound) in tolerance_of(env).items()
    }
