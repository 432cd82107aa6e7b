"""A swept run of the CLI, its TensorBoard logs, and the figures made from the run directory."""

import contextlib
import io
import json

import numpy as np
import pytest
from stepping import metric_rows

from arl_jax import plot, train
from arl_jax.report import figures, tables
from arl_jax.report import runs as runs_lib

SWEEP = [
    "--config", "tiny", "--no-progress", "--seeds", "2", "--set", "chunk_auto=true",
    "--sweep", "curriculum.lambda1=none,0.3", "--sweep", "curriculum.lambda2=none,0.7",
    "--sweep", "method=ours,r3l",
]  # fmt: skip


def slow_machine_estimate(trainer):
    """A CPU step estimated at 0.5 s: ``chunk_auto`` shortens the tiny run's chunks to 5 steps."""
    return 0.5


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """The CLI's run of a swept tiny config, as on a slow machine (chunk_auto, a step estimated at
    0.5 s, so chunks of 5 steps), and what it printed. One run serves the CLI's, the sweep's and the
    figures' checks: the suite compiles its programs once."""
    from arl_jax.run import runner

    out = tmp_path_factory.mktemp("runs") / "sweep"
    said_out, said_err = io.StringIO(), io.StringIO()
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(runner, "step_seconds_estimate", slow_machine_estimate)
        with contextlib.redirect_stdout(said_out), contextlib.redirect_stderr(said_err):
            code = train.main([*SWEEP, "--out", str(out)])
    assert code == 0, said_err.getvalue()
    return out, said_out.getvalue(), said_err.getvalue()


@pytest.fixture(scope="module")
def swept_run(sweep):
    return sweep[0]


def test_cli_runs_the_tiny_config_and_writes_the_run_directory(sweep, monkeypatch):
    from arl_jax.run import runner

    swept_run, out, err = sweep
    assert "chunks of 5 steps instead of 100" in err and "run directory" in out
    meta = json.loads((swept_run / "config.json").read_text())
    assert meta["config"]["speed"]["chunk_steps"] == 5
    assert meta["config"]["seeds"] == 2 and meta["config"]["env"] == "maze2d_1way"
    assert meta["derived"]["forward_steps"] == 50 and "jax" in meta["versions"]
    rows = [json.loads(line) for line in (swept_run / "metrics.jsonl").read_text().splitlines()]
    steps = sorted({r["step"] for r in rows})
    assert steps == [0, 200, 400]
    assert len(rows) == 6 * len(steps)  # 3 groups x 2 seeds
    last = [r for r in rows if r["step"] == 400]
    for key in [
        "eval/success_rate",
        "eval/avg_steps",
        "curriculum/manual_resets",
        "forward/critic_loss",
        "disc/loss",
        "rnd/loss",
        "curriculum/forward_fraction",
        "curriculum/reset_fraction",
    ]:
        assert all(key in r for r in last), key
    for r in last:
        assert 0.0 <= r["eval/success_rate"] <= 1.0
        assert r["curriculum/forward_fraction"] + r["curriculum/reset_fraction"] == pytest.approx(1.0)
    # A second run into the same directory is refused rather than mixed in.
    assert train.main(["--config", "tiny", "--out", str(swept_run), "--no-progress"]) == 2
    # A second run of the config in this process reuses its programs, and repeats the first exactly.
    monkeypatch.setattr(runner, "step_seconds_estimate", slow_machine_estimate)
    hits = runner.programs_for.cache_info().hits
    again = swept_run.parent / "again"
    assert train.main([*SWEEP, "--out", str(again)]) == 0
    assert runner.programs_for.cache_info().hits == hits + 1
    assert metric_rows(again / "metrics.jsonl") == metric_rows(swept_run / "metrics.jsonl")


def test_a_sweep_trains_every_method_and_range_side_by_side(swept_run):
    rows = [json.loads(line) for line in (swept_run / "metrics.jsonl").read_text().splitlines()]
    last = [r for r in rows if r["step"] == 400]
    # The lambda sweep applies to ours; r3l reads no range and trains once.
    assert sorted((r["method"], r["range"], r["seed"]) for r in last) == [
        ("ours", "0.3/0.7", 0),
        ("ours", "0.3/0.7", 1),
        ("ours", "none", 0),
        ("ours", "none", 1),
        ("r3l", "0.3/0.7", 0),
        ("r3l", "0.3/0.7", 1),
    ]
    meta = json.loads((swept_run / "config.json").read_text())
    assert meta["groups"] == ["ours none", "ours 0.3/0.7", "r3l"]
    # R3L's reset phases always run T_reset (50) steps too.
    assert all(r["curriculum/reset_length"] in (None, 50.0) for r in last if r["method"] == "r3l")
    none = [r for r in last if r["range"] == "none"]
    assert all(r["curriculum/lambda1"] is None for r in none)
    # Without the discriminator's check every reset phase runs its full T_reset (50) steps.
    assert all(r["curriculum/reset_length"] in (None, 50.0) for r in none)
    for key in ("eval_deployed/success_rate", "train/continuing_reward", "curriculum/reset_step_fraction"):
        assert all(key in r for r in last)
    # C's calibration by distance: every row has its bins, and the bins' start counts add up to the
    # evaluation's episodes.
    assert all(sum(r[f"calibration/starts_d{b}"] for b in range(8)) == 4 for r in last)
    assert list(swept_run.glob("events.out.tfevents.*"))
    assert len(list((swept_run / "curriculum_grid").glob("step_*.npy"))) == 3


def test_plot_makes_curves_table_and_curriculum_figure(swept_run, tmp_path):
    assert plot.main([str(swept_run), "--out", str(tmp_path)]) == 0
    figure = f"curriculum_{swept_run.name}_ours_0.3-0.7.png"
    for name in (
        "curves.png",
        "diagnostics.png",
        "diagnostics.md",
        "seeds.md",
        "results.md",
        "results.csv",
        "table2.md",
        "starts.png",
        "calibration.png",
        figure,
    ):
        assert (tmp_path / name).stat().st_size > 1000 or name.endswith((".md", ".csv"))
    # The diagnostics read each learner's metrics where it learned: the labels whose reset phases ran
    # (without a band they run T_reset steps) have reset Q values.
    runs = [runs_lib.load_run(swept_run)]
    data = runs_lib.series(runs, [key for key, *_ in runs_lib.DIAGNOSTICS])
    assert set(data) == {"ours [none]", "ours [0.3/0.7]", "r3l"}
    assert data["ours [none]"]["reset/q"] and data["r3l"]["reset/q"]
    diagnostics = (tmp_path / "diagnostics.md").read_text()
    assert "### ours [0.3/0.7]" in diagnostics and "### r3l" in diagnostics and "\n| 400 | " in diagnostics
    # Seed by seed: each of the 2 seeds of each label has its own row at the last step, with its
    # counts as the metrics file holds them.
    seeds = (tmp_path / "seeds.md").read_text()
    last = {
        (r["method"], r["range"], r["seed"]): r
        for r in map(json.loads, (swept_run / "metrics.jsonl").read_text().splitlines())
        if r["step"] == 400
    }
    section = seeds.split("### ours [0.3/0.7]")[1].split("###")[0]
    rows = [line.split(" | ") for line in section.splitlines() if line.startswith("| 400 | ")]
    assert [cells[1] for cells in rows] == ["0", "1"]
    for cells in rows:
        row = last[("ours", "0.3/0.7", int(cells[1]))]
        assert cells[4] == f"{row['curriculum/manual_resets']}" and cells[5] == f"{row['curriculum/trials']}"
    # One curriculum figure per group whose reset phase reads a band: not ours' "none", not r3l.
    assert [p.name for p in tmp_path.glob("curriculum_*.png")] == [figure]
    table = (tmp_path / "results.md").read_text()
    assert "ours [none]" in table and "ours [0.3/0.7]" in table and "| r3l |" in table and "± " in table
    # Table II's layout: a row per method, AS (both readings), SR beside the untrained policy's,
    # MR at the step read and per million steps, and the step per task.
    lines = (tmp_path / "table2.md").read_text().splitlines()
    assert lines[0] == (
        "| method | maze2d_1way AS | maze2d_1way AS of successes | maze2d_1way SR "
        "| maze2d_1way SR at step 0 | maze2d_1way MR | maze2d_1way MR per 1M steps | maze2d_1way step "
        "| maze2d_1way Table II AS / SR / MR |"
    )
    entry = next(t for t in tables.results_table(runs) if t["method"] == "r3l")
    step0 = [r for r in runs_lib.load_run(swept_run)[1] if r["step"] == 0 and r["method"] == "r3l"]
    assert entry["SR0_mean"] == pytest.approx(np.mean([r["eval/success_rate"] for r in step0]))
    assert entry["MR_per_M_mean"] == pytest.approx(entry["MR_mean"] * 1e6 / 400)
    assert [line.split(" | ")[0] for line in lines[2:]] == ["| r3l", "| ours [0.3/0.7]", "| ours [none]"]
    assert all(line.split(" | ")[-2] == "400 (2 seeds)" for line in lines[2:])
    # Beside each method, the paper's own numbers for it on that task.
    assert lines[2].endswith("| 121.9 / 0.91 / 1410.6 |") and lines[3].endswith("| 82.4 / 0.99 / 593.0 |")


def test_runs_of_one_method_keep_their_own_labels(tmp_path, capsys):
    """Two runs of one method (an ablation of a setting) are two rows, not one pooled row."""
    for name, sr in (("fp32", 0.8), ("bf16", 0.4)):
        run = tmp_path / name
        run.mkdir()
        (run / "config.json").write_text(
            json.dumps({"config": {"env": "maze2d_1way", "method": "ours", "seeds": 2, "eval_episodes": 50}})
        )
        rows = [
            {
                "step": step,
                "seed": seed,
                "range": "0.3/0.7",
                "method": "ours",
                "eval/success_rate": sr,
                "eval/avg_steps": 100.0,
                "curriculum/manual_resets": 3,
            }
            for step in (0, 10)
            for seed in (0, 1)
        ]
        (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    # A kill mid-write leaves half a row at the end: plotting skips it and says where.
    with open(tmp_path / "bf16" / "metrics.jsonl", "a") as f:
        f.write('{"step": 20, "seed": 0, "eval/succ')
    assert plot.main([str(tmp_path / "fp32"), str(tmp_path / "bf16"), "--out", str(tmp_path / "out")]) == 0
    assert "bf16/metrics.jsonl: skipped a torn last line" in capsys.readouterr().err
    table = (tmp_path / "out" / "results.md").read_text()
    assert "| ours (fp32) | 10 | 2 |" in table and "| ours (bf16) | 10 | 2 |" in table
    assert "0.80 ± 0.00" in table and "0.40 ± 0.00" in table


def test_plot_rejects_what_is_not_a_run(tmp_path, capsys):
    assert plot.main([str(tmp_path)]) == 2
    assert "not a run directory" in capsys.readouterr().err


def test_sweep_errors_are_clear(tmp_path, capsys):
    args = ["--config", "tiny", "--out", str(tmp_path / "x"), "--no-progress"]
    assert train.main([*args, "--sweep", "forward.alpha=0.1,0.2"]) == 2
    assert "curriculum.lambda1" in capsys.readouterr().err
    assert (
        train.main([*args, "--sweep", "curriculum.lambda1=0.1,0.2", "--sweep", "curriculum.lambda2=0.5"]) == 2
    )
    assert "equal counts" in capsys.readouterr().err
    assert train.main([*args, "--sweep", "curriculum.lambda1=0.8,0.2"]) == 2  # 0.8 > lambda2 0.7
    assert "lambda1" in capsys.readouterr().err


def _fake_run(folder, env, sr):
    """A run directory of ours on ``env``: two seeds' rows at steps 0 and 100 (all plot reads)."""
    folder.mkdir(parents=True)
    config = {"env": env, "method": "ours", "seeds": 2, "eval_episodes": 4}
    (folder / "config.json").write_text(json.dumps({"config": config, "env": {"layout": env}}))
    rows = [
        {
            "step": step,
            "seed": seed,
            "eval/success_rate": sr * step / 100,
            "eval/avg_steps": 10.0,
            "curriculum/manual_resets": 1.0,
        }
        for step in (0, 100)
        for seed in (0, 1)
    ]
    (folder / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


def test_plot_keeps_runs_of_different_envs_apart_and_refuses_bad_inputs_in_one_line(tmp_path, capsys):
    _fake_run(tmp_path / "a", "maze2d_1way", 1.0)
    _fake_run(tmp_path / "b", "maze2d_4way", 0.5)
    assert plot.main([str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "plots")]) == 0
    table = (tmp_path / "plots" / "results.md").read_text()
    assert "| maze2d_1way | maze2d_1way: ours | 100 | 2 |" in table and "1.00 ± 0.00" in table
    assert "| maze2d_4way | maze2d_4way: ours | 100 | 2 |" in table and "0.50 ± 0.00" in table
    seeds = (tmp_path / "plots" / "seeds.md").read_text()
    assert "### maze2d_1way: ours" in seeds and "### maze2d_4way: ours" in seeds
    # Table II has the envs as columns: one row for ours, each task's cells and the paper's beside them.
    rows = (tmp_path / "plots" / "table2.md").read_text().splitlines()[2:]
    assert len(rows) == 1 and rows[0].startswith("| ours | 10.0 ± 0.0 |"), rows
    assert "| 1.00 ± 0.00 |" in rows[0] and "| 0.50 ± 0.00 |" in rows[0]
    assert "| 82.4 / 0.99 / 593.0 |" in rows[0] and rows[0].endswith("| 32.1 / 1.00 / 605.7 |")
    capsys.readouterr()
    assert plot.main([str(tmp_path / "a"), "--max-step", "-1"]) == 2
    assert capsys.readouterr().err.strip() == "error: --max-step must be >= 0, got -1"
    (tmp_path / "a" / "config.json").write_text("{not json")
    assert plot.main([str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "config.json is damaged" in err[0], err


def test_the_diagnostics_figure_leaves_out_what_no_run_logged_and_labels_every_axis(tmp_path):
    """OracleRL has no reset phase: its runs log no reset Q or entropy, so those panels are left
    out rather than drawn empty; every panel drawn names its y axis; no legend warning."""
    import warnings

    meta = {"config": {"env": "maze2d_1way", "seeds": 1, "method": "oracle_rl", "sweep_method": []}}
    rows = [
        {"step": s, "seed": 0, "method": "oracle_rl", "forward/q": 1.0 + s, "forward/entropy": 0.5}
        for s in (0, 100, 200)
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fig, axes = figures._plot_panels([(meta, rows)], runs_lib.DIAGNOSTICS, columns=4)
    drawn = [ax for ax in axes if ax.get_visible()]
    assert [ax.get_title() for ax in drawn] == ["forward Q", "forward policy entropy"]
    assert all(ax.get_ylabel() for ax in drawn)


def test_a_run_named_twice_is_plotted_once(swept_run, tmp_path):
    """plot A A (or A and a path to A spelled otherwise) counts A's rows once."""
    twice = tmp_path / "twice"
    assert (
        plot.main(
            [
                str(swept_run),
                str(swept_run.parent / ".." / swept_run.parent.name / "sweep"),
                "--out",
                str(twice),
            ]
        )
        == 0
    )
    once = tmp_path / "once"
    assert plot.main([str(swept_run), "--out", str(once)]) == 0
    assert (twice / "results.csv").read_text() == (once / "results.csv").read_text()
