"""Stops and faults before, during and after training: what is left behind and what is said."""

import logging
import os
import signal
import subprocess
import sys
import tempfile
import time

import jax
import pytest

from arl_jax import plot, train
from arl_jax.run import runner

TINY = ["--config", "tiny", "--no-progress"]


def test_a_stop_before_training_saves_nothing_says_so_and_leaves_no_run(tmp_path, monkeypatch, capsys):
    run = tmp_path / "run"
    original = runner.Run.log_step

    def log_then_interrupt(self, stopped=False):
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C while the step-0 evaluation is in flight
        return original(self, stopped)

    monkeypatch.setattr(runner.Run, "log_step", log_then_interrupt)
    assert train.main([*TINY, "--out", str(run)]) == 130
    err = capsys.readouterr().err
    assert "Ctrl-C: stopping before training starts (nothing to save)" in err
    assert "stopped before the first chunk: nothing to save" in err and "checkpoint saved" not in err
    assert not run.exists()
    monkeypatch.setattr(runner.Run, "log_step", original)
    assert train.main([*TINY, "--out", str(run)]) == 0  # the same --out, with nothing to delete by hand


def test_a_signal_handler_builds_nothing_that_can_fail_where_it_lands(monkeypatch, capsys):
    """A handler runs inside whatever code it interrupts; tqdm's lazily built write lock (an import
    and a semaphore) once failed there, in a gc callback during a compile, and printed a traceback."""
    from tqdm import tqdm
    from tqdm.std import TqdmDefaultWriteLock

    from arl_jax.run.stops import StopRequest

    monkeypatch.delattr(tqdm, "_lock", raising=False)  # as in a fresh process before the first bar

    def fails(self):
        raise RuntimeError("built inside a signal handler")

    with StopRequest() as stop:
        monkeypatch.setattr(TqdmDefaultWriteLock, "__init__", fails)
        stop.training = True
        stop._handle(signal.SIGINT, None)
    assert stop.requested and "Ctrl-C: stopping after the chunk in flight" in capsys.readouterr().err


def test_a_rejected_run_leaves_nothing_behind_and_keeps_what_was_there(tmp_path, capsys):
    run = tmp_path / "run"
    assert train.main([*TINY, "--steps", "450", "--out", str(run)]) == 2  # not a multiple of the chunk
    assert "must be a multiple of speed.chunk_steps" in capsys.readouterr().err and not run.exists()
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    assert train.main([*TINY, "--steps", "450", "--out", str(mine)]) == 2
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]


def test_a_run_killed_before_its_first_chunk_can_be_started_again_in_its_folder(tmp_path, capsys, caplog):
    run = tmp_path / "run"
    assert train.main([*TINY, "--out", str(run)]) == 0
    # What a kill -9 during the first compile leaves: the config and the step-0 rows, no checkpoint.
    rows = [line for line in (run / "metrics.jsonl").read_text().splitlines() if '"step": 0,' in line]
    for folder in (run / "checkpoints").iterdir():
        subprocess.run(["rm", "-r", str(folder)], check=True)
    (run / "metrics.jsonl").write_text("\n".join(rows) + "\n")
    assert train.main([*TINY, "--out", str(run)]) == 0
    # One that trained is never overwritten; the refusal, and a resume of the finished run, touch
    # no file (run.lock included) and say so in one line.
    capsys.readouterr()
    before = {p.name: (p.stat().st_mtime_ns, p.stat().st_size) for p in run.iterdir()}
    assert train.main([*TINY, "--out", str(run)]) == 2
    assert "already holds a run" in capsys.readouterr().err
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        assert train.main(["--resume", str(run), "--no-progress"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "has trained all its 400 steps: nothing to do" in err[0], err
    assert not caplog.records, [r.getMessage() for r in caplog.records]  # Orbax's absl warnings too
    assert {p.name: (p.stat().st_mtime_ns, p.stat().st_size) for p in run.iterdir()} == before


def test_unwritable_plot_and_heatmap_paths_name_the_real_cause(tmp_path, capsys):
    from arl_jax import evaluate

    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text('{"config": {"env": "maze2d_1way", "seeds": 1}, "env": {"layout": []}}')
    (run / "metrics.jsonl").write_text('{"step": 0, "seed": 0}\n')
    assert plot.main([str(run), "--out", str(blocker / "plots")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{blocker} is a file, not a folder" in err
    assert evaluate.main([str(run), "--heatmap", str(blocker / "deeper" / "c.png")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{blocker} is a file, not a folder" in err and "File exists" not in err


def test_the_progress_rate_leaves_out_the_first_chunk():
    import io

    from tqdm import tqdm

    screen = io.StringIO()
    bar = tqdm(total=1000, disable=False, file=screen)
    time.sleep(0.5)  # the first chunk: its compile
    bar.update(10)
    drawn = len(screen.getvalue())
    runner.restart_rate(bar, 10)
    assert " 0/1000" not in screen.getvalue()[drawn:]  # the count never runs backwards on screen
    for _ in range(5):
        time.sleep(0.02)
        bar.update(10)
    assert bar.format_dict["n"] == 60 and bar.format_dict["rate"] > 100  # 10 steps per 0.02 s, not 0.5 s


def _start(run):  # a run too long to end before it is stopped
    argv = [sys.executable, "-m", "arl_jax.train", *TINY, "--steps", "1000000", "--out", str(run)]
    env = {
        **os.environ,
        "JAX_COMPILATION_CACHE_DIR": os.path.join(tempfile.gettempdir(), "arl_jax_stops_cache"),
    }
    return subprocess.Popen(argv, env=env, stderr=subprocess.PIPE, text=True)


@pytest.mark.heavy  # the slowest of the default checks: the README's test command runs it after the rest
@pytest.mark.parametrize("signals", [1, 2], ids=["one signal", "a second one"])
def test_signals_while_it_compiles_never_crash_or_lie(tmp_path, signals):
    """Three runs, sent Ctrl-C 0, 1 and 2 s after its run directory appears (tracing and compiling),
    and with ``signals=2`` Ctrl-C again 0.3 s later: every one exits 130 without a traceback or a
    crash, and what it says matches what it left. (Three, not more: each compiles at once on the
    tests' two cores.)"""
    runs = [tmp_path / f"run{i}" for i in range(3)]
    procs = [_start(run) for run in runs]
    pending = dict(zip(runs, procs, strict=True))
    deadline = time.time() + 900  # a bound against a hang: the waits follow the runs
    sent = {}
    while pending and time.time() < deadline:
        for run, proc in list(pending.items()):
            if proc.poll() is not None:
                del pending[run]
            elif (run / "config.json").exists() and run not in sent:
                sent[run] = time.time() + 1.0 * runs.index(run)  # 0, 1, 2 s later
            elif run in sent and time.time() >= sent[run]:
                proc.send_signal(signal.SIGINT)
                if signals == 2:
                    time.sleep(0.3)
                    proc.send_signal(signal.SIGINT)
                del pending[run]
        time.sleep(0.05)
    for run, proc in zip(runs, procs, strict=True):
        _, err = proc.communicate(timeout=900)
        assert proc.returncode == 130, (run.name, proc.returncode, err[-2000:])
        assert "Traceback" not in err and "Segmentation" not in err, err[-2000:]
        saved = (run / "checkpoints").is_dir() and any(
            p.name.isdigit() for p in (run / "checkpoints").iterdir()
        )
        if "checkpoint saved" in err:  # the stop came once the first chunk ran
            assert saved, err[-2000:]
        else:  # before it: nothing saved, and nothing left
            assert not run.exists() and not saved, err[-2000:]
            said = "nothing to save" in err or "quitting now; the newest checkpoint is none yet" in err
            assert said, err[-2000:]


@pytest.mark.heavy  # a run, then a resume in a new process (about 45 s on two cores): after the default suite
def test_a_corrupt_checkpoint_is_one_line_whatever_orbax_and_tensorstore_print(tmp_path):
    """A buffer array file of the newest checkpoint cut to 100 bytes: resume skips it in one line
    (and says where it resumes), with nothing from Orbax, TensorStore or asyncio on the process's
    stderr, up to and through its exit."""
    run = tmp_path / "run"
    assert train.main([*TINY, "--out", str(run)]) == 0
    arrays = sorted(
        (run / "checkpoints" / "400" / "buffers" / "d").iterdir(), key=lambda p: -p.stat().st_size
    )
    with open(arrays[0], "r+b") as f:
        f.truncate(100)
    argv = [sys.executable, "-m", "arl_jax.train", "--resume", str(run), "--steps", "600", "--no-progress"]
    cache = {  # the tests' compile cache (conftest.py): the tiny programs compiled above
        "JAX_COMPILATION_CACHE_DIR": jax.config.jax_compilation_cache_dir,
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0.5",
    }
    env = {**os.environ, **cache}
    done = subprocess.run(argv, capture_output=True, text=True, timeout=900, env=env)  # a hang bound
    assert done.returncode == 0, done.stderr[-2000:]
    lines = [line for line in done.stderr.splitlines() if "Failed to import warp" not in line]
    assert len(lines) == 2, lines[:20]
    assert lines[0].startswith("skipped: checkpoint step 400") and lines[0].endswith("; kept as 400.corrupt")
    assert (
        lines[1]
        == "resuming from the checkpoint at step 200 of 600; dropped the 2 metric rows logged after it"
    )


def test_a_full_disk_at_a_save_is_one_line_keeps_the_older_checkpoint_and_resumes(
    tmp_path, monkeypatch, capsys
):
    """Room for the checkpoint at step 200, none at step 400 (the disk's free space as the save
    sees it): the run stops with exit 3 and one line saying what is kept and how to go on; no
    partial checkpoint stays; once there is room, --resume continues from step 200."""
    import collections
    import shutil

    from arl_jax.run import checkpoint

    real = shutil.disk_usage
    saves = []

    def usage(path):
        saves.append(path)
        total, used, free = real(path)
        return collections.namedtuple("usage", "total used free")(
            total, used, free if len(saves) < 2 else 1000
        )

    monkeypatch.setattr(checkpoint.shutil, "disk_usage", usage)
    run = tmp_path / "run"
    assert train.main([*TINY, "--out", str(run)]) == train.DISK_FULL
    err = [line for line in capsys.readouterr().err.splitlines() if "warp" not in line]
    assert len(err) == 1, err
    assert "no room for the checkpoint at step 400" in err[0] and "1000 bytes are free" in err[0], err
    assert (
        "kept: the checkpoint at step 200 and the metrics so far; free space, then continue "
        f"with --resume {run}" in err[0]
    )
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["200"]
    monkeypatch.setattr(checkpoint.shutil, "disk_usage", real)
    assert train.main(["--resume", str(run), "--no-progress"]) == 0
    assert "resuming from the checkpoint at step 200 of 400" in capsys.readouterr().err


def test_a_full_disk_while_a_metric_row_is_written_is_one_line_with_the_disk_full_code(
    tmp_path, monkeypatch, capsys
):
    import errno

    def full(*args, **kwargs):  # what MetricLog.write raises when the disk is full mid-row
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "run" / "metrics.jsonl"))

    monkeypatch.setattr(runner, "train", full)
    assert train.main([*TINY, "--out", str(tmp_path / "run")]) == train.DISK_FULL
    err = [line for line in capsys.readouterr().err.splitlines() if "warp" not in line]
    assert len(err) == 1 and "metrics.jsonl: no space left on the disk" in err[0], err


def test_the_eta_is_timed_from_after_the_compiles_a_new_or_resumed_run_makes(tmp_path, monkeypatch):
    """The bar's rate restarts after the first chunk (its compile); a resumed run's also after its
    first evaluation, which that process compiles (a new run's compiled at step 0, before training)."""
    restarts = []
    real = runner.restart_rate
    monkeypatch.setattr(runner, "restart_rate", lambda bar, step: (restarts.append(step), real(bar, step)))
    run = tmp_path / "run"
    assert train.main([*TINY, "--out", str(run), "--steps", "400"]) == 0
    assert restarts == [100]  # chunks of 100 steps
    restarts.clear()
    assert train.main(["--resume", str(run), "--steps", "600", "--no-progress"]) == 0
    assert restarts == [500, 600]  # after the first chunk, and after the evaluation at 600


@pytest.mark.parametrize("delay", [0.3, 1.0, 2.0])
def test_a_ctrl_c_in_the_first_seconds_stops_at_once_in_one_line(tmp_path, delay):
    """From process start on (imports, config, the run's set-up and compile): exit 130 within
    seconds, one line said, no run directory left."""
    run = tmp_path / "run"
    proc = _start(run)
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    lines = [line for line in err.splitlines() if line.strip() and "Failed to import" not in line]
    assert proc.returncode == 130, err[-2000:]
    assert len(lines) == 1 and "Ctrl-C: stopped before" in lines[0], err[-2000:]
    assert not run.exists()


@pytest.mark.heavy  # a run, then a resume in a new process (about 30 s on two cores): after the default suite
def test_a_ctrl_c_while_a_resume_compiles_leaves_the_run_as_it_was(tmp_path):
    """A resume rewrites the config, drops rows and opens new event files before its compile; a
    stop before it trains puts every file back as it was, in one line and exit 130."""
    run = tmp_path / "run"
    assert train.main([*TINY, "--out", str(run)]) == 0

    def contents():
        return {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}

    before = contents()
    argv = [sys.executable, "-m", "arl_jax.train", "--resume", str(run), "--steps", "800", "--no-progress"]
    env = {
        **os.environ,
        "JAX_COMPILATION_CACHE_DIR": os.path.join(tempfile.gettempdir(), "arl_jax_stops_cache"),
    }
    proc = subprocess.Popen(argv, env=env, stderr=subprocess.PIPE, text=True)
    said = []
    while not any("resuming from the checkpoint at step 400" in line for line in said):
        line = proc.stderr.readline()
        assert line, said  # the process ended before it said where it resumes
        said.append(line)
    proc.send_signal(signal.SIGINT)  # its state restored, its chunk not yet compiled
    _, rest = proc.communicate(timeout=120)
    assert proc.returncode == 130, rest[-2000:]
    assert "stopped before training started (nothing to save)" in rest and "checkpoint saved" not in rest
    assert contents() == before
