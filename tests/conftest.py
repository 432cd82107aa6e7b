import os
import tempfile

# Tests run on the CPU.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# Some test modules import mujoco before envs does: pick the headless GL backend envs would pick.
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402

# Many tests compile the same tiny-config programs: share compilations across them.
jax.config.update("jax_compilation_cache_dir", os.path.join(tempfile.gettempdir(), "arl_jax_test_xla_cache"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
