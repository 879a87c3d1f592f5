# Sourced by the gpu_d4rl_*.sh scripts as `source experiments/gpu_d4rl_common.sh DEFAULT-SECONDS "$@"`:
# budget = the script's first argument (else DEFAULT-SECONDS), envs_list = its other arguments (else all three
# envs), start and left() (the seconds left of the budget); sets up the GPU machine (experiments/gpu_setup.sh)
# unless NO_GPU_SETUP=1, and makes Python's output unbuffered (the logs are read while a call runs).
set -uo pipefail
budget=${2:-$1}
envs_list=("${@:3}")
[ ${#envs_list[@]} -gt 0 ] || envs_list=(walker2d halfcheetah ant)
start=$(date +%s)
left() { echo $(( budget - ($(date +%s) - start) )); }
[ "${NO_GPU_SETUP:-0}" = 1 ] || { source experiments/gpu_setup.sh || exit 1; }
export PYTHONUNBUFFERED=1
