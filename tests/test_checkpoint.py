"""Checkpoints: round trip, a stop that saves, an exact resume that ignores a half-written step."""

import json
import os
import shutil
import signal
from pathlib import Path

import jax
import numpy as np
import pytest
from stepping import metric_rows

from arl_jax import config as config_lib
from arl_jax import evaluate, train
from arl_jax.algorithm.trainer import Trainer
from arl_jax.run import checkpoint as checkpoint_lib
from arl_jax.run import compat, runner
from arl_jax.run.saved import saved_run

# The CLI test's program too, so the persistent compilation cache serves both.
TINY = ["--config", "tiny", "--no-progress"]


@pytest.mark.slow  # the stop-and-resume test below covers save and restore in the default run
def test_round_trip_with_and_without_buffers(tmp_path):
    trainer = Trainer(config_lib.load("tiny"))
    state = trainer.init_all()
    state, _ = jax.jit(jax.vmap(trainer.chunk))(state)  # non-trivial contents
    mngr = checkpoint_lib.manager(tmp_path, keep=2)
    checkpoint_lib.save(mngr, 100, state, {"note": "x"}, include_buffers=True)
    checkpoint_lib.save(mngr, 200, state, {}, include_buffers=False)
    checkpoint_lib.save(mngr, 300, state, {}, include_buffers=True)
    assert mngr.all_steps() == [200, 300]  # keep = 2
    restored = checkpoint_lib.restore(mngr, 300, trainer.init_all(), include_buffers=True)
    for a, b in zip(jax.tree.leaves(state), jax.tree.leaves(restored), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    fresh = trainer.init_all()
    partial = checkpoint_lib.restore(mngr, 200, fresh, include_buffers=False)
    np.testing.assert_array_equal(partial.forward_buffer.obs, fresh.forward_buffer.obs)  # not saved
    np.testing.assert_array_equal(partial.counters.env_steps, state.counters.env_steps)
    assert checkpoint_lib.read_meta(mngr, 200)["buffers"] is False


@pytest.mark.heavy  # the slowest of the default checks: the README's test command runs it after the rest
@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")  # imageio's ffmpeg child process
def test_stop_saves_and_resume_continues_exactly(tmp_path, monkeypatch, capsys):
    full, part = tmp_path / "full", tmp_path / "part"
    assert train.main([*TINY, "--out", str(full)]) == 0

    # SIGTERM arrives during the first chunk: the loop stops after it, saves and exits.
    original_add = runner.MetricLog.add
    sent = []

    def add_then_terminate(self, reduced):
        original_add(self, reduced)
        if not sent:
            sent.append(True)
            os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(runner.MetricLog, "add", add_then_terminate)
    assert train.main([*TINY, "--out", str(part)]) == 143  # 128 + SIGTERM
    monkeypatch.setattr(runner.MetricLog, "add", original_add)
    mngr = checkpoint_lib.manager(part, keep=3)
    assert mngr.latest_step() == 100  # mid-way between log steps
    # The stop evaluates and logs the step it stopped at; the resume drops that row again.
    stopped = [json.loads(line) for line in (part / "metrics.jsonl").read_text().splitlines()]
    assert {r["step"] for r in stopped if r.get("stopped")} == {100}
    assert all(r["eval/success_rate"] is not None for r in stopped if r.get("stopped"))

    # A half-written later step (Orbax's temporary folder) is never taken for a checkpoint.
    (part / "checkpoints" / "300.orbax-checkpoint-tmp-1234").mkdir()
    assert checkpoint_lib.manager(part, keep=3).latest_step() == 100

    # A kill mid-write of a row leaves a torn last line: the resume drops it and says so.
    with open(part / "metrics.jsonl", "a") as f:
        f.write('{"step": 200, "seed": 0, "eval/succ')
    assert train.main(["--resume", str(part), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "dropped a torn last line" in err and "Metadata file does not exist" not in err
    # It says where it resumes and what it drops: the stop's rows of step 100.
    assert "resuming from the checkpoint at step 100 of 400; dropped the 2 metric rows logged after it" in err
    assert metric_rows(part / "metrics.jsonl") == metric_rows(full / "metrics.jsonl")

    # The evaluation CLI on that checkpoint, and its one-line errors.
    assert evaluate.main([str(part), "--episodes", "4", "--heatmap", str(tmp_path / "c.png")]) == 0
    out = capsys.readouterr().out
    assert "checkpoint step 400" in out and "SR uniform" in out and "±" in out
    assert (tmp_path / "c.png").stat().st_size > 1000
    assert evaluate.main([str(part), "--seed-index", "5"]) == 2
    assert "out of range" in capsys.readouterr().err

    assert evaluate.main([str(tmp_path / "missing")]) == 2
    assert "neither a run directory" in capsys.readouterr().err

    # The discriminator's data by maze cell read the checkpoint's forward buffer (the table itself:
    # tests/test_labels.py); a checkpoint saved without buffers is refused in one line.
    _, with_buffers, _ = evaluate._load(part, None, buffers=True)
    assert np.all(np.asarray(with_buffers.forward_buffer.size) > 0)
    bare = tmp_path / "bare"
    shutil.copytree(part, bare)
    mngr = checkpoint_lib.manager(bare, keep=3)
    trainer = Trainer(saved_run(bare)[1])
    state = checkpoint_lib.restore(mngr, 400, trainer.init_all(), include_buffers=False)
    checkpoint_lib.save(mngr, 500, state, {}, include_buffers=False)
    assert evaluate.main([str(bare), "--labels"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "step 500" in err and "holds no replay buffers" in err

    # A video of the deterministic forward policy, rendered offscreen.
    video = tmp_path / "policy.mp4"
    assert (
        evaluate.main(
            [
                str(part / "checkpoints" / "400"),
                "--episodes",
                "2",
                "--video",
                str(video),
                "--video-episodes",
                "1",
                "--seed-index",
                "1",
            ]
        )
        == 0
    )
    assert "video:" in capsys.readouterr().out
    import imageio.v3 as iio

    frames = iio.imread(video)
    assert frames.ndim == 4 and frames.shape[0] > 10 and frames.shape[-1] == 3
    assert frames[0].std() > 5  # a picture, not a blank frame

    # A corrupt checkpoint and one that does not fit its run's config: one-line errors saying which.
    broken = tmp_path / "broken"
    shutil.copytree(part, broken)
    for f in (broken / "checkpoints" / "400" / "state").rglob("*"):
        if f.is_file() and f.stat().st_size > 100:
            f.write_bytes(b"garbage" * 10)
    assert evaluate.main([str(broken / "checkpoints" / "400"), "--episodes", "2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "400" in err and "is corrupt" in err
    # Given the run, evaluate and resume use the newest intact checkpoint and say which they
    # skipped; the resume keeps the broken folder aside and saves anew.
    assert evaluate.main([str(broken), "--episodes", "4"]) == 0  # the first table's program again
    captured = capsys.readouterr()
    assert "checkpoint step 100" in captured.out
    assert captured.err.count("\n") == 1 and "skipped: checkpoint step 400" in captured.err
    assert train.main(["--resume", str(broken), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "skipped: checkpoint step 400" in err and "; kept as 400.corrupt" in err
    assert (broken / "checkpoints" / "400.corrupt").is_dir()
    assert checkpoint_lib.manager(broken, keep=3).latest_step() == 400
    misfit = tmp_path / "misfit"
    shutil.copytree(part, misfit)
    saved = json.loads((misfit / "config.json").read_text())
    saved["config"]["forward"]["hidden_sizes"] = [8, 8]
    (misfit / "config.json").write_text(json.dumps(saved))
    assert evaluate.main([str(misfit), "--episodes", "2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "does not fit this config" in err and "needs (2, 8)" in err


def test_resume_refuses_shape_changes_and_missing_runs(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    cfg = config_lib.load("tiny")
    (run / "config.json").write_text(
        json.dumps({"config": config_lib.to_dict(cfg), "derived": {"buffer_capacity": 400}})
    )
    assert train.main(["--resume", str(run), "--set", "forward.hidden_sizes=8,8", "--no-progress"]) == 2
    assert "forward.hidden_sizes" in capsys.readouterr().err
    assert train.main(["--resume", str(run), "--seeds", "3", "--no-progress"]) == 2
    assert "seeds: 2 -> 3" in capsys.readouterr().err
    assert train.main(["--resume", str(run), "--no-progress"]) == 2
    assert "no checkpoint" in capsys.readouterr().err
    assert train.main(["--resume", str(tmp_path / "nothing"), "--no-progress"]) == 2
    assert "not a run directory" in capsys.readouterr().err


def test_a_save_that_cannot_fit_in_host_memory_fails_clearly(tmp_path, monkeypatch):
    import psutil

    trainer = Trainer(config_lib.load("tiny"))
    state = trainer.init_all()
    monkeypatch.setattr(psutil, "virtual_memory", lambda: type("M", (), {"available": 1000})())
    with pytest.raises(checkpoint_lib.CheckpointError, match="checkpoint.buffers=false"):
        checkpoint_lib.save(checkpoint_lib.manager(tmp_path, 1), 0, state, {}, include_buffers=True)


def test_a_full_disk_during_a_save_is_one_line_and_keeps_the_last_checkpoint(
    tmp_path, monkeypatch, capfd, caplog
):
    import errno
    import logging

    import orbax.checkpoint as ocp

    original, calls = ocp.CheckpointManager.save, []

    def save_then_fill_the_disk(self, step, *args, **kwargs):
        calls.append(step)
        if len(calls) > 1:
            (
                Path(self.directory) / f"{step}.orbax-checkpoint-tmp"
            ).mkdir()  # what Orbax had begun (its real name)
            # What Orbax logs of a failed write before it raises: none of it reaches the user.
            logging.getLogger("absl").error("Traceback (most recent call last): RESOURCE_EXHAUSTED")
            raise OSError(errno.ENOSPC, "No space left on device")
        return original(self, step, *args, **kwargs)

    monkeypatch.setattr(ocp.CheckpointManager, "save", save_then_fill_the_disk)
    run = tmp_path / "run"
    assert train.main([*TINY, "--out", str(run)]) == train.DISK_FULL
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and "the disk filled up while the checkpoint at step 400 was written" in err
    assert not [r for r in caplog.records if r.name == "absl"]  # Orbax's own report, silenced
    assert (
        "kept: the checkpoint at step 200 and the metrics so far; free space, then continue "
        f"with --resume {run}" in err
    )
    assert checkpoint_lib.manager(run, keep=3).latest_step() == 200
    assert not list((run / "checkpoints").glob("*tmp*"))


def test_a_checkpoint_from_before_a_leaf_was_added_restores_it_as_a_fresh_state_has_it(tmp_path, monkeypatch):
    trainer = Trainer(config_lib.load("tiny", ["seeds=1"]))
    state = trainer.init_all()
    state = state.replace(curriculum=state.curriculum.replace(start_prob=state.curriculum.start_prob + 0.5))
    mngr = checkpoint_lib.manager(tmp_path, keep=1)
    flatten = checkpoint_lib._flatten
    old = lambda tree, buffers: {  # noqa: E731  (a checkpoint written before start_prob existed)
        k: v for k, v in flatten(tree, buffers).items() if k not in compat.ADDED_LEAVES
    }
    monkeypatch.setattr(checkpoint_lib, "_flatten", old)
    checkpoint_lib.save(mngr, 100, state, {}, include_buffers=False)
    monkeypatch.setattr(checkpoint_lib, "_flatten", flatten)
    template = jax.eval_shape(trainer.init_all)  # as evaluate restores
    restored = checkpoint_lib.restore(mngr, 100, template, include_buffers=False)
    assert np.isnan(np.asarray(restored.curriculum.start_prob)).all()
    np.testing.assert_array_equal(restored.counters.env_steps, state.counters.env_steps)
    np.testing.assert_array_equal(
        restored.forward.actor_params["params"]["MLP_0"]["Dense_0"]["kernel"],
        state.forward.actor_params["params"]["MLP_0"]["Dense_0"]["kernel"],
    )


def test_buffers_saved_before_their_step_and_decisive_columns_resume_with_them(tmp_path, monkeypatch):
    trainer = Trainer(config_lib.load("tiny", ["seeds=1"]))
    state = trainer.init_all()
    state, _ = jax.jit(jax.vmap(trainer.chunk))(state)
    rows = np.asarray(state.forward_buffer.rows)
    old = np.concatenate([rows[..., :-3], rows[..., -2:-1]], axis=-1)  # (..., trial, label): the old layout
    mngr = checkpoint_lib.manager(tmp_path, keep=1)
    flatten = checkpoint_lib._flatten

    def old_flatten(tree, buffers):
        out = flatten(tree, buffers)
        return {k: (old if k == ".forward_buffer.rows" else v) for k, v in out.items()}

    monkeypatch.setattr(checkpoint_lib, "_flatten", old_flatten)
    checkpoint_lib.save(mngr, 100, state, {}, include_buffers=True)
    monkeypatch.setattr(checkpoint_lib, "_flatten", flatten)
    restored = checkpoint_lib.restore(mngr, 100, trainer.init_all(), include_buffers=True)
    got = restored.forward_buffer
    for column in ("obs", "action", "reward", "next_obs", "terminal", "trial", "label"):
        np.testing.assert_array_equal(getattr(got, column), getattr(state.forward_buffer, column))
    np.testing.assert_array_equal(got.step, 0)
    np.testing.assert_array_equal(got.decisive, 0)


def test_what_evaluate_cannot_read_is_one_line_and_a_failed_first_save_says_nothing_is_kept(tmp_path, capsys):
    run = tmp_path / "run"
    (run / "checkpoints" / "200.corrupt").mkdir(parents=True)  # a folder a resume set aside
    (run / "config.json").write_text("{damaged")
    assert evaluate.main([str(run / "checkpoints" / "200.corrupt")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not a checkpoint of a step" in err[0], err
    assert evaluate.main([str(run)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "config.json is damaged" in err[0], err
    kept = checkpoint_lib._what_is_kept(checkpoint_lib.manager(tmp_path / "empty", keep=3), 200)
    assert kept.startswith("no checkpoint was saved before it, so nothing of the run is kept")


def test_sizes_are_said_in_the_unit_that_fits():
    assert checkpoint_lib.size(640 * 2**10) == "640 KiB"
    assert checkpoint_lib.size(12.3 * 2**20) == "12.3 MiB"
    assert checkpoint_lib.size(1.5 * 2**30) == "1.50 GiB"
    assert checkpoint_lib.size(1000) == "1000 bytes"
