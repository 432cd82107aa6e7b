import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import envs
from envs.maze import LAYOUTS, Maze

MAZES = ["maze2d_umaze", "maze2d_1way", "maze2d_2way", "maze2d_4way"]
LONG_MAZES = ["maze2d_1way_long", "maze2d_2way_long", "maze2d_4way_long"]  # the layouts before 2026-12-18


@pytest.mark.parametrize(
    "name", [pytest.param(m, marks=pytest.mark.slow) if m != "maze2d_4way" else m for m in MAZES]
)  # one maze by default: the same point mass, other walls
def test_random_actions_stay_finite_and_under_the_speed_limit(name):
    env = envs.make(name)
    keys = jax.random.split(jax.random.PRNGKey(0), 16)
    state = jax.jit(jax.vmap(env.reset))(keys)

    @jax.jit
    def rollout(state, key):
        def body(s, k):
            s = jax.vmap(env.step)(s, jax.random.uniform(k, (16, 2), minval=-1, maxval=1))
            return s, s.obs

        return jax.lax.scan(body, state, jax.random.split(key, 300))

    state, obs = rollout(state, jax.random.PRNGKey(1))
    assert np.isfinite(np.asarray(obs)).all()
    assert np.abs(np.asarray(obs[..., 2:])).max() <= 5.0 + 1e-6
    assert bool(jnp.all(jax.vmap(env.is_finite)(state)))


@pytest.mark.parametrize("name", MAZES + [pytest.param(m, marks=pytest.mark.slow) for m in LONG_MAZES])
def test_ball_never_enters_a_wall_under_full_action(name):
    env = envs.make(name)
    n = 32
    state = jax.vmap(env.sample_valid_state)(jax.random.split(jax.random.PRNGKey(2), n))
    # Bang-bang actions held for 50 steps each: the ball slams into walls at top speed.
    directions = jnp.array(
        [[1, 0], [0, 1], [-1, 0], [0, -1], [1, 1], [-1, -1], [1, -1], [-1, 1]], jnp.float32
    )

    @jax.jit
    def rollout(state, key):
        def body(s, k):
            a = directions[jax.random.randint(k, (n,), 0, 8)]
            s = jax.lax.fori_loop(0, 50, lambda _, s: jax.vmap(env.step)(s, a), s)
            return s, s.obs[:, :2]

        return jax.lax.scan(body, state, jax.random.split(key, 20))[1]

    xy = rollout(state, jax.random.PRNGKey(3)).reshape(-1, 2)
    assert bool(jnp.all(env.maze.in_free_cell(xy)))
    # Soft contacts let a ball hitting a wall at 5 m/s press in about 0.05 m for a
    # step (0.05 m is one step at top speed); it never gets further.
    assert wall_distance(env.maze, np.asarray(xy)).min() >= 0.1 - 0.06


def wall_distance(maze, xy):
    """Distance from each point to the nearest wall box."""
    gaps = [np.linalg.norm(np.maximum(np.abs(xy - c) - h, 0.0), axis=-1) for c, h in maze.wall_boxes()]
    return np.min(gaps, axis=0)


def test_wall_stops_the_ball():
    env = envs.make("maze2d_1way_long")
    state = env.at_rest(jnp.array([5.0, 1.0]))  # bottom-right free cell; wall at x >= 5.5
    step = jax.jit(env.step)
    for _ in range(300):
        state = step(state, jnp.array([1.0, 0.0]))
    x = float(state.obs[0])
    assert 5.3 < x <= 5.5 - 0.1 + 0.02


@pytest.mark.parametrize("name", MAZES)
def test_goal_region_gives_success_and_reward(name):
    env = envs.make(name)
    goal = env.at_rest(env.goal_xy)
    near = env.at_rest(env.goal_xy + jnp.array([0.45, 0.0]))
    initial = env.sample_initial_state(jax.random.PRNGKey(0))
    assert bool(env.success(goal)) and bool(env.success(near))
    assert float(env.reward(goal)) == 1.0
    assert not bool(env.success(initial))
    assert float(env.reward(initial)) == 0.0


@pytest.mark.parametrize("name", MAZES)
def test_uniform_valid_states_cover_free_cells(name):
    env = envs.make(name)
    states = jax.vmap(env.sample_valid_state)(jax.random.split(jax.random.PRNGKey(4), 3000))
    xy = np.asarray(states.obs[:, :2])
    assert np.all(np.asarray(states.obs[:, 2:]) == 0)
    cells = {env.maze.xy_cell(p) for p in xy}
    assert cells == set(env.maze.free_cells)
    offsets = xy - np.round(xy)
    assert np.abs(offsets).max() <= 0.1 + 1e-6
    counts = np.array([sum(env.maze.xy_cell(p) == c for p in xy[:1000]) for c in env.maze.free_cells])
    expected = 1000 / len(env.maze.free_cells)
    assert counts.min() > 0.4 * expected and counts.max() < 1.8 * expected


# layout: free cells, routes into the goal, goal cell, farthest cell, its path length and how many
# shortest paths lead from it (the layouts as the env parses them)
ROUTES = {
    "1way": (8, 1, (1, 1), (3, 2), 7, 1),  # one corridor
    "2way": (8, 2, (3, 1), (1, 3), 4, 2),  # a ring: the far corner is 4 cells away either way round
    "4way": (16, 4, (4, 3), (1, 1), 5, 1),  # the diamond and a 3-cell tail from its top tip
    "4way_diamond": (13, 4, (3, 3), (1, 3), 2, 1),  # a room round the goal and four tips; the top tip first
    "4way_room": (9, 4, (2, 2), (1, 1), 2, 2),  # a 3x3 room round the goal: the corners tie, two paths each
    "4way_plus": (9, 4, (3, 3), (1, 3), 2, 1),  # four arms of 2 cells; the arm ends tie: the top one
    "4way_room_tail": (12, 4, (4, 3), (1, 1), 5, 2),  # the room and a 3-cell tail from its corner
    "umaze": (7, 1, (1, 1), (3, 1), 6, 1),  # D4RL's U-maze
    "1way_long": (17, 1, (1, 1), (5, 5), 16, 1),
    "2way_long": (14, 2, (1, 1), (4, 5), 7, 2),
    "4way_long": (21, 4, (3, 3), (1, 1), 4, 2),  # four corners tie: first in reading order
}


@pytest.mark.parametrize("layout", sorted(ROUTES))
def test_layout_routes_and_path_lengths(layout):
    maze = Maze(LAYOUTS[layout])
    cells, routes, goal, farthest, length, paths = ROUTES[layout]
    assert (len(maze.free_cells), maze.goal_routes, maze.goal_cell, maze.farthest_cell) == (
        cells,
        routes,
        goal,
        farthest,
    )
    assert (maze.path_lengths()[farthest], maze.shortest_path_count(farthest)) == (length, paths)
    assert set(maze.path_lengths()) == set(maze.free_cells)  # every free cell reaches the goal


def test_initial_state_is_the_farthest_cell():
    env = envs.make("maze2d_1way")
    states = jax.vmap(env.sample_initial_state)(jax.random.split(jax.random.PRNGKey(5), 100))
    xy = np.asarray(states.obs[:, :2])
    assert np.abs(xy - env.maze.cell_xy(3, 2)).max() <= 0.1 + 1e-6
    assert xy.std(axis=0).min() > 0.02  # noise is applied


def test_walls_are_merged_and_cover_exactly_the_wall_cells():
    for layout in LAYOUTS.values():
        maze = Maze(layout)
        covered = set()
        for centre, half in maze.wall_boxes():
            lo, hi = centre - half + 0.5, centre + half - 0.5
            for x in range(int(round(lo[0])), int(round(hi[0])) + 1):
                for y in range(int(round(lo[1])), int(round(hi[1])) + 1):
                    cell = maze.xy_cell(np.array([x, y]))
                    assert cell not in covered
                    covered.add(cell)
        walls = {(r, c) for r in range(maze.n_rows) for c in range(maze.n_cols) if maze.is_wall(r, c)}
        assert covered == walls
        assert len(maze.wall_boxes()) < len(walls) / 2


def test_mjx_matches_c_mujoco_with_contacts():
    """Against C MuJoCo with its default solver (100 Newton iterations, 50 line-search steps, warm
    start; D4RL's settings): maze2d's one iteration from the unconstrained acceleration lands on
    the converged answer (from the warm start it did not: 0.02 m mean error, 2.6 m worst, over 64
    bang-bang rollouts of 300 steps on 4way, against 1.2e-4 and 0.04 m now)."""
    env = envs.make("maze2d_1way_long")
    converged = env.xml.replace('iterations="1" ls_iterations="1"', 'iterations="100" ls_iterations="50"')
    model = mujoco.MjModel.from_xml_string(converged.replace(' warmstart="disable"', ""))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    actions = np.clip(rng.normal(0.5, 0.7, (300, 2)), -1, 1).astype(np.float32)
    start = np.array([5.0, 1.0], np.float32)
    data.qpos[:] = start
    state = env.at_rest(jnp.asarray(start))
    step = jax.jit(env.step)
    contacts, worst = 0, 0.0
    for a in actions:
        data.ctrl[:] = a
        mujoco.mj_step(model, data)
        data.qvel[:] = np.clip(data.qvel, -5, 5)
        contacts += data.ncon
        state = step(state, jnp.asarray(a))
        worst = max(worst, np.abs(np.asarray(state.data.qpos) - data.qpos).max())
    assert contacts > 50  # the trajectory really touches walls
    assert worst < 2e-3


def test_one_line_search_step_gives_exactly_what_more_would():
    """From the unconstrained acceleration (no warm start) the point mass's line search never
    needs a second step (why maze2d sets ls_iterations=1: under vmap MJX runs every allowed one)."""
    env = envs.make("maze2d_4way_long")
    more = mujoco.MjModel.from_xml_string(env.xml.replace('ls_iterations="1"', 'ls_iterations="4"'))
    assert more.opt.ls_iterations == 4 and env.mj_model.opt.ls_iterations == 1
    more_env = envs.make("maze2d_4way_long")
    more_env.mjx_model = mujoco.mjx.put_model(more)
    n, steps = 64, 300
    start = jax.vmap(env.sample_valid_state)(jax.random.split(jax.random.PRNGKey(4), n))
    # Pushes held for 10 steps with noise: the ball meets walls and corners at every speed.
    held = jax.random.uniform(jax.random.PRNGKey(5), (steps // 10, n, 2), minval=-1.5, maxval=1.5)
    actions = jnp.repeat(held, 10, axis=0) + 0.3 * jax.random.normal(jax.random.PRNGKey(6), (steps, n, 2))

    def rollout(e):
        def body(s, a):
            s = jax.vmap(e.step)(s, a)
            return s, s.obs

        return np.asarray(jax.jit(lambda s: jax.lax.scan(body, s, actions)[1])(start))

    one, four = rollout(env), rollout(more_env)
    assert (wall_distance(env.maze, one[..., :2].reshape(-1, 2)) < 0.11).mean() > 0.05  # in contact often
    np.testing.assert_array_equal(one, four)


def test_bad_layouts_are_rejected():
    with pytest.raises(ValueError, match="goal"):
        Maze(("###", "#.#", "###"))
    with pytest.raises(ValueError, match="lengths"):
        Maze(("###", "#G", "###"))


def test_a_machine_without_opengl_still_simulates_and_rendering_says_why():
    """A bare GPU image has no libEGL: importing envs must not fail there (MuJoCo's EGL import
    does), and rendering must fail with an error that says what to install."""
    import os
    import subprocess
    import sys

    script = (
        "import ctypes.util\n"
        "ctypes.util.find_library = lambda name: None\n"
        "import os, jax, numpy as np, envs\n"
        "from envs.render import RenderError, render_frames\n"
        "assert os.environ['MUJOCO_GL'] == 'disable', os.environ['MUJOCO_GL']\n"
        "env = envs.make('maze2d_1way')\n"
        "s = jax.jit(env.step)(env.reset(jax.random.PRNGKey(0)), jax.numpy.zeros(2))  # eager MJX: 30 s\n"
        "assert np.isfinite(np.asarray(s.obs)).all()\n"
        "try:\n"
        "    render_frames(env, np.zeros((1, env.render_model().nq)))\n"
        "except RenderError as e:\n"
        "    assert 'install EGL' in str(e), e\n"
        "else:\n"
        "    raise AssertionError('rendered without OpenGL')\n"
        "print('ok')\n"
    )
    environ = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "PYOPENGL_PLATFORM")}
    done = subprocess.run(
        [sys.executable, "-c", script], env=environ, capture_output=True, text=True, timeout=900
    )
    assert done.returncode == 0 and done.stdout.strip().endswith("ok"), done.stderr[-2000:]


@pytest.mark.parametrize("layout", ["1way", "2way", "4way"])
def test_goal_distance_counts_path_cells_as_the_layout_does(layout):
    env = envs.make(f"maze2d_{layout}")
    lengths = env.maze.path_lengths()
    cells = sorted(lengths)
    states = jax.vmap(env.at_rest)(jnp.asarray(np.stack([env.maze.cell_xy(*c) for c in cells])))
    np.testing.assert_array_equal(jax.vmap(env.goal_distance)(states), [lengths[c] for c in cells])
    far = env.sample_initial_state(jax.random.PRNGKey(0))
    assert float(env.goal_distance(far)) == max(lengths.values())
