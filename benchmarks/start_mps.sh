# Sourced by benchmarks/gpu.sh: CUDA MPS, where the machine has it, so that several training
# processes' kernels overlap on one GPU. A daemon already running (an earlier command of the same
# hold) is kept: its clients are the runs that train on between commands.
if [ -z "${ARL_MPS_TRIED:-}" ] && command -v nvidia-cuda-mps-control >/dev/null; then
  export ARL_MPS_TRIED=1 CUDA_MPS_PIPE_DIRECTORY=/tmp/mps-pipe CUDA_MPS_LOG_DIRECTORY=/tmp/mps-log
  mkdir -p "$CUDA_MPS_PIPE_DIRECTORY" "$CUDA_MPS_LOG_DIRECTORY"
  if echo get_server_list | nvidia-cuda-mps-control >/dev/null 2>&1; then
    echo "MPS: on (kept the running daemon)"
  elif nvidia-cuda-mps-control -d && python3 -c "import jax.numpy as j; j.ones(3).block_until_ready()"; then
    echo "MPS: on"
  else
    echo quit | nvidia-cuda-mps-control 2>/dev/null; unset CUDA_MPS_PIPE_DIRECTORY; echo "MPS: off"
  fi
fi
