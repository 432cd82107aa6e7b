"""Each env's physics against C MuJoCo's converged solve, within the env's stated tolerance
(``envs/fidelity.py``), and the MuJoCo Warp path against it and the JAX path."""

import numpy as np
import pytest

import envs
from envs import fidelity
from envs.base import PhysicsOptions

STATES = 64
CONTACT_ENVS = ["antmaze_4way", "dclaw_turn"]


def _recorded(name: str):
    env = envs.make(name)
    model = fidelity.reference_model(env)
    starts, want = fidelity.record_states(env, model, STATES, hold=5, seed=1)
    return env, starts, want, np.array([s[0] for s in starts])


def _check(env, starts, want, start_qpos):
    errs = fidelity.errors(env, fidelity.candidate_steps(env, starts), want, start_qpos)
    inside = fidelity.within_tolerance(env, errs)
    assert all(inside.values()), {part: errs[part] for part, ok in inside.items() if not ok}
    return errs


def test_pose_within_tolerance_of_converged_c_mujoco():
    _check(*_recorded("dclaw_pose"))


@pytest.mark.slow
@pytest.mark.parametrize("name", CONTACT_ENVS)
def test_contact_envs_within_tolerance_of_converged_c_mujoco(name):
    _check(*_recorded(name))


def test_tolerance_rejects_a_physics_step_far_from_the_reference():
    """The check can fail: one substep where the claw takes 20 leaves the tolerance."""
    env, starts, want, start_qpos = _recorded("dclaw_pose")
    coarse = envs.make("dclaw_pose", PhysicsOptions(substeps=1))
    errs = fidelity.errors(coarse, fidelity.candidate_steps(coarse, starts), want, start_qpos)
    assert not all(fidelity.within_tolerance(coarse, errs).values())


@pytest.mark.gpu
@pytest.mark.parametrize("name", ["antmaze_4way", "dclaw_pose", "dclaw_turn"])
def test_warp_path_within_tolerance_and_near_the_jax_path(name):
    env, starts, want, start_qpos = _recorded(name)
    warp = envs.make(name, PhysicsOptions(impl="warp"))
    _check(warp, starts, want, start_qpos)
    apart = fidelity.errors(
        env, fidelity.candidate_steps(warp, starts), fidelity.candidate_steps(env, starts), start_qpos
    )
    for part, (stat, bound) in fidelity.tolerance_of(env).items():
        assert apart[part][stat] <= bound, (part, apart[part])
