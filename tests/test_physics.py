"""Each env's physics against C MuJoCo's converged solve, within the env's stated tolerance
(``envs/fidelity.py``), and the MuJoCo Warp path against it and the JAX path (on a card, with
warp-lang: ``JAX_PLATFORMS=cuda python -m pytest -m gpu tests/test_physics.py``; conftest.py
otherwise keeps JAX on the CPU)."""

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


def test_auto_takes_the_gpu_physics_on_a_gpu_only(monkeypatch, capsys):
    """impl=auto: the env's own physics on a CPU; on a GPU its ``gpu_physics`` fills what the caller
    left unset, and MuJoCo Warp falls back to MJX's JAX path, saying so, where warp-lang is missing."""
    cpu = envs.make("dclaw_pose")
    assert (cpu.options.impl, cpu.options.substeps, cpu.options.integrator) == ("jax", 20, "euler")
    monkeypatch.setattr(envs.base.jax, "default_backend", lambda: "gpu")
    gpu = envs.make("dclaw_pose")
    assert (gpu.options.impl, gpu.options.substeps, gpu.options.integrator) == ("jax", 5, "implicitfast")
    assert gpu.dt == cpu.dt
    assert envs.make("dclaw_pose", PhysicsOptions(substeps=10)).options.substeps == 10  # the caller's wins
    monkeypatch.setattr(envs.base.importlib.util, "find_spec", lambda name: None)
    turn = envs.make("dclaw_turn")
    assert turn.options.impl == "jax"
    assert "warp-lang is not installed" in capsys.readouterr().err


@pytest.mark.parametrize(
    "options, message",
    [
        (PhysicsOptions(impl="cuda"), "physics impl 'cuda'; valid: auto, jax, warp"),
        (PhysicsOptions(integrator="rk4"), "integrator 'rk4'; valid: euler, implicitfast"),
        (PhysicsOptions(contacts="all"), "contacts 'all'; valid: default, robel_friction"),
        (PhysicsOptions(substeps=0), "physics substeps must be at least 1, got 0"),
    ],
)
def test_bad_physics_options_are_one_line_errors(options, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        envs.make("dclaw_turn", options)


def test_physics_options_parse():
    assert PhysicsOptions.parse("default") == PhysicsOptions()
    assert PhysicsOptions.parse("substeps=2,integrator=implicitfast") == PhysicsOptions(
        substeps=2, integrator="implicitfast"
    )
    with pytest.raises(ValueError, match="unknown physics option 'steps'"):
        PhysicsOptions.parse("steps=2")
    with pytest.raises(ValueError, match="needs a whole number"):
        PhysicsOptions.parse("substeps=two")


def test_options_keep_the_control_period_and_reach_the_model():
    env = envs.make("dclaw_turn", PhysicsOptions(substeps=10, integrator="implicitfast", ls_iterations=1))
    assert env.dt == pytest.approx(0.1) and env.mj_model.opt.timestep == pytest.approx(0.01)
    assert env.mj_model.opt.ls_iterations == 1 and env.options.iterations == 2
    assert env.describe()["physics"]["integrator"] == "implicitfast"
