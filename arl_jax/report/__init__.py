"""What ``python -m arl_jax.plot`` makes from run directories: figures, tables, the runs they read."""
