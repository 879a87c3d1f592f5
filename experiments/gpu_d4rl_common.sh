# Sourced by the gpu_d4rl_*.sh scripts as `source experiments/gpu_d4rl_common.sh DEFAULT-SECONDS "$@"`:
# budget = the script's first argument (else DEFAULT-SECONDS), envs_list = its other arguments (else all three
# envs), start and left() (the seconds left of the budget); sets up the GPU machine (experiments/gpu_setup.sh)
# unless NO_GPU_SETUP=1, and makes Python's output unbuffered (the logs are read while a call runs).
set -uo pipefail
budget=${2:-$1}
if ! [[ $budget =~ ^[0-9]+$ ]]; then
  echo "$(basename "$0"): SECONDS (the first argument) must be a whole number of seconds, got '$budget'" >&2; exit 2
fi
envs_list=("${@:3}")
[ ${#envs_list[@]} -gt 0 ] || envs_list=(walker2d halfcheetah ant)
start=$(date +%s)
left() { echo $(( budget - ($(date +%s) - start) )); }
[ "${NO_GPU_SETUP:-0}" = 1 ] || { source experiments/gpu_setup.sh || exit 1; }
export PYTHONUNBUFFERED=1
# unpack_carry DATA LOG: on a fresh machine, the PPO runs and records of earlier calls (.carry/d4rl_small.tgz,
# packed by gpu_d4rl_collect.sh) into DATA, once
unpack_carry() {
  if [ -e .carry/d4rl_small.tgz ] && [ ! -e "$1/.unpacked" ]; then
    mkdir -p "$1" && tar xzf .carry/d4rl_small.tgz -C "$1" && touch "$1/.unpacked" && echo "[carry] unpacked into $1" | tee -a "$2"
  fi
}
# carried DIR: DIR's collection finished on an earlier machine: its collect.json (with results) and its PPO run
# came back in the carry, its .hdf5 files did not (they are made again from the kept policies: the same bytes for
# the same --expert-checkpoint)
carried() { [ ! -e "$1/offline.hdf5" ] && [ ! -e "$1/expert.hdf5" ] && grep -q '"results"' "$1/collect.json" 2>/dev/null \
            && { [ -e "$1/training/done.json" ] || [ -e "${1%-*}-mixture/training/done.json" ]; }; }
