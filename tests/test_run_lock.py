"""A run directory belongs to one process while it runs (issue 46): a second start or a resume is
refused in one line, readers keep working, and a killed run's lock dies with it. The waits follow
the run's progress (files it writes), with a generous bound only against a hang."""

import json
import os
import signal
import subprocess
import sys
import time

import jax
import pytest

from arl_jax import plot, train
from arl_jax.run.run_dir import RunDirectory

TINY = ["--config", "tiny", "--no-progress"]
HANG = 900  # seconds: a bound against a hung process, not a timing


def _start(run, *extra):
    argv = [sys.executable, "-m", "arl_jax.train", *TINY, "--out", str(run), *extra]
    # The tests' compile cache (conftest.py), so the tiny programs compile once across these runs.
    cache = {
        "JAX_COMPILATION_CACHE_DIR": jax.config.jax_compilation_cache_dir,
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0.5",
    }
    env = {**os.environ, **cache}
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def _wait_for(proc, condition):
    deadline = time.time() + HANG
    while not condition():
        assert proc.poll() is None, proc.communicate()[1][-2000:]
        assert time.time() < deadline, "no progress"
        time.sleep(0.05)


@pytest.mark.heavy  # two runs at once (about 55 s on two cores): run after the default suite
def test_a_second_run_or_resume_is_refused_while_the_first_runs_and_plot_reads_it(tmp_path, capsys):
    run = tmp_path / "same"
    first = _start(run, "--steps", "600")
    _wait_for(first, lambda: RunDirectory(run).running_holder() is not None)
    assert train.main([*TINY, "--out", str(run)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"in use by process {first.pid} (started " in err, err
    _wait_for(first, lambda: (run / "metrics.jsonl").is_file() and (run / "config.json").is_file())
    before = (run / "config.json").read_text()
    assert train.main(["--resume", str(run), "--steps", "2400", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert f"in use by process {first.pid}" in err and len(err.splitlines()) == 1, err
    assert (run / "config.json").read_text() == before
    assert plot.main([str(run), "--out", str(tmp_path / "plots")]) == 0
    assert "still being written" in capsys.readouterr().err
    _, err = first.communicate(timeout=HANG)
    assert first.returncode == 0, err[-2000:]
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    pairs = [(r["step"], r["seed"]) for r in rows]
    assert len(pairs) == len(set(pairs)) == 4 * 2, pairs  # steps 0, 200, 400, 600; 2 seeds; once each
    assert RunDirectory(run).running_holder() is None  # the lock went with its process
    # A resume refused for its steps leaves the run as it was (it could be resumed later), its lock
    # file included.
    before = (run / "config.json").read_text()
    lock = (run / "run.lock").stat().st_mtime_ns, (run / "run.lock").read_bytes()
    assert train.main(["--resume", str(run), "--steps", "200", "--no-progress"]) == 2
    assert "has done 600 steps; --steps 200 is fewer: give at least 600" in capsys.readouterr().err
    assert (run / "config.json").read_text() == before
    # A damaged complete row is one line naming the file and line; the run stays as it was.
    lines = (run / "metrics.jsonl").read_text().splitlines()
    lines[2] = '{"step": 200, damaged}'
    (run / "metrics.jsonl").write_text("\n".join(lines) + "\n")
    assert train.main(["--resume", str(run), "--steps", "800", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert (
        err
        == f"error: {run / 'metrics.jsonl'}: line 3 is not a JSON row (damaged); remove or repair that line"
    )
    assert (run / "config.json").read_text() == before
    assert ((run / "run.lock").stat().st_mtime_ns, (run / "run.lock").read_bytes()) == lock


def test_a_run_killed_with_sigkill_can_be_resumed_at_once(tmp_path, capsys):
    run = tmp_path / "killed"
    proc = _start(run, "--steps", "400")
    _wait_for(proc, lambda: RunDirectory(run).has_checkpoint())
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=HANG)
    # The lock died with the process: a resume is accepted (its config check passes and the lock
    # is free to take; the resume itself is tests/test_checkpoint.py's).
    assert RunDirectory(run).running_holder() is None
    cfg, _, _ = train.resume_config(run, None, [], {})
    assert cfg.steps == 400
    directory = RunDirectory(run)
    directory.lock()
    directory.unlock()
