"""arl-jax: autonomous (reset-free) RL with a self-supervised curriculum, end to end in JAX."""

__version__ = "0.1.0"

import envs as _envs  # noqa: E402,F401  (first, so MuJoCo's headless GL default is set before any import)
