import dataclasses

import pytest

from arl_jax import config as config_lib


def test_defaults_are_the_papers_table():
    cfg = config_lib.Config()
    assert cfg.forward.hidden_sizes == (512, 512) and cfg.disc.hidden_sizes == (512, 512)
    assert cfg.batch_size == 256 and cfg.buffer.capacity == 5_000_000
    assert cfg.forward.discount == 0.99 and cfg.forward.tau == 0.005 and cfg.forward.alpha == 0.4
    assert cfg.reset.learning_rate == 3e-5 and cfg.forward.learning_rate == 1e-4
    assert cfg.disc.learning_rate == 1e-4 and cfg.rnd.learning_rate == 1e-4
    assert (cfg.curriculum.lambda1, cfg.curriculum.lambda2) == (0.3, 0.7)
    # Algorithm 1's forward phase, standard SAC critics, a novelty reward that keeps its scale.
    assert cfg.curriculum.trial_end == "horizon" and cfg.forward.entropy_backup is None
    assert cfg.rnd.reward_scale == "recent"


def test_file_then_overrides():
    cfg = config_lib.load("tiny", ["curriculum.lambda1=0.1", "forward.hidden_sizes=8,8", "seeds=3"])
    assert cfg.curriculum.lambda1 == 0.1 and cfg.forward.hidden_sizes == (8, 8) and cfg.seeds == 3
    assert cfg.batch_size == 16  # from configs/tiny.toml
    assert config_lib.from_dict(config_lib.to_dict(cfg)) == cfg


def test_unknown_key_names_the_valid_ones():
    with pytest.raises(config_lib.ConfigError, match="curriculum.lambda1") as e:
        config_lib.load(None, ["curriculum.lambda3=0.2"])
    assert "curriculum.lambda3" in str(e.value)


@pytest.mark.parametrize(
    "override, message",
    [
        ("curriculum.lambda1=0.9", "lambda1"),  # above lambda2
        ("curriculum.lambda2=1.5", "lambda2"),
        ("seeds=0", "seeds"),
        ("batch_size=abc", "batch_size"),
        ("chunk_steps=3000", "chunk_steps"),
        ("scan_unroll=0", "scan_unroll"),
        ("forward.learning_rate=-1", "learning_rate"),
        ("forward=3", "section"),
    ],
)
def test_impossible_values_are_rejected(override, message):
    with pytest.raises(config_lib.ConfigError, match=message):
        config_lib.load(None, [override])


def test_missing_config_file_lists_available():
    with pytest.raises(config_lib.ConfigError, match="tiny"):
        config_lib.load("no_such_config")


def test_phase_lengths_default_to_the_horizon():
    d = config_lib.derived(config_lib.Config(steps=10_000), max_episode_steps=500)
    assert (d.reset_steps, d.forward_steps, d.buffer_capacity) == (500, 500, 10_000)
    with pytest.raises(config_lib.ConfigError, match="one trial fits"):
        config_lib.derived(config_lib.Config(steps=100), max_episode_steps=500)


def test_a_toml_syntax_error_names_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("seeds = = 3\n")
    with pytest.raises(config_lib.ConfigError, match=r"bad\.toml: not valid TOML: .*line 1"):
        config_lib.load(bad)


def test_the_speed_options_are_one_section_and_their_old_top_level_keys_still_load():
    cfg = config_lib.load("tiny", ["speed.scan_unroll=2"])
    assert cfg.speed.chunk_steps == 100 and cfg.speed.scan_unroll == 2 and not cfg.speed.chunk_auto
    saved = config_lib.to_dict(cfg)
    assert "chunk_steps" not in saved and saved["speed"]["chunk_steps"] == 100
    # A --set, a keyword and a config.json of a run from before the section, by the old names.
    old = config_lib.load("tiny", ["chunk_steps=50", "compute_dtype=bfloat16"], scan_unroll=3)
    assert (old.speed.chunk_steps, old.speed.compute_dtype, old.speed.scan_unroll) == (50, "bfloat16", 3)
    moved = {k: v for k, v in saved["speed"].items() if k in config_lib.MOVED_KEYS}
    flat = {k: v for k, v in saved.items() if k != "speed"} | moved | {"chunk_steps": 20, "devices": 1}
    assert config_lib.from_dict(flat).speed == dataclasses.replace(cfg.speed, chunk_steps=20, devices=1)
    with pytest.raises(config_lib.ConfigError, match="speed.chunk_steps"):
        config_lib.load("tiny", ["speed.chunk_steps=0"])


def test_a_saved_run_is_read_as_the_maze_it_trained_on(tmp_path):
    """A run's config.json names its env as it was called then; its recorded layout says which maze
    that is now (the plus left maze2d_4way for maze2d_4way_plus and the diamond for maze2d_4way_diamond;
    the diamond with a tail was screened as maze2d_4way_diamond_tail and is maze2d_4way; before
    2026-12-18 no layout was recorded and the mazes were the _long ones)."""
    import json

    from arl_jax.run.saved import read_meta
    from envs.maze import LAYOUTS

    def env_read(layout, env="maze2d_4way"):
        (tmp_path / "config.json").write_text(
            json.dumps({"config": {"env": env}, "env": {} if layout is None else {"layout": layout}})
        )
        return read_meta(tmp_path)["config"]["env"]

    assert env_read(list(LAYOUTS["4way_plus"])) == "maze2d_4way_plus"
    assert env_read(list(LAYOUTS["4way_diamond"])) == "maze2d_4way_diamond"
    assert env_read(list(LAYOUTS["4way"])) == "maze2d_4way"
    assert env_read(list(LAYOUTS["4way"]), env="maze2d_4way_diamond_tail") == "maze2d_4way"
    assert env_read(None) == "maze2d_4way_long"


def test_a_run_saved_before_the_scaled_temperature_keeps_table_one_alpha(tmp_path):
    """The forward temperature scales with the action size by default; a run saved before the key
    existed trained on Table I's alpha as is, and is read back so (a later key's value is kept)."""
    import json

    from arl_jax.run.saved import read_meta

    def scaled(forward):
        (tmp_path / "config.json").write_text(
            json.dumps({"config": {"env": "dclaw_pose", "forward": forward}})
        )
        return read_meta(tmp_path)["config"]["forward"]["scale_alpha_by_action_size"]

    assert config_lib.Config().forward.scale_alpha_by_action_size is True
    assert scaled({"alpha": 0.4}) is False
    assert scaled({"alpha": 0.4, "scale_alpha_by_action_size": True}) is True
