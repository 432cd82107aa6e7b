"""The throughput benchmark and its scaling plot run end to end (tiny config, CPU)."""

import json
import sys
from pathlib import Path

import matplotlib.image

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import scaling  # noqa: E402
import throughput  # noqa: E402


def test_throughput_rows_and_the_scaling_plot(tmp_path, capsys):
    argv = ["--config", "tiny", "--seeds", "2", "--chunk", "4", "--repeats", "1", "--capacity", "256"]
    assert throughput.main([*argv, "--python-loop", "2"]) == 0
    out = capsys.readouterr().out
    rows = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    assert [r["seeds"] for r in rows] == [2]
    for r in rows:
        assert r["seed_steps_per_s"] > 0 and r["compile_s"] > 0
        assert r["state_mb_per_seed"] > 0 and r["temp_mb_per_seed"] >= 0
        assert r["python_loop"]["seed_steps_per_s"] > 0 and r["speedup_over_python_loop"] > 0

    lines = tmp_path / "tp.jsonl"
    lines.write_text(out)
    png = tmp_path / "scaling.png"
    assert scaling.main([str(lines), "--out", str(png)]) == 0
    image = matplotlib.image.imread(png)
    assert image.shape[0] > 100 and image.std() > 0
