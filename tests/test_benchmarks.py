"""The throughput benchmark, its scaling plot and the step breakdown run end to end (tiny config, CPU)."""

import json
import sys
from pathlib import Path

import matplotlib.image
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import maze_scale  # noqa: E402
import scaling  # noqa: E402
import throughput  # noqa: E402


@pytest.mark.slow  # scripts of benchmarks/, not the library; about 40 s each on two cores
def test_throughput_rows_and_the_scaling_plot(tmp_path, capsys):
    argv = ["--config", "tiny", "--seeds", "2", "--chunk", "4", "--repeats", "2", "--capacity", "256"]
    assert throughput.main([*argv, "--python-loop", "2"]) == 0
    out = capsys.readouterr().out
    rows = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    assert [r["seeds"] for r in rows] == [2]
    for r in rows:
        assert r["seed_steps_per_s"] > 0 and r["compile_s"] > 0 and r["kernels_per_step"] > 1
        assert r["state_mb_per_seed"] > 0 and r["temp_mb_per_seed"] >= 0
        assert r["python_loop"]["seed_steps_per_s"] > 0 and r["speedup_over_python_loop"] > 0
        # The loop is timed in turns with the chunk: one pair of figures per timed chunk.
        assert len(r["turns_seed_steps_per_s"]) == len(r["python_loop"]["turns_seed_steps_per_s"]) == 2
        assert len(r["speedup_turns"]) == 2 and min(r["speedup_turns"]) > 0

    lines = tmp_path / "tp.jsonl"
    lines.write_text(out)
    png = tmp_path / "scaling.png"
    assert scaling.main([str(lines), "--out", str(png)]) == 0
    image = matplotlib.image.imread(png)
    assert image.shape[0] > 100 and image.std() > 0


@pytest.mark.slow  # scripts of benchmarks/, not the library; about 40 s each on two cores
def test_breakdown_times_every_part_and_the_role_slots(capsys):
    import breakdown

    argv = ["--config", "tiny", "--seeds", "2", "--chunk", "4", "--repeats", "1", "--capacity", "256"]
    assert breakdown.main(argv) == 0
    out = capsys.readouterr().out
    rows = {r["part"]: r for r in (json.loads(line) for line in out.splitlines() if line.startswith("{"))}
    assert {"sac_update", "env_step", "full_step", "sac_update_swap_when_switched"} <= set(rows)
    assert "rnd_or_disc_update_swap_when_switched" in rows and "RND or C in one padded slot" in out
    assert all(r["step_ms"] > 0 and r["seeds"] == 2 for r in rows.values())
    assert "rest (logic, fusion)" in out


@pytest.mark.slow  # a dozen compiles of the tiny config's parts, about 60-90 s on two cores
def test_breakdown_costs_every_part_without_timing_it(capsys):
    import breakdown

    argv = ["--config", "tiny", "--seeds", "2", "--capacity", "256", "--cost"]
    assert breakdown.main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = {r["part"]: r for r in (json.loads(x) for x in lines if x.startswith("{"))}
    assert "step_ms" not in rows["full_step"] and rows["full_step"]["benchmark"] == "step_breakdown_cost"
    # Each learner's update does arithmetic; the full step does at least the SAC update's.
    learners = ("sac_update", "disc_update", "rnd_update", "full_step")
    assert all(rows[p]["flops_per_step"] > 0 for p in learners)
    assert rows["full_step"]["flops_per_step"] >= rows["sac_update"]["flops_per_step"]
    assert rows["full_step"]["bytes_per_step"] > rows["sac_update"]["bytes_per_step"] > 0


@pytest.mark.slow  # four compiles of the tiny step, about 60 s on two cores
def test_methods_together_against_apart_and_the_method_axis(capsys):
    argv = ["--config", "tiny", "--seeds", "2", "--chunk", "4", "--repeats", "2", "--capacity", "256"]
    assert throughput.main([*argv, "--methods", "ours,oracle_rl"]) == 0
    out = capsys.readouterr().out
    rows = {r["program"]: r for r in (json.loads(line) for line in out.splitlines() if line.startswith("{"))}
    seeds = {name: r["program_seeds"] for name, r in rows.items()}
    assert seeds == {
        "ours alone": 2,
        "oracle_rl alone": 2,
        "ours+oracle_rl together": 4,
        "ours in the 2-method program": 2,
    }
    assert all(r["seed_steps_per_s"] > 0 for r in rows.values())
    assert "axis cost" in out


@pytest.mark.slow  # a script of benchmarks/; about 20 s on two cores
def test_gpu_kernels_compiles_the_training_chunk_for_a_given_device_and_counts_each_stage():
    import gpu_kernels
    import jax
    from kernels import kernels_by_scope

    from arl_jax import config as config_lib
    from arl_jax import scopes

    cfg = config_lib.load("tiny", [], seeds=2, chunk_steps=3, eval_every=3, steps=256, warmup_steps=0)
    hlo = gpu_kernels.compile_chunk(cfg, jax.devices("cpu")[0])  # any device: here the CPU
    stages = kernels_by_scope(hlo, scopes.NAMES)
    for stage in ("step_env", "write_buffers", "update_learners/critic", "update_learners/rnd_update"):
        assert stages[stage] > 0, stage


@pytest.mark.heavy  # 100 controller and random episodes (about 30 s on two cores): after the default suite
def test_maze_scale_drives_the_ball_to_the_goal_and_says_how_long_it_took(capsys):
    assert maze_scale.main(["--env", "maze2d_1way", "--episodes", "100"]) == 0
    (row,) = [json.loads(line) for line in capsys.readouterr().out.splitlines() if line.startswith("{")]
    # The shortest-path controller reaches the goal from every start, in 0.65-1.0 of Table II's
    # OracleRL steps (the maze is sized to the paper's: a learned policy is a little slower); the
    # random policy from the far end of the one route, 7 cells away, rarely gets there.
    assert row["controller_sr"] == 1.0 and 0.65 <= row["ratio_to_paper"] <= 1.0, row
    assert row["random_from_initial_reach"] < 0.5 and row["initial_cell_distance"] == 7
    assert maze_scale.main(["--env", "dclaw_pose"]) == 2
    assert "not a maze" in capsys.readouterr().err


@pytest.mark.slow  # as the 1way's check above, for the other two Table II mazes
@pytest.mark.parametrize("name", ["maze2d_2way", "maze2d_4way"])
def test_each_table2_maze_is_sized_to_table2(name, capsys):
    # maze_scale's own 500 episodes, as the committed scale table (200 put the 4way at 1.06, not 1.02).
    assert maze_scale.main(["--env", name]) == 0
    (row,) = [json.loads(line) for line in capsys.readouterr().out.splitlines() if line.startswith("{")]
    assert row["controller_sr"] == 1.0
    # 4way's tail puts it 30% over: of the four 4way layouts run at the paper's settings, the one
    # where ResetRL stays behind OracleRL (results/h100_2026-12-22_tail_layouts/).
    assert 0.65 <= row["ratio_to_paper"] <= (1.31 if name == "maze2d_4way" else 1.0), row


@pytest.mark.slow  # the ant's gait search: a few minutes at its defaults, about a minute here
def test_the_ant_gait_search_finds_a_gait_that_walks(capsys):
    argv = ["--env", "antmaze_4way", "--gait-candidates", "32", "--gait-rounds", "1"]
    assert maze_scale.main(argv) == 0
    (row,) = [json.loads(line) for line in capsys.readouterr().out.splitlines() if line.startswith("{")]
    # Some gait of 32 moves the upright ant at a walking pace, and the maze's routes are metres long.
    assert 0.1 < row["gait_speed_m_per_s"] < 5.0 and 5.0 < row["mean_route_m"] < 20.0
    assert row["scale_as"] == pytest.approx(row["mean_route_m"] / (row["gait_speed_m_per_s"] * 0.05))


RESULTS = Path(__file__).resolve().parents[1] / "results"
CLAIMED = sorted(p.parent.name for p in RESULTS.glob("*/claims.json"))


@pytest.mark.parametrize("folder", CLAIMED)
def test_every_figure_a_results_folder_states_is_recomputed_from_its_metrics(folder):
    import check_results

    assert check_results.check(RESULTS / folder) == []


def test_a_figure_the_metrics_do_not_give_is_named(tmp_path):
    import json
    import shutil

    import check_results

    folder = Path(__file__).resolve().parents[1] / "results" / "h200_2026-12-21_curriculum"
    claims = json.loads((folder / "claims.json").read_text())
    claims[0] = {**claims[0], "value": 0.5}
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy, ignore=shutil.ignore_patterns("curriculum_grid", "plots"))
    (copy / "claims.json").write_text(json.dumps(claims))
    wrong = check_results.check(copy)
    assert len(wrong) == 1 and "the README says 0.5, the metrics give 0.77" in wrong[0], wrong


@pytest.mark.slow  # a tiny run, then the probe's rollouts: about 90 s on two cores
def test_trial_starts_probes_each_seeds_hand_overs_with_its_own_or_another_methods_forward_policy(
    tmp_path, capsys
):
    import trial_starts

    from arl_jax import train

    run = tmp_path / "run"
    argv = ["--config", "tiny", "--out", str(run), "--no-progress", "--sweep", "method=r3l,ours"]
    assert train.main(argv) == 0
    capsys.readouterr()
    out = tmp_path / "probe"
    assert trial_starts.main([str(run), "--trials", "8", "--forward-method", "ours", "--out", str(out)]) == 0
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [(r["seed"], r["method"], r["forward_method"]) for r in rows] == [
        (0, "r3l", "ours"),
        (1, "r3l", "ours"),
        (2, "ours", "ours"),
        (3, "ours", "ours"),
    ]
    assert [r["forward_seed_index"] for r in rows] == [2, 3, 2, 3]
    for r in rows:
        # The reset policy's T_reset steps moved the ball from where the initial states lie.
        assert r["handed_over/start_distance"] != r["initial/start_distance"]
        assert all(0.0 <= r[f"{s}/won"] <= r[f"{s}/passed_through_goal"] <= 1.0 for s in trial_starts.STARTS)
    with pytest.raises(SystemExit):
        trial_starts.main([str(run), "--forward-method", "lnt"])
    assert "that run's methods are r3l, ours" in capsys.readouterr().err
