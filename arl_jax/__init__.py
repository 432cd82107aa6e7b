"""arl-jax: autonomous (reset-free) RL with a self-supervised curriculum, end to end in JAX."""

__version__ = "0.1.0"
