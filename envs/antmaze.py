"""antmaze: D4RL's ant in a maze of 4 m cells, written for MJX."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from envs.base import EnvState, PhysicsOptions, mjx
from envs.maze import Maze
from envs.maze_task import SUCCESS_RADIUS, MazeTask

CELL_SIZE = 4.0
WALL_HALF_HEIGHT = 1.0  # D4RL: maze_height 0.5 x scaling 4 = 2 m walls
CELL_NOISE = 0.25  # metres, per xy coordinate
JOINT_NOISE = 0.1  # radians per hinge, and per quaternion component before normalising
STAND_HEIGHT = 0.6  # torso height of a fresh state; it settles onto its legs within a few steps
GEAR = 30.0  # N m of torque at |action| = 1
MAX_SPEED = 100.0  # |qvel| above this (m/s or rad/s) is an exploded state, treated like NaN
# One line-search step where brax allows four: under vmap MJX runs every allowed one, and against C
# MuJoCo's converged solve the other three changed a physics or env step's mean error by under 0.3%
# (800 states of random walking, 72% in contact; tests/test_antmaze.py, RESULTS.md session 18).
SOLVER = 'iterations="1" ls_iterations="1"'
# Hinge angles of the standing pose (D4RL's init_qpos): hip, ankle for legs 1 to 4.
STAND_JOINTS = (0.0, 1.0, 0.0, -1.0, 0.0, -1.0, 0.0, 1.0)

_LEGS = (  # name, direction of the leg in the torso frame (x, y), ankle axis, ankle range (deg)
    ("front_left", (1, 1), "-1 1 0", "30 70"),
    ("front_right", (-1, 1), "1 1 0", "-70 -30"),
    ("back_left", (-1, -1), "-1 1 0", "-70 -30"),
    ("back_right", (1, -1), "1 1 0", "30 70"),
)


# Collision bits: the floor has both, walls only WALL_BIT, so a geom of contype FLOOR_BIT touches the
# floor alone and one of FLOOR_BIT | WALL_BIT touches floor and walls.
FLOOR_BIT, WALL_BIT = 1, 2
CONTACTS = {  # name: the feet's contype (the torso touches floor and walls in both)
    "feet_walls": FLOOR_BIT | WALL_BIT,
    "torso_walls": FLOOR_BIT,
}


def _leg_xml(
    index: int, name: str, direction: tuple[int, int], ankle_axis: str, ankle_range: str, feet: int
) -> str:
    dx, dy = 0.2 * direction[0], 0.2 * direction[1]
    # Upper segments touch nothing (contype 0); the torso and the lower legs (feet) touch the floor
    # and (by ``contacts``) the walls. The upper segments lie within 0.6 m of the torso's centre, so
    # nothing can pass a 4 m wall without a foot or the torso touching it.
    return f"""
      <body name="{name}_leg" pos="0 0 0">
        <geom name="{name}_aux" type="capsule" size="0.08" fromto="0 0 0 {dx} {dy} 0"/>
        <body name="{name}_hip_body" pos="{dx} {dy} 0">
          <joint name="hip_{index}" type="hinge" axis="0 0 1" range="-30 30"/>
          <geom name="{name}_thigh" type="capsule" size="0.08" fromto="0 0 0 {dx} {dy} 0"/>
          <body name="{name}_ankle_body" pos="{dx} {dy} 0">
            <joint name="ankle_{index}" type="hinge" axis="{ankle_axis}" range="{ankle_range}"/>
            <geom name="{name}_foot" type="capsule" size="0.08" fromto="0 0 0 {2 * dx} {2 * dy} 0"
                  contype="{feet}" conaffinity="0"/>
          </body>
        </body>
      </body>"""


def _walls_xml(maze: Maze) -> str:
    """The maze's wall boxes, 2 m tall, touched by what has WALL_BIT in its contype."""
    return "\n".join(
        f'    <geom name="wall{i}" type="box" pos="{cx:.4f} {cy:.4f} {WALL_HALF_HEIGHT}"'
        f' size="{hx:.4f} {hy:.4f} {WALL_HALF_HEIGHT}" contype="0" conaffinity="{WALL_BIT}"'
        ' rgba="0.7 0.5 0.3 1"/>'
        for i, ((cx, cy), (hx, hy)) in enumerate(maze.wall_boxes())
    )


def ant_maze_xml(maze: Maze, visuals: bool = False, contacts: str = "feet_walls") -> str:
    """MJCF of D4RL's ant (gym's ant body: sphere torso of radius 0.25, four legs of capsules of
    radius 0.08, hips +-30 degrees, ankles 30 to 70 degrees, joint armature 1 and damping 1, density
    5) with torque motors of up to 30 N m (D4RL's ant declares ctrlrange +-30 with unit gear; here
    gear 30 on a control in [-1, 1]), on a floor, among the maze's walls (4 m cells, 2 m tall).
    Gym's and brax's gear 150 makes uniform random actions flip the ant within seconds (82% of
    steps on its back over 20 s, measured); at 30 N m none did.

    For MJX speed, as brax's MJX ant: Newton with one warm-started iteration, Euler damping off,
    0.01 s physics steps, and one line-search step (``SOLVER``); contacts only between the torso and
    feet and the floor and walls, and per geom-type group only the 4 nearest candidate pairs
    (``max_geom_pairs``); no contact margin (MJX ignores it on box pairs, so C MuJoCo would
    differ). ``visuals`` adds the goal region as a translucent disc (rendering only). ``contacts``
    names which bodies touch the walls (``CONTACTS``).
    """
    feet = CONTACTS[contacts]
    walls = _walls_xml(maze)
    (cx, cy), (hx, hy) = maze.extent()
    goal = ""
    if visuals:
        gx, gy = maze.goal_xy
        goal = (
            f'    <geom name="goal" type="cylinder" pos="{gx} {gy} 0.01" size="{SUCCESS_RADIUS} 0.005"'
            ' contype="0" conaffinity="0" rgba="0.2 0.8 0.2 0.6"/>'
        )
    legs = "".join(_leg_xml(i + 1, *leg, feet=feet) for i, leg in enumerate(_LEGS))
    motors = "\n".join(
        f'    <motor joint="{kind}_{i}" gear="{GEAR}" ctrllimited="true" ctrlrange="-1 1"/>'
        for i in range(1, 5)
        for kind in ("hip", "ankle")
    )
    return f"""
<mujoco model="antmaze">
  <compiler angle="degree" inertiafromgeom="true"/>
  <option timestep="0.01" {SOLVER}>
    <flag eulerdamp="disable"/>
  </option>
  <custom>
    <numeric name="max_geom_pairs" data="4"/>
  </custom>
  <default>
    <joint limited="true" armature="1" damping="1"/>
    <geom contype="0" conaffinity="0" condim="3" friction="1 0.5 0.5" margin="0" density="5"
          rgba="0.8 0.6 0.4 1"/>
  </default>
  <worldbody>
    <light directional="true" pos="{cx} {cy} 20" dir="0 0 -1" diffuse="0.8 0.8 0.8"/>
    <geom name="floor" type="plane" pos="{cx} {cy} 0" size="{hx} {hy} 0.1"
          conaffinity="{FLOOR_BIT | WALL_BIT}" rgba="0.8 0.9 0.8 1"/>
{walls}
{goal}
    <body name="torso" pos="0 0 0.75">
      <freejoint name="root"/>
      <geom name="torso" type="sphere" size="0.25" contype="{FLOOR_BIT | WALL_BIT}" conaffinity="0"
            rgba="0.3 0.9 0.5 1"/>
{legs}
    </body>
  </worldbody>
  <actuator>
{motors}
  </actuator>
</mujoco>
"""


class AntMaze(MazeTask):
    """An ant (eight actuated joints) that must reach the goal cell of a maze of 4 m cells.

    Observation ``[29]``: qpos[:15] (torso x, y, z in metres, torso orientation quaternion
      (w, x, y, z), then the hip and ankle angles of the four legs in radians) and qvel[:14] (torso
      linear and angular velocity, then the eight joint velocities), as D4RL's antmaze.
    Action ``[8]``: torques in [-1, 1] (x 30 N m) on hip 1, ankle 1, ..., hip 4, ankle 4; values
      outside are clipped.
    Reward: 1.0 on every step whose resulting state is a ``success``, else 0.0 (sparse).
      ``success``: the torso's (x, y) is within 0.5 m of the goal cell's centre. Nothing
      terminates: in training a trial runs its T_forward steps and succeeds if its last state is a
      success; in evaluation an episode ends at the first success.
    Time step: 0.05 s per env step (5 physics steps of 0.01 s), brax's ant: MJX's one-iteration
      Newton solver is tuned and tested at 0.01 s, and D4RL's 0.02 s RK4 step has no counterpart
      in MJX's solver settings that stays stable under contact. Episode horizon: 2,000 steps
      (100 s of simulated time).
    ``sample_valid_state``: a uniformly chosen free cell (goal included) plus U(-0.25, 0.25) m per
      xy coordinate; the torso at 0.6 m, upright (identity quaternion plus U(-0.1, 0.1) per
      component, normalised); hinges at the standing pose plus U(-0.1, 0.1) rad; zero velocity.
      The ant drops onto its feet within a few steps.
    ``sample_initial_state``: the same around the free cell farthest from the goal by path length
      (first in reading order on ties). ``reset`` is the same distribution. ``in_initial_region``:
      the torso within 0.5 m of that cell's centre (LNT's reset goal). ``goal_distance``: shortest-path
      cells from the goal cell to the cell nearest the torso.
    Hazards: ``flipped`` is true while the torso's up axis points below the horizon (the ant is on
      its back and can rarely right itself); it is only a diagnostic (``env/flipped``), since a
      flipped ant fails its trial and the curriculum resets it. ``is_finite`` is false for NaN or
      inf, and for any |qvel| above 100 (an exploded simulation): the trainer resets such a state
      and counts it apart from manual resets.
    State: ``EnvState.data`` (``Physics``, the integration state; qpos [15], qvel [14]) and
      ``EnvState.obs``. The env never resets itself.
    """

    name = "antmaze"
    observation_size = 29
    action_size = 8
    max_episode_steps = 2000
    n_substeps = 5
    contacts = tuple(CONTACTS)
    max_contacts = 32
    max_constraints = 160

    camera_distance = 2.2
    camera_elevation = -75.0  # slightly tilted, so the legs show
    probe_resolution = 0.4

    def __init__(
        self, layout: str | tuple[str, ...], name: str | None = None, options: PhysicsOptions | None = None
    ):
        model_xml = functools.partial(ant_maze_xml, contacts=self._chosen_contacts(options))
        super().__init__("antmaze", layout, scale=CELL_SIZE, model_xml=model_xml, name=name, options=options)

    def _observe(self, data: mjx.Data) -> jax.Array:
        return jnp.concatenate([data.qpos[:15], data.qvel[:14]]).astype(jnp.float32)

    def is_finite(self, state: EnvState) -> jax.Array:
        return super().is_finite(state) & jnp.all(jnp.abs(state.data.qvel) <= MAX_SPEED)

    def flipped(self, state: EnvState) -> jax.Array:
        """True where the torso's up axis points downward: the z component of R e_z,
        (w^2 + z^2 - x^2 - y^2) / |q|^2, is negative."""
        w, x, y, z = (state.obs[..., 3 + i] for i in range(4))
        return w * w + z * z - x * x - y * y < 0.0

    def diagnostics(self, state: EnvState) -> dict[str, jax.Array]:
        return {"flipped": self.flipped(state)}

    def _at(self, xy: jax.Array, quat: jax.Array, joints: jax.Array) -> EnvState:
        """The ant at rest with its torso at STAND_HEIGHT above ``xy``."""
        qpos = jnp.concatenate([xy, jnp.array([STAND_HEIGHT]), quat, joints]).astype(jnp.float32)
        return self.set_state(qpos, jnp.zeros(14, jnp.float32))

    def at_rest(self, xy: jax.Array) -> EnvState:
        """The ant at rest in its standing pose (no noise) with its torso above ``xy``."""
        return self._at(xy, jnp.array([1.0, 0.0, 0.0, 0.0]), jnp.asarray(STAND_JOINTS))

    def _standing_at(self, xy: jax.Array, key: jax.Array) -> EnvState:
        """The standing pose above ``xy`` with orientation and joint noise."""
        key_quat, key_joints = jax.random.split(key)
        quat = jnp.array([1.0, 0.0, 0.0, 0.0]) + jax.random.uniform(
            key_quat, (4,), minval=-JOINT_NOISE, maxval=JOINT_NOISE
        )
        joints = jnp.asarray(STAND_JOINTS) + jax.random.uniform(
            key_joints, (8,), minval=-JOINT_NOISE, maxval=JOINT_NOISE
        )
        return self._at(xy, quat / jnp.linalg.norm(quat), joints)

    def sample_valid_state(self, key: jax.Array) -> EnvState:
        key_xy, key_body = jax.random.split(key)
        return self._standing_at(self.maze.sample_free_xy(key_xy, CELL_NOISE), key_body)

    def sample_initial_state(self, key: jax.Array) -> EnvState:
        key_xy, key_body = jax.random.split(key)
        noise = jax.random.uniform(key_xy, (2,), minval=-CELL_NOISE, maxval=CELL_NOISE)
        return self._standing_at(self.initial_xy + noise, key_body)
