import subprocess
import sys

import pytest

from arl_jax import config as config_lib
from arl_jax import train


def test_cli_rejects_unknown_keys_and_envs(tmp_path, capsys):
    assert train.main(["--config", "tiny", "--set", "curriculum.lamda1=0.2", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "curriculum.lamda1" in err and "curriculum.lambda1" in err
    assert train.main(["--config", "tiny", "--set", "buffer.capacity=10", "--out", str(tmp_path)]) == 2
    assert "one trial fits" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--env", "maze9"], "invalid choice: 'maze9' (choose from"),
        (["--method", "sac"], "invalid choice: 'sac' (choose from 'lnt'"),
        (["--config", "{tmp}"], "is a folder"),
        (["--config", "{tmp}/bin.toml"], "bin.toml: not a text file"),
    ],
    ids=["an unknown env", "an unknown method", "a config folder", "a binary config"],
)
def test_a_bad_flag_or_config_file_is_one_line_and_exit_2(tmp_path, capsys, argv, message):
    (tmp_path / "bin.toml").write_bytes(bytes([0x9A, 0x9B, 0x3D, 0x31, 0x0A]))
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    try:
        code = train.main([*argv, "--out", str(tmp_path / "run")])
    except SystemExit as e:  # argparse's own exit, after its one line
        code = e.code
    err = [line for line in capsys.readouterr().err.splitlines() if "Failed to import" not in line]
    assert code == 2 and len(err) == 1 and message in err[0], err
    assert not (tmp_path / "run").exists()


def test_evaluate_refuses_a_huge_episode_count_in_one_line(tmp_path, capsys):
    from arl_jax import evaluate

    with pytest.raises(SystemExit) as e:
        evaluate.main([str(tmp_path), "--episodes", "1000000000"])
    assert e.value.code == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "--episodes must lie in [1, 1,000,000]" in err[0], err


def test_cli_help_lists_settable_keys():
    out = subprocess.run([sys.executable, "-m", "arl_jax.train", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "curriculum.lambda1" in out.stdout


def test_unwritable_outputs_are_one_line_errors_before_any_work(tmp_path, capsys):
    from arl_jax import evaluate

    blocker = tmp_path / "a_file"
    blocker.write_text("x")  # a path below a file cannot be created, even by root
    assert train.main(["--config", "tiny", "--out", str(blocker / "run"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot write the run directory" in err and str(blocker) in err
    for flag in ("--heatmap", "--video"):
        assert evaluate.main([str(tmp_path / "no_run"), flag, str(blocker / "out.mp4")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"cannot write {blocker / 'out.mp4'}" in err


def _wait_for_rows(path, n, proc, timeout=900):  # a bound against a hang, not a timing
    import time

    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        if path.exists() and len(path.read_text().splitlines()) >= n:
            return
        time.sleep(0.2)
    raise AssertionError(f"no {n} rows in {path} within {timeout} s")


@pytest.mark.heavy  # a run in a new process, stopped (about 35 s on two cores): after the default suite
def test_ctrl_c_says_what_it_does_and_stops_in_seconds_and_saves_are_bounded_in_time(tmp_path):
    import os
    import signal
    import tempfile
    import time

    run = tmp_path / "run"
    env = {
        **os.environ,
        "JAX_COMPILATION_CACHE_DIR": os.path.join(tempfile.gettempdir(), "arl_jax_test_xla_cache"),
    }
    sets = [
        "eval_every=1000",
        "chunk_steps=100",
        "checkpoint.every=1000000000",
        "checkpoint.every_minutes=0.01",
        "buffer.capacity=400",  # the buffers of TINY's 400 steps: its compiled programs serve
    ]
    argv = [
        sys.executable,
        "-m",
        "arl_jax.train",
        "--config",
        "tiny",
        "--steps",
        "1000000",
        "--out",
        str(run),
    ]
    argv += ["--no-progress"] + [a for s in sets for a in ("--set", s)]
    proc = subprocess.Popen(argv, env=env, stderr=subprocess.PIPE, text=True)
    _wait_for_rows(run / "metrics.jsonl", 5 * 2, proc)  # 2 seeds: the rows of steps 0 to 4000
    # Saved every 0.6 s of wall time (at chunk ends), although the step interval is a billion steps.
    steps = [int(p.name) for p in (run / "checkpoints").iterdir() if p.name.isdigit()]
    assert len(steps) >= 2 and all(s % 100 == 0 for s in steps)
    # Ctrl-C, then Ctrl-C held down: the first says what it will do, the next quits cleanly, whether
    # it came before or during the save; later ones, up to and through the process's exit, print no
    # traceback, and no half-written checkpoint is left behind.
    sent = time.time()
    proc.send_signal(signal.SIGINT)
    time.sleep(0.3)
    while proc.poll() is None and time.time() - sent < 20:
        proc.send_signal(signal.SIGINT)
        time.sleep(0.02)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and time.time() - sent < 20 and "Traceback" not in err
    said = ("stopping after the chunk in flight (", "a checkpoint is being written; the run stops")
    assert any(s in err for s in said)
    assert "quitting now; the newest checkpoint is step" in err or "checkpoint saved" in err
    assert not list((run / "checkpoints").glob("*tmp*"))


def test_without_an_accelerator_the_plain_command_trains_the_cpu_preset(monkeypatch, capsys, tmp_path):
    from arl_jax.run import runner

    started = []
    monkeypatch.setattr(train, "has_accelerator", lambda: False)
    monkeypatch.setattr(runner, "train", lambda cfg, out, **kwargs: started.append(cfg) or out)
    monkeypatch.setattr(runner, "step_seconds_estimate", lambda trainer: 0.5)
    assert train.main(["--out", str(tmp_path / "a")]) == 0
    assert started[-1].forward.hidden_sizes == (64, 64) and started[-1].env == "maze2d_4way"
    err = capsys.readouterr().err
    assert "no GPU or TPU here: the paper's settings would take about 139 hours" in err
    assert "Training the CPU preset instead" in err
    assert train.main(["--env", "maze2d_1way", "--seeds", "10", "--out", str(tmp_path / "b")]) == 0
    assert (started[-1].env, started[-1].seeds, started[-1].batch_size) == ("maze2d_1way", 10, 64)
    capsys.readouterr()
    assert train.main(["--paper", "--out", str(tmp_path / "c")]) == 0
    assert started[-1].forward.hidden_sizes == (512, 512) and started[-1] == config_lib.with_concrete_dtype(
        config_lib.Config(), "cpu"
    )
    assert "CPU preset" not in capsys.readouterr().err
    monkeypatch.setattr(train, "has_accelerator", lambda: True)
    assert train.main(["--out", str(tmp_path / "d")]) == 0 and started[-1] == config_lib.with_concrete_dtype(
        config_lib.Config(), "cpu"
    )


def test_chunks_that_would_take_long_on_this_machine_are_shortened():
    # In a run (announced and recorded): test_cli_runs_the_tiny_config_and_writes_the_run_directory.
    from arl_jax.run import runner

    cfg = config_lib.load("tiny", ["steps=400", "eval_every=200", "chunk_steps=100"])
    assert runner.chunk_for(cfg, step_s=0.001) == 100  # 0.1 s a chunk: as configured
    assert runner.chunk_for(cfg, step_s=1.0) == 2  # divides 200 and 400, fits 3 s
    assert runner.chunk_for(cfg, step_s=100.0) == 1


BAD_INPUTS = [
    (["--set", "forward.alpha=inf"], "forward.alpha must be a finite number, got inf"),
    (["--set", "forward.adam_b1=5"], "forward.adam_b1 must lie in [0, 1), got 5.0"),
    (["--set", "disc.learning_rate=nan"], "disc.learning_rate must be a finite number, got nan"),
    (["--set", "lnt.q_min=nan"], "lnt.q_min must be a finite number, got nan"),
    (["--set", "rnd.embedding_size=0"], "rnd.embedding_size must be >= 1, got 0"),
    (["--seed", "99999999999999999999999"], "seed must fit in 64 bits"),
    (["--coordinator", "127.0.0.1:9"], "--coordinator needs --num-processes N and --process-id I"),
    (["--process-id", "1"], "--num-processes and --process-id need --coordinator"),
    (["--sweep", "method="], "--sweep 'method=': give at least one value"),
    (["--steps", "100000000000000000000"], "steps must be at most 2,147,483,647 (it sizes arrays)"),
    (["--set", "forward.learning_rate=1e300"], "forward.learning_rate must fit in float32"),
    (["--set", "disc.learning_rate=3"], "disc.learning_rate must lie in (0, 1], got 3"),
    (["--set", "eval_episodes=1000000000"], "eval_episodes must be at most 1,000,000"),
    (["--set", "batch_size=1000000000"], "GiB of temporaries per device"),
]


@pytest.mark.parametrize("argv, message", BAD_INPUTS, ids=[" ".join(a) for a, _ in BAD_INPUTS])
def test_values_that_cannot_train_are_one_line_errors_before_anything_is_written(
    tmp_path, capsys, argv, message
):
    out = tmp_path / "run"
    assert train.main(["--config", "tiny", "--out", str(out), *argv]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if "warp" not in line]
    assert len(err) == 1 and message in err[0], err
    assert not out.exists()


def test_a_coordinator_that_does_not_answer_is_one_line_within_its_bound(tmp_path, capsys):
    import socket
    import time

    with socket.socket() as probe:  # a local port nothing listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    began = time.monotonic()
    argv = ["--config", "tiny", "--out", str(tmp_path / "run"), "--coordinator", f"127.0.0.1:{port}"]
    argv += ["--num-processes", "2", "--process-id", "1", "--coordinator-timeout", "3"]
    assert train.main(argv) == 2
    assert time.monotonic() - began < 60  # bounded by the timeout, not JAX's 300 s
    err = [line for line in capsys.readouterr().err.splitlines() if "warp" not in line]
    assert len(err) == 1 and f"the coordinator 127.0.0.1:{port} did not answer within 3 s" in err[0], err
    assert not (tmp_path / "run").exists()
