"""Each method's rule on hand-built signals: when the reset phase ends, when MR goes up."""

import jax.numpy as jnp
import pytest

from arl_jax import config as config_lib
from arl_jax.algorithm.curriculum import RULES, Limits, Signals, band_contains, get_rule

T = 5


def limits(lambdas=(0.3, 0.7)):
    return Limits(
        lambda1=jnp.float32(lambdas[0]),
        lambda2=jnp.float32(lambdas[1]),
        max_reset_steps=jnp.int32(T),
        q_min=jnp.float32(-10.0),
    )


def sig(c=0.5, steps=0, home=False, q=0.0, lambdas=(0.3, 0.7)):
    """A rule's two arguments: what it measures and what it compares that with."""
    measured = Signals(
        disc_prob=jnp.float32(c),
        reset_steps=jnp.int32(steps),
        in_initial_region=jnp.bool_(home),
        reset_q=jnp.float32(q),
    )
    return measured, limits(lambdas)


class Env:
    """Says which sampler a manual reset asked for."""

    def sample_initial_state(self, key):
        return "initial"

    def sample_valid_state(self, key):
        return "valid"


def rewards(rule):
    """The reset reward at novelty 0.25, back home and away."""
    return [float(rule.reset_reward(jnp.float32(0.25), jnp.bool_(home))) for home in (True, False)]


def yes(x):
    return bool(x)


def test_unknown_method_lists_the_valid_ones():
    with pytest.raises(ValueError, match="lnt"):
        get_rule("ppo")
    assert set(RULES) == {"ours", "r3l", "reset_rl", "oracle_rl", "lnt"}


def test_ours_hands_over_inside_the_band_or_after_t_reset():
    rule = RULES["ours"]
    assert all(yes(rule.hand_over(*sig(c))) for c in (0.3, 0.5, 0.7))
    assert not yes(rule.hand_over(*sig(0.29))) and not yes(rule.hand_over(*sig(0.71, steps=T - 1)))
    assert yes(rule.hand_over(*sig(0.99, steps=T)))
    assert yes(rule.manual_reset_after_trial(jnp.bool_(False)))
    assert not yes(rule.manual_reset_after_trial(jnp.bool_(True)))
    assert not yes(rule.lnt_abort(*sig(q=-1e9)))
    assert not yes(rule.manual_reset_after_reset_step(jnp.int32(T), jnp.bool_(False), limits()))
    assert rewards(rule) == [0.25, 0.25] and rule.manual_reset_state(Env(), None) == "initial"


def test_the_none_range_never_checks_the_discriminator():
    rule = RULES["ours"]
    none = (float("nan"), float("nan"))
    assert not yes(rule.hand_over(*sig(0.5, steps=T - 1, lambdas=none)))
    assert yes(rule.hand_over(*sig(0.5, steps=T, lambdas=none)))
    assert not yes(band_contains(0.5, jnp.nan, jnp.nan))


def test_r3l_resets_for_exactly_t_reset_steps_and_ignores_c():
    rule = RULES["r3l"]
    assert not yes(rule.hand_over(*sig(0.5, steps=T - 1)))
    assert yes(rule.hand_over(*sig(0.0, steps=T)))
    assert yes(rule.manual_reset_after_trial(jnp.bool_(False)))
    assert not yes(rule.manual_reset_after_trial(jnp.bool_(True)))
    assert rewards(rule) == [0.25, 0.25]


@pytest.mark.parametrize("name, target", [("reset_rl", "initial"), ("oracle_rl", "valid")])
def test_episodic_methods_reset_manually_after_every_episode(name, target):
    rule = RULES[name]
    assert not rule.has_reset_phase
    assert yes(rule.hand_over(*sig(0.0, steps=0)))
    assert yes(rule.manual_reset_after_trial(jnp.bool_(True)))
    assert yes(rule.manual_reset_after_trial(jnp.bool_(False)))
    assert rule.manual_reset_state(Env(), None) == target


def test_lnt_aborts_on_low_reset_value_and_resets_manually_only_when_it_cannot_return():
    rule = RULES["lnt"]
    assert yes(rule.lnt_abort(*sig(q=-10.5))) and not yes(rule.lnt_abort(*sig(q=-9.5)))
    assert yes(rule.hand_over(*sig(steps=1, home=True)))
    assert not yes(rule.hand_over(*sig(0.5, steps=T - 1, home=False)))  # C plays no part
    assert not yes(rule.manual_reset_after_trial(jnp.bool_(False)))
    assert yes(rule.manual_reset_after_reset_step(jnp.int32(T), jnp.bool_(False), limits()))
    assert not yes(rule.manual_reset_after_reset_step(jnp.int32(T), jnp.bool_(True), limits()))
    assert not yes(rule.manual_reset_after_reset_step(jnp.int32(T - 1), jnp.bool_(False), limits()))
    assert rewards(rule) == [0.0, -1.0]
    cfg = config_lib.load(None, ["lnt.attempts=3", "reset.discount=0.5", "lnt.safety=0.3"])
    assert rule.reset_phase_limit(cfg, T) == 3 * T and RULES["ours"].reset_phase_limit(cfg, T) == T
    assert rule.abort_threshold(cfg, 2) == pytest.approx(-0.7 * 1.5)  # -(1 - safety)(1 + 0.5)


@pytest.mark.parametrize("forward_action, hands_over", [(False, False), (True, True)], ids=["pi_r", "pi_f"])
def test_the_band_is_checked_at_the_action_its_key_names(forward_action, hands_over):
    """pi_f and pi_r point opposite ways and C tells them apart: C(s, a_f) = 0.5 lies in the band,
    C(s, a_r) = 0.007 below it, so only the forward action's score hands over."""
    import jax

    from arl_jax.algorithm.step import Actions, Roles
    from arl_jax.algorithm.trainer import Trainer

    option = f"curriculum.score_with_forward_action={str(forward_action).lower()}"
    trainer = Trainer(config_lib.load("tiny", [option]))
    trainer.disc.prob = lambda state, obs, action: jax.nn.sigmoid(5.0 * action[..., 0])
    state = trainer.init(jax.random.PRNGKey(0))
    actions = Actions(forward=jnp.zeros(2), reset=-jnp.ones(2), warm=jnp.bool_(False))
    phase = trainer.decide_phase(state, Roles(state.forward, state.reset), actions)
    assert bool(phase.hand_over) is hands_over
    expected = 0.5 if forward_action else float(jax.nn.sigmoid(-5.0))
    assert float(phase.disc_prob) == pytest.approx(expected, rel=1e-6)


def test_a_state_only_discriminator_ignores_the_action_in_training_and_in_the_check():
    import jax

    from arl_jax.learners.discriminator import Discriminator

    cfg = config_lib.load("tiny", ["disc.inputs=state"]).disc
    disc = Discriminator(2, 2, cfg)
    state = disc.init(jax.random.PRNGKey(0))
    obs = jnp.ones((3, 2))
    a, b = jnp.ones((3, 2)), -jnp.ones((3, 2))
    assert jnp.array_equal(disc.prob(state, obs, a), disc.prob(state, obs, b))
    trained_a, _ = disc.update(state, obs, a, jnp.ones(3), jnp.ones(3))
    trained_b, _ = disc.update(state, obs, b, jnp.ones(3), jnp.ones(3))
    assert jax.tree.all(jax.tree.map(jnp.array_equal, trained_a.params, trained_b.params))
    paper = Discriminator(2, 2, config_lib.load("tiny").disc)  # C(s, a): the action matters
    assert not jnp.array_equal(paper.prob(state, obs, a), paper.prob(state, obs, b))
    with pytest.raises(config_lib.ConfigError, match="disc.inputs must be one of state_action, state"):
        config_lib.load("tiny", ["disc.inputs=action"])
