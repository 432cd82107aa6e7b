"""D'Claw: holding the reset pose, the rate limit, a scripted valve turn, long random runs (its
contract: test_env_contract.py)."""

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from physics import converged_steps, mjx_steps, record

import envs
from envs.dclaw import HIGH, LOW, MAX_JOINT_SPEED, RESET_POSE, SPLAY_POSE

POSE = envs.make("dclaw_pose")
TURN = envs.make("dclaw_turn")


def action_for(pose):
    """The normalised action whose target is ``pose``."""
    return jnp.asarray(2.0 * (np.asarray(pose) - LOW) / (HIGH - LOW) - 1.0)


def run(env, state, actions):
    """Step through ``actions`` ``[T, 9]``; observations ``[T, obs]`` and joint targets ``[T, 9]``."""

    def body(s, a):
        s = env.step(s, a)
        return s, (s.obs, s.data.ctrl[:9], s.data.qpos)

    return jax.lax.scan(body, state, actions)


run_pose = jax.jit(lambda s, a: run(POSE, s, a))
run_turn = jax.jit(lambda s, a: run(TURN, s, a))


@pytest.mark.parametrize("env", [POSE, TURN], ids=["pose", "turn"])
def test_the_task_starts_at_rest_in_the_reset_pose(env):
    state = env.reset(jax.random.PRNGKey(0))
    np.testing.assert_allclose(state.obs[:9], RESET_POSE, atol=1e-6)
    assert not bool(env.success(state)) and bool(env.in_initial_region(state))


def test_the_turn_starts_the_valve_anywhere_and_counts_only_the_claw_as_home():
    """dclaw_turn: the paper's "from randomly initialized orientations"; dclaw_turn_robel_start keeps
    ROBEL's valve at 0. Both are the same task from the same valid states."""
    robel = envs.make("dclaw_turn_robel_start")
    keys = jax.random.split(jax.random.PRNGKey(3), 2000)
    starts = jax.vmap(TURN.sample_initial_state)(keys)
    angles = np.asarray(TURN.valve_angle(starts))
    assert np.histogram(angles, bins=4, range=(-math.pi, math.pi))[0].min() > 400  # uniform quarters
    np.testing.assert_allclose(starts.obs[:, :9], np.broadcast_to(RESET_POSE, (2000, 9)), atol=1e-6)
    assert bool(TURN.in_initial_region(starts).all())  # the valve's angle is not part of home
    assert float(robel.in_initial_region(starts).mean()) < 0.1  # where ROBEL's start asks for the valve at 0
    robel_starts = jax.vmap(robel.sample_initial_state)(keys)
    np.testing.assert_allclose(robel.valve_angle(robel_starts), 0.0, atol=1e-6)
    bent = TURN.claw_state(jnp.asarray(RESET_POSE) + math.radians(11), jnp.float32(0.0))
    assert not bool(TURN.in_initial_region(bent)) and bool(robel.in_initial_region(bent))
    valid = jax.vmap(TURN.sample_valid_state)(keys)
    np.testing.assert_array_equal(valid.obs, jax.vmap(robel.sample_valid_state)(keys).obs)
    with pytest.raises(ValueError, match="initial must be"):
        envs.dclaw.DClawTurn(initial="random")


def test_pose_valid_states_and_success():
    valid = jax.vmap(POSE.sample_valid_state)(jax.random.split(jax.random.PRNGKey(2), 2000))
    q = np.asarray(valid.obs[:, :9])
    assert (q >= LOW - 1e-6).all() and (q <= HIGH + 1e-6).all()
    assert (q[:, 1::3] <= 0).all() and q[:, 1::3].min() < -0.9  # middle joints bend outward only
    assert q[:, 0::3].min() < -0.4 and q[:, 2::3].max() > 1.4  # the whole range is used
    target = POSE.claw_state(jnp.asarray(SPLAY_POSE))
    near = POSE.claw_state(jnp.asarray(SPLAY_POSE) + math.radians(9))
    far = POSE.claw_state(jnp.asarray(SPLAY_POSE) + math.radians(11))
    assert bool(POSE.success(target)) and bool(POSE.success(near)) and not bool(POSE.success(far))
    np.testing.assert_allclose(target.obs[18:], 0.0, atol=1e-6)  # the position error


def test_claw_holds_its_reset_pose_and_the_rate_limit_holds():
    state = POSE.reset(jax.random.PRNGKey(0))
    hold = jnp.tile(action_for(RESET_POSE), (40, 1))
    _, (obs, _, _) = run_pose(state, hold)
    assert np.abs(np.asarray(obs[:, :9]) - RESET_POSE).max() < math.radians(3)  # 2 s of holding
    np.testing.assert_allclose(obs[-1, 9:18], hold[-1], atol=1e-6)  # the last action is observed
    # Jump to the far end of every range: targets may move only 2*pi/3 rad/s x 0.05 s per step.
    _, (obs, targets, _) = run_pose(state, jnp.ones((40, 9)))
    assert np.isfinite(np.asarray(obs)).all()
    q_before = np.concatenate([RESET_POSE[None], np.asarray(obs[:-1, :9])])
    assert (np.abs(np.asarray(targets) - q_before) <= MAX_JOINT_SPEED * POSE.dt + 1e-5).all()
    assert np.abs(np.asarray(obs[-1, :9]) - HIGH).max() < 0.15  # and it gets there


def test_a_scripted_sequence_turns_the_valve():
    # Each cycle: lift with the fingers swung back, lower them bent inwards (tips near the axis,
    # among the prongs), sweep them sideways, lift again.
    lift_back = action_for([-0.45, -math.pi / 3, math.pi / 3] * 3)
    lower = action_for([-0.45, 0.5, -0.5] * 3)
    sweep = action_for([0.45, 0.5, -0.5] * 3)
    lift = action_for([0.45, -math.pi / 3, math.pi / 3] * 3)
    cycle = jnp.concatenate([jnp.tile(a, (6, 1)) for a in (lift_back, lower, sweep, sweep, lift)])
    state = TURN.claw_state(jnp.asarray(RESET_POSE), jnp.float32(0.0))  # ROBEL's start, pi from the goal
    _, (_, _, qpos) = run_turn(state, jnp.tile(cycle, (3, 1)))  # 90 steps, 9 s
    assert np.isfinite(np.asarray(qpos)).all()
    turned = float(qpos[-1, 9] - qpos[0, 9])
    assert turned > math.pi / 2  # fingers and prongs really touch
    assert bool(TURN.success(TURN.claw_state(jnp.asarray(RESET_POSE), jnp.float32(math.pi - 0.05))))


def test_the_pose_solver_lands_on_the_converged_answer_at_the_joint_limits():
    """The pose task's only constraints are joint limits: one Newton iteration from the
    unconstrained acceleration (no warm start) with one line-search step lands on C MuJoCo's
    converged solve (100 iterations, 50 line-search steps) with the fingers driven fast into
    their limits (2 warm-started iterations with 4 steps missed by 1e-3 rad on average)."""
    solver = 'iterations="1" ls_iterations="1"'
    assert solver in POSE.xml and 'warmstart="disable"' in POSE.xml
    rng = np.random.default_rng(0)
    n, steps = 16, 40
    towards = rng.choice([-1.0, 1.0], (n, 9))
    qpos = np.where(towards > 0, HIGH - 0.02, LOW + 0.02)
    qvel = towards * rng.uniform(2.0, 8.0, (n, 9))
    ctrl = np.where(towards > 0, HIGH, LOW)
    states = [(qpos[i], qvel[i], ctrl[i], np.zeros(9)) for i in range(n)]
    data, limited = mujoco.MjData(POSE.mj_model), 0
    for i in range(n):
        data.qpos[:], data.qvel[:], data.ctrl[:] = qpos[i], qvel[i], ctrl[i]
        for _ in range(steps):
            mujoco.mj_step(POSE.mj_model, data)
            limited += data.nefc > 0
    assert limited > n * steps / 2  # the limits are engaged most of the time
    error = np.abs(mjx_steps(POSE.xml, states, steps) - converged_steps(POSE.xml, solver, states, steps))
    assert error.mean() < 1e-4 and error.max() < 1e-2


@pytest.mark.heavy  # two solver settings compiled (about 35 s on two cores): run after the default suite
def test_the_turns_two_line_search_steps_do_what_four_did():
    """With the fingertips pressing on the valve's prongs, MJX's third and fourth line-search steps
    change an env step (20 physics steps of 5 ms) by well under the turn's tolerance (1e-3 rad,
    envs/fidelity.py), and not its error against C MuJoCo's converged solve (why dclaw_turn allows
    two: under vmap MJX runs every allowed one)."""
    solver = 'iterations="2" ls_iterations="2"'
    model, rng = TURN.mj_model, np.random.default_rng(1)
    data = mujoco.MjData(model)
    data.qpos[:9] = RESET_POSE
    states = []
    # Fingers lowered among the prongs and swept sideways, in C MuJoCo: states in contact.
    for target in ([-0.45, 0.5, -0.5] * 3, [0.45, 0.5, -0.5] * 3) * 3:
        data.ctrl[:] = np.asarray(target) + rng.normal(0.0, 0.05, 9)
        for t in range(80):
            mujoco.mj_step(model, data)
            if t % 10 == 9 and data.ncon > 0:
                states.append(record(data))
    assert len(states) >= 24
    expected = converged_steps(TURN.xml, solver, states, 20)
    two = mjx_steps(TURN.xml, states, 20)
    four = mjx_steps(TURN.xml.replace('ls_iterations="2"', 'ls_iterations="4"'), states, 20)
    assert np.abs(two - four).max() < 5e-4
    error_two, error_four = (np.abs(x - expected).mean() for x in (two, four))
    assert error_two < 1.05 * error_four + 1e-7


@pytest.mark.parametrize(
    "env, n, steps",
    [
        pytest.param(POSE, 50, 40, marks=pytest.mark.slow),
        pytest.param(TURN, 50, 40, marks=pytest.mark.slow),
        pytest.param(POSE, 200, 500, marks=pytest.mark.slow),
        pytest.param(TURN, 200, 500, marks=pytest.mark.slow),
    ],
    ids=["pose-2k", "turn-2k", "pose-100k", "turn-100k"],
)
def test_random_actions_stay_finite(env, n, steps):
    @jax.jit
    def rollout(key):
        states = jax.vmap(env.sample_valid_state)(jax.random.split(key, n))

        def body(s, k):
            a = jax.random.uniform(k, (n, 9), minval=-1, maxval=1)
            s = jax.vmap(env.step)(s, a)
            return s, jnp.all(jax.vmap(env.is_finite)(s))

        return jax.lax.scan(body, states, jax.random.split(key, steps))

    final, finite = rollout(jax.random.PRNGKey(3))
    assert bool(jnp.all(finite)) and np.isfinite(np.asarray(final.obs)).all()
    q = np.asarray(final.obs[:, :9])
    assert (q >= LOW - 0.05).all() and (q <= HIGH + 0.05).all()  # joint limits hold
