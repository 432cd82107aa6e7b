"""dclaw: ROBEL's three-finger D'Claw in MJX, built from primitives: a pose task and a valve turn."""

from __future__ import annotations

import abc
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from envs.base import Env, EnvState, Physics, PhysicsOptions, mjx

LINK = 0.068  # metres between joints, and the distal link to the fingertip's centre
TIP_RADIUS = 0.011
LINK_RADIUS = 0.012
MOUNT_RADIUS = 0.06  # fingers' mounts from the plate's centre, 120 degrees apart
PLATE_HEIGHT = 0.30  # the plate's underside above the valve's base
LOW = np.array([-0.48, -math.pi / 3, -math.pi / 2] * 3, np.float32)  # base, middle, distal per finger
HIGH = -LOW
RESET_POSE = np.array([0.0, -math.pi / 3, math.pi / 3] * 3, np.float32)
# dclaw_pose's target, "splay": each finger turned 0.25 rad sideways, half bent out, tip tucked in.
SPLAY_POSE = np.array([0.25, -0.5, 0.9] * 3, np.float32)
MAX_JOINT_SPEED = 2 * math.pi / 3  # rad/s: how fast a position target may move away from the joint
POSE_TOLERANCE = math.radians(10.0)
VALVE_GOAL = math.pi
VALVE_TOLERANCE = 0.1
PRONG_RADIUS, PRONG_HALF_LENGTH, PRONG_OFFSET = 0.021, 0.035, 0.038
# The prongs' top lies 20 mm above the lowest a straight finger reaches (so extended fingers touch
# them) and 14 mm below the fingertips in the reset pose (so the claw at rest hovers clear).
PRONG_HEIGHT = PLATE_HEIGHT - 3 * LINK - TIP_RADIUS + 0.02 - PRONG_RADIUS


# Newton settings per task for MJX speed, against C MuJoCo's converged solve (100 iterations, 50
# line-search steps; tests/test_dclaw.py, benchmarks/RESULTS.md session 18). Under vmap MJX runs every
# allowed line-search step. pose (joint limits are the only constraints): one iteration from the
# unconstrained acceleration and one step land 150x closer to the converged answer on fingers driven
# fast into their limits than 2 warm-started iterations with 4 steps did (6.8e-6 against 1.1e-3 rad),
# as the point mass's do, for 44% fewer kernels. turn (fingertip-valve contacts): in contact the third
# and fourth step moved an env step by at most 1.1e-5 rad, its error by 0.1%; 12% fewer kernels.
SOLVER = {
    "pose": ('iterations="1" ls_iterations="1"', ' warmstart="disable"'),
    "turn": ('iterations="2" ls_iterations="2"', ""),
}
# Physics step and integrator per task: the cheapest inside each task's tolerance against C MuJoCo's
# converged solve at 0.625 ms (envs/fidelity.py; docs/environments.md has the measured errors). ROBEL
# steps 2.5 ms with Euler. pose: 2.5 ms with Euler (10 ms leaves the tolerance under Euler; 10 ms
# with implicitfast stays inside and is the GPU's choice, ``gpu_physics``: on this project's CPU
# implicitfast's LAPACK calls hung at large batches). turn: 5 ms with Euler (10 ms leaves the
# tolerance under either integrator).
TIMESTEP = {"pose": ("0.0025", "Euler"), "turn": ("0.005", "Euler")}
# robel-scenes' link masses (the boxes of chain3xh.xml moved by each joint: base, middle, distal); the
# valve's 0.48 kg is its geoms'. Fingertip and valve friction stays 1, not robel-scenes' 0.2: at 0.2
# one env step moves the valve 2.4e-3 rad (mean) from the converged solve at our 5 ms physics step and
# 1.4e-3 at ROBEL's own 2.5 ms, outside the turn's tolerance (docs/environments.md).
MASSES = (0.105, 0.105, 0.032)
FRICTION = {"default": "1 0.005 0.0001", "robel_friction": "0.2 0.005 0.0001"}  # dclaw_turn's contacts


def _finger_xml(i: int, friction: str) -> str:
    angle = 2 * math.pi * i / 3
    c, s = math.cos(angle), math.sin(angle)
    mx, my = MOUNT_RADIUS * c, MOUNT_RADIUS * s
    radial, tangential = f"{c:.6f} {s:.6f} 0", f"{-s:.6f} {c:.6f} 0"
    # Only the distal link (ending in the fingertip) touches anything: the valve's prongs and hub.
    return f"""
    <body name="finger{i}" pos="{mx:.6f} {my:.6f} {PLATE_HEIGHT}">
      <joint name="base{i}" axis="{radial}" range="{LOW[0]} {HIGH[0]}"/>
      <geom name="link{i}_0" type="capsule" size="{LINK_RADIUS}" fromto="0 0 0 0 0 {-LINK}"
            mass="{MASSES[0]}"/>
      <body pos="0 0 {-LINK}">
        <joint name="middle{i}" axis="{tangential}" range="{LOW[1]:.6f} {HIGH[1]:.6f}"/>
        <geom name="link{i}_1" type="capsule" size="{LINK_RADIUS}" fromto="0 0 0 0 0 {-LINK}"
              mass="{MASSES[1]}"/>
        <body pos="0 0 {-LINK}">
          <joint name="distal{i}" axis="{tangential}" range="{LOW[2]:.6f} {HIGH[2]:.6f}"/>
          <geom name="tip{i}" type="capsule" size="{TIP_RADIUS}" fromto="0 0 0 0 0 {-LINK}"
                mass="{MASSES[2]}" contype="1" conaffinity="0" friction="{friction}" rgba="0.9 0.3 0.2 1"/>
        </body>
      </body>
    </body>"""


def claw_xml(valve: bool, contacts: str = "default") -> str:
    """MJCF of the claw (and the valve for the turn task).

    Fingers: a base (abduction) hinge about the radial axis, then middle and distal flexion hinges
    about the tangential axis (positive bends the finger towards the centre); links of 0.068 m,
    0.105, 0.105 and 0.032 kg (``MASSES``); joint damping 0.1, armature 0.001; position actuators
    with kp 2 on every joint. Valve: one vertical hinge with damping 0.1, three horizontal prong
    capsules (radius 0.021 m, half-length 0.035 m) 120 degrees apart centred 0.038 m from the axis,
    and a hub: 0.48 kg. Contacts only between the fingertip links and the valve (no self-collision,
    no floor), friction 1, or robel-scenes' 0.2 with ``contacts="robel_friction"`` (``FRICTION``).
    Physics step and integrator per task (``TIMESTEP``), Euler damping off, Newton settings per
    task (``SOLVER``).
    """
    fingers = "".join(_finger_xml(i, FRICTION[contacts]) for i in range(3))
    friction = FRICTION[contacts]
    actuators = "\n".join(
        f'    <position joint="{name}{i}" kp="2" ctrllimited="true" ctrlrange="{LOW[j]:.6f} {HIGH[j]:.6f}"/>'
        for i in range(3)
        for j, name in enumerate(("base", "middle", "distal"))
    )
    valve_xml = ""
    if valve:
        prongs = "\n".join(
            f'        <geom name="prong{k}" type="capsule" size="{PRONG_RADIUS} {PRONG_HALF_LENGTH}"'
            f' pos="{PRONG_OFFSET * math.cos(a):.6f} {PRONG_OFFSET * math.sin(a):.6f} 0"'
            f' zaxis="{math.cos(a):.6f} {math.sin(a):.6f} 0" mass="0.14" conaffinity="1"'
            f' friction="{friction}"'
            f' rgba="{"0.2 0.5 0.9 1" if k == 0 else "0.6 0.6 0.6 1"}"/>'
            for k, a in enumerate(2 * math.pi * k / 3 for k in range(3))
        )
        valve_xml = f"""
    <body name="valve" pos="0 0 {PRONG_HEIGHT:.6f}">
      <joint name="valve" axis="0 0 1" limited="false" damping="0.1" armature="0.001"/>
      <geom name="hub" type="capsule" size="0.015 0.01" mass="0.06" conaffinity="1" friction="{friction}"
            rgba="0.6 0.6 0.6 1"/>
{prongs}
    </body>"""
    task = "turn" if valve else "pose"
    solver, warmstart = SOLVER[task]
    timestep, integrator = TIMESTEP[task]
    return f"""
<mujoco model="dclaw">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep}" integrator="{integrator}" {solver}>
    <flag eulerdamp="disable"{warmstart}/>
  </option>
  <default>
    <joint damping="0.1" armature="0.001" limited="true"/>
    <geom contype="0" conaffinity="0" condim="3" friction="1 0.005 0.0001" mass="0.1"
          rgba="0.3 0.3 0.3 1"/>
  </default>
  <worldbody>
    <light pos="0 0 1" dir="0 0 -1"/>
    <geom name="plate" type="cylinder" size="0.09 0.005" pos="0 0 {PLATE_HEIGHT + 0.005}"
          rgba="0.2 0.2 0.2 1"/>
{fingers}
{valve_xml}
  </worldbody>
  <actuator>
{actuators}
  </actuator>
</mujoco>
"""


def wrap(angle: jax.Array) -> jax.Array:
    """An angle in [-pi, pi)."""
    return (angle + jnp.pi) % (2 * jnp.pi) - jnp.pi


class _Claw(Env):
    """What both D'Claw tasks share: the action mapping, the rate limit, and the last action as
    part of the observation (the only place it is kept)."""

    action_size = 9
    n_claw = 9  # claw joints come first in qpos

    def _ctrl(self, data: Physics, action: jax.Array) -> jax.Array:
        """Joint targets: the action mapped from [-1, 1] to each joint's range, clipped to it,
        then kept within MAX_JOINT_SPEED x dt of the joint's current position."""
        low, high = jnp.asarray(LOW), jnp.asarray(HIGH)
        target = low + (jnp.clip(action, -1.0, 1.0) + 1.0) * 0.5 * (high - low)
        q = data.qpos[: self.n_claw]
        reach = MAX_JOINT_SPEED * self.dt
        return jnp.clip(jnp.clip(target, q - reach, q + reach), low, high)

    def _observe(self, data: mjx.Data) -> jax.Array:
        return self._observe_after(data, jnp.zeros(self.action_size, jnp.float32))

    @abc.abstractmethod
    def _observe_after(self, data: mjx.Data, action: jax.Array) -> jax.Array:
        """The observation of ``data`` after ``action`` (the last action is part of it)."""

    def claw_state(self, claw_qpos: jax.Array, valve_angle: jax.Array | None = None) -> EnvState:
        """The claw at rest at ``claw_qpos`` (and the valve at ``valve_angle``), targets on the pose."""
        qpos = claw_qpos if valve_angle is None else jnp.concatenate([claw_qpos, valve_angle[None]])
        state = self.set_state(qpos.astype(jnp.float32), jnp.zeros(self.mj_model.nv, jnp.float32))
        return state.replace(data=state.data.replace(ctrl=claw_qpos.astype(jnp.float32)))

    def _mean_error(self, state: EnvState, pose: jax.Array) -> jax.Array:
        """Mean absolute error of the claw's joints (the observation's first entries) to ``pose``."""
        return jnp.mean(jnp.abs(state.obs[..., : self.n_claw] - pose), axis=-1)

    def at_reset_pose(self, state: EnvState) -> jax.Array:
        return self._mean_error(state, jnp.asarray(RESET_POSE)) < POSE_TOLERANCE

    def render_camera(self) -> mujoco.MjvCamera:
        camera = mujoco.MjvCamera()
        camera.lookat[:] = (0.0, 0.0, PRONG_HEIGHT + 0.08)
        camera.distance, camera.elevation, camera.azimuth = 0.55, -35.0, 90.0
        return camera


class DClawPose(_Claw):
    """dclaw_pose: move the claw's nine joints to a fixed target pose (ROBEL's DClawPoseFixed-v0).

    Target: the "splay" pose, per finger (base, middle, distal) = (0.25, -0.5, 0.9) rad.
    Observation ``[27]``: joint positions (9, rad; finger by finger: base, middle, distal), the
      last action (9), and the position error target - q (9, rad).
    Action ``[9]``: normalised joint targets in [-1, 1], mapped to the joint ranges (base +-0.48,
      middle +-pi/3, distal +-pi/2 rad), clipped to them, and moved at most 2*pi/3 rad/s x 0.05 s
      from the current position (ROBEL's rate limit); position actuators with kp 2 track them.
    Reward: 1.0 on every step whose resulting state is a ``success``, else 0.0. ``success``: mean
      absolute joint error below 10 degrees. Nothing terminates: in training a trial runs its
      T_forward steps and succeeds if the claw is at the pose at its last step; in evaluation an
      episode ends at the first success.
    Time step: 0.05 s (20 physics steps of 2.5 ms; on a GPU 5 of 10 ms, implicitfast). Episode
      horizon: 80 steps.
    ``sample_valid_state``: joint positions uniform in range, the middle joints bending outward
      only ([-pi/3, 0]), at rest; last action zero. ``sample_initial_state``: ROBEL's reset pose
      (0, -pi/3, pi/3) per finger, at rest (no noise). ``in_initial_region``: mean absolute error
      to the reset pose below 10 degrees. ``goal_distance``: mean absolute error to the target, rad.
    State: ``EnvState.data`` (``Physics``, the integration state; qpos [9], qvel [9], ctrl the
      joint targets) and ``EnvState.obs``. No contacts. The env never resets itself.
    """

    name = "dclaw_pose"
    observation_size = 27
    max_episode_steps = 80
    n_substeps = 20
    gpu_physics = PhysicsOptions(substeps=5, integrator="implicitfast")  # 1.8x faster (RESULTS.md)

    def __init__(self, options: PhysicsOptions | None = None):
        super().__init__(claw_xml(valve=False), options)
        self.target = jnp.asarray(SPLAY_POSE)

    def _observe_after(self, data: mjx.Data, last_action: jax.Array) -> jax.Array:
        q = data.qpos[:9]
        return jnp.concatenate([q, last_action, self.target - q]).astype(jnp.float32)

    def success(self, state: EnvState) -> jax.Array:
        return self._mean_error(state, self.target) < POSE_TOLERANCE

    def goal_distance(self, state: EnvState) -> jax.Array:
        """Mean absolute joint error from the target pose, rad."""
        return self._mean_error(state, self.target)

    def in_initial_region(self, state: EnvState) -> jax.Array:
        return self.at_reset_pose(state)

    def sample_valid_state(self, key: jax.Array) -> EnvState:
        low = jnp.asarray(LOW).at[1::3].set(-math.pi / 3)
        high = jnp.asarray(HIGH).at[1::3].set(0.0)
        return self.claw_state(jax.random.uniform(key, (9,), minval=low, maxval=high))

    def sample_initial_state(self, key: jax.Array) -> EnvState:
        return self.claw_state(jnp.asarray(RESET_POSE))

    def probe_states(self, resolution: int = 24) -> tuple[EnvState, dict]:
        """All fingers alike at base 0, over a grid of (middle, distal) angles (curriculum figure)."""
        xs = np.linspace(-math.pi / 3, 0.0, resolution, dtype=np.float32)
        ys = np.linspace(-math.pi / 2, math.pi / 2, resolution, dtype=np.float32)
        xx, yy = np.meshgrid(xs, ys)
        finger = np.stack([np.zeros_like(xx), xx, yy], axis=-1).reshape(-1, 3)
        poses = jnp.asarray(np.tile(finger, (1, 3)))
        grid = {
            "x": xs,
            "y": ys,
            "free": np.ones(xx.shape, bool),
            "x_label": "middle joints (rad)",
            "y_label": "distal joints (rad)",
        }
        return jax.vmap(self.claw_state)(poses), grid


class DClawTurn(_Claw):
    """dclaw_turn: turn a three-prong valve to pi (ROBEL's DClawTurnFixed-v0, from the paper's start).

    Observation ``[21]``: claw joint positions (9, rad), cos and sin of the valve angle, the last
      action (9), and the wrapped angle error wrap(pi - valve angle) (rad).
    Action ``[9]``: as dclaw_pose, with the rate limit over 0.1 s.
    Reward: 1.0 on every step whose resulting state is a ``success``, else 0.0. ``success``:
      |wrapped error| below 0.1 rad. Nothing terminates: in training a trial runs its T_forward
      steps and succeeds if the valve is at the target at its last step; in evaluation an episode
      ends at the first success.
    Time step: 0.1 s (20 physics steps of 5 ms; on a GPU through MuJoCo Warp). Episode horizon:
      40 steps.
    ``sample_valid_state``: valve angle uniform in [-pi, pi), the claw at its reset pose, at rest.
      ``sample_initial_state`` with ``initial="any"`` (the default, the paper's "from randomly
      initialized orientations"): as ``sample_valid_state``; ``in_initial_region``: the claw's mean
      absolute error to the reset pose below 10 degrees, the valve anywhere. With
      ``initial="zero"`` (ROBEL's DClawTurnFixed-v0, ``dclaw_turn_robel_start``): valve at 0, claw
      at the reset pose; ``in_initial_region``: the valve within 0.1 rad of 0. ``goal_distance``:
      the valve's angle from its goal, rad.
    Contacts: the fingertip links against the prongs and hub only. State: ``EnvState.data``
      (qpos [10]: claw joints then the valve angle, unwrapped; qvel [10]) and ``EnvState.obs``.
      The env never resets itself.
    """

    name = "dclaw_turn"
    observation_size = 21
    max_episode_steps = 40
    n_substeps = 20
    max_contacts = 24
    max_constraints = 128
    contacts = tuple(FRICTION)
    gpu_physics = PhysicsOptions(impl="warp")  # MuJoCo Warp: 1.3x faster (benchmarks/RESULTS.md)

    def __init__(self, options: PhysicsOptions | None = None, initial: str = "any", name: str = "dclaw_turn"):
        if initial not in ("zero", "any"):
            raise ValueError(f"initial must be 'zero' or 'any', not {initial!r}")
        super().__init__(claw_xml(valve=True, contacts=self._chosen_contacts(options)), options)
        self.initial, self.name = initial, name

    def valve_angle(self, state: EnvState) -> jax.Array:
        return jnp.arctan2(state.obs[..., 10], state.obs[..., 9])

    def _observe_after(self, data: mjx.Data, last_action: jax.Array) -> jax.Array:
        angle = data.qpos[9]
        error = wrap(VALVE_GOAL - angle)
        return jnp.concatenate(
            [data.qpos[:9], jnp.stack([jnp.cos(angle), jnp.sin(angle)]), last_action, error[None]]
        ).astype(jnp.float32)

    def success(self, state: EnvState) -> jax.Array:
        return jnp.abs(state.obs[..., 20]) < VALVE_TOLERANCE

    def goal_distance(self, state: EnvState) -> jax.Array:
        """The valve's angle from its goal, rad (in [0, pi])."""
        return jnp.abs(state.obs[..., 20])

    def in_initial_region(self, state: EnvState) -> jax.Array:
        if self.initial == "any":
            return self.at_reset_pose(state)
        return jnp.abs(wrap(self.valve_angle(state))) < VALVE_TOLERANCE

    def sample_valid_state(self, key: jax.Array) -> EnvState:
        angle = jax.random.uniform(key, (), minval=-math.pi, maxval=math.pi)
        return self.claw_state(jnp.asarray(RESET_POSE), angle)

    def sample_initial_state(self, key: jax.Array) -> EnvState:
        if self.initial == "any":
            return self.sample_valid_state(key)
        return self.claw_state(jnp.asarray(RESET_POSE), jnp.float32(0.0))

    def probe_states(self, resolution: int = 36) -> tuple[EnvState, dict]:
        """Valve angle against how far the fingers are lowered (middle m, distal -m, base 0)."""
        xs = np.linspace(-math.pi, math.pi, resolution, endpoint=False, dtype=np.float32)
        ys = np.linspace(-math.pi / 3, 0.0, 12, dtype=np.float32)
        xx, yy = np.meshgrid(xs, ys)
        finger = np.stack([np.zeros_like(yy), yy, -yy], axis=-1).reshape(-1, 3)
        poses, angles = jnp.asarray(np.tile(finger, (1, 3))), jnp.asarray(xx.reshape(-1))
        grid = {
            "x": xs,
            "y": ys,
            "free": np.ones(xx.shape, bool),
            "x_label": "valve angle (rad)",
            "y_label": "middle joints (rad), distal = -middle",
        }
        return jax.vmap(self.claw_state)(poses, angles), grid
