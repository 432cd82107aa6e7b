"""Seeds sharded over devices: 4 fake CPU devices give the same results as one, and resume on one."""

import json
import os
import shutil
import socket
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest
from stepping import metric_rows

from arl_jax import train
from arl_jax.algorithm import sharding
from arl_jax.run import distributed

TINY = ["--config", "tiny", "--seeds", "4", "--no-progress"]


def assert_rows_close(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x.keys() == y.keys()
        for k in x:
            if isinstance(x[k], float) and isinstance(y[k], float):
                np.testing.assert_allclose(x[k], y[k], rtol=1e-4, atol=1e-6, err_msg=k)
            else:
                assert x[k] == y[k], k


def test_device_count_divides_the_seeds(capsys):
    assert sharding.device_count_for(16, None, available=4) == 4
    assert sharding.device_count_for(10, None, available=4) == 2
    assert "10 seeds use 2 of 4 devices" in capsys.readouterr().err
    assert sharding.device_count_for(7, None, available=4) == 1
    assert sharding.device_count_for(12, 3, available=4) == 3
    with pytest.raises(sharding.ShardingError, match="10 seeds do not divide over 4 devices"):
        sharding.device_count_for(10, 4, available=4)
    with pytest.raises(sharding.ShardingError, match="2 device"):
        sharding.device_count_for(8, 4, available=2)


def test_no_coordinator_means_single_host(monkeypatch):
    monkeypatch.delenv("ARL_COORDINATOR", raising=False)
    assert distributed.initialize_distributed() is False


@pytest.mark.slow  # about 110 s on two cores from a cold cache; the default suite must stay under 10 minutes
def test_four_devices_equal_one_and_resume_on_one(tmp_path):
    four = tmp_path / "four"
    # 4 seeds on 4 fake CPU devices, in a process that sees 4 devices; jax.distributed's
    # single-process path runs first, as a multi-host launch would.
    script = textwrap.dedent(
        f"""
        import jax, socket
        from arl_jax.run import distributed
        from arl_jax import train
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0)); port = s.getsockname()[1]
        assert distributed.initialize_distributed(f"127.0.0.1:{{port}}", 1, 0)
        assert jax.device_count() == 4 and jax.process_count() == 1
        assert train.main({TINY + ["--out", str(four)]!r}) == 0
        """
    )
    env = {
        **os.environ,
        "XLA_FLAGS": "--xla_force_host_platform_device_count=4",
        "JAX_PLATFORMS": "cpu",
        "JAX_COMPILATION_CACHE_DIR": jax.config.jax_compilation_cache_dir,  # as conftest's
    }
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-3000:]
    assert json.loads((four / "config.json").read_text())["devices"] == 4

    # The checkpoint written on 4 devices at step 200 resumes here, on one device, and steps
    # 200-400 computed on one device equal those computed on four. CPU thread pools differ
    # between the two processes, so floats agree to rounding, counts exactly.
    resumed = tmp_path / "resumed"
    shutil.copytree(four, resumed)
    shutil.rmtree(resumed / "checkpoints" / "400")
    assert train.main(["--resume", str(resumed), "--no-progress"]) == 0
    assert_rows_close(metric_rows(resumed / "metrics.jsonl"), metric_rows(four / "metrics.jsonl"))


@pytest.mark.heavy  # three JAX processes on two cores (about 1-4 minutes): run after the default suite
def test_two_processes_equal_one_process_on_two_devices(tmp_path):
    """A multi-host run from the command line: two processes on localhost, one CPU device each
    (jax.distributed, gloo collectives), one seed each, write the same metrics as one process whose
    two devices run the same two seeds (the same per-device programs, so the same floats)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {
        **os.environ,
        "JAX_PLATFORMS": "cpu",
        "JAX_COMPILATION_CACHE_DIR": jax.config.jax_compilation_cache_dir,  # as conftest's
    }
    run = [
        sys.executable,
        "-m",
        "arl_jax.train",
        "--config",
        "tiny",
        "--seeds",
        "2",
        "--steps",
        "200",
        "--no-progress",
    ]
    hosts = [
        subprocess.Popen(
            run
            + [
                "--out",
                str(tmp_path / "hosts"),
                "--coordinator",
                f"127.0.0.1:{port}",
                "--num-processes",
                "2",
                "--process-id",
                str(i),
            ],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for i in (0, 1)
    ]
    one = subprocess.run(
        run + ["--out", str(tmp_path / "one")],
        env={**env, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"},
        capture_output=True,
        text=True,
    )
    outputs = [p.communicate()[0] for p in hosts]
    assert [p.returncode for p in hosts] == [0, 0], outputs[0][-2000:] + outputs[1][-2000:]
    assert one.returncode == 0, one.stderr[-2000:]
    assert json.loads((tmp_path / "hosts" / "config.json").read_text())["devices"] == 2
    rows = metric_rows(tmp_path / "hosts" / "metrics.jsonl")
    assert {r["seed"] for r in rows} == {0, 1}
    assert rows == metric_rows(tmp_path / "one" / "metrics.jsonl")
