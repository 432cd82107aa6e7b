# Sourced by the GPU evidence scripts: start the CUDA MPS daemon, where the machine has one, so
# that several training processes' kernels can overlap on one GPU. Once per shell.
if [ -z "${ARL_MPS_TRIED:-}" ] && command -v nvidia-cuda-mps-control >/dev/null; then
  export ARL_MPS_TRIED=1 CUDA_MPS_PIPE_DIRECTORY=/tmp/mps-pipe CUDA_MPS_LOG_DIRECTORY=/tmp/mps-log
  mkdir -p "$CUDA_MPS_PIPE_DIRECTORY" "$CUDA_MPS_LOG_DIRECTORY"
  if nvidia-cuda-mps-control -d && python -c "import jax.numpy as j; j.ones(3).block_until_ready()"; then
    echo "MPS: on"
  else
    echo quit | nvidia-cuda-mps-control 2>/dev/null; unset CUDA_MPS_PIPE_DIRECTORY; echo "MPS: off"
  fi
fi
