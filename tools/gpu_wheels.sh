#!/usr/bin/env bash
# Offline wheel kit for a GPU machine that has Python 3.12 and JAX (CUDA) but no package index.
#
#   tools/gpu_wheels.sh [--dest DIR] [--python-version 3.12] [--list] [NAME | NAME==VERSION ...]
#
# Downloads, on a machine that reaches the package index, the manylinux x86_64 wheels of the packages such a GPU
# machine lacks: the MuJoCo / MJX / Brax / Flax stack and the command-line parser, without their dependencies
# (--no-deps: JAX, numpy, scipy, pillow, h5py, matplotlib, tqdm and imageio are expected there already). The
# versions come from requirements.lock (its Python 3.12 lines where they differ), so the GPU run uses the same
# releases as the tests. Extra NAMEs are added to the set (version from the lock, or NAME==VERSION as given).
# Then prints how to install the kit on the target. Default DIR: ./.whl (git-ignored).
set -euo pipefail
cd "$(dirname "$0")/.."

# What the GPU machines lack (checked against one with JAX 0.11.2 on Python 3.12). Not here on purpose:
# imageio-ffmpeg (videos there are GIFs), mujoco-studio and glfw (mujoco imports and renders through EGL without
# them), Flask and the rest of brax's viewer, and tensorstore (22 MB): the machines have 0.1.85, which the kit's
# orbax-checkpoint wrote and restored checkpoints with (2026-12-23), and without it the kit and the project fit
# one call's 64 MiB. Add it by name (`tools/gpu_wheels.sh tensorstore`) for a machine that lacks it.
PACKAGES=(
  mujoco mujoco-core mujoco-mjx brax flax optax orbax-checkpoint chex
  ml-collections jaxopt etils treescope tensorboardx
  humanize simplejson aiofiles toolz trimesh msgpack
  tyro docstring-parser typeguard pyopengl
)
DEST=.whl
PYVER=3.12
LIST_ONLY=0
EXTRA=()
while [ $# -gt 0 ]; do
  case "$1" in
    --dest) DEST=$2; shift 2 ;;
    --dest=*) DEST=${1#--dest=}; shift ;;
    --python-version) PYVER=$2; shift 2 ;;
    --list) LIST_ONLY=1; shift ;;
    -h|--help) sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    -*) echo "gpu_wheels: unknown option $1 (see --help)" >&2; exit 2 ;;
    *) EXTRA+=("$1"); shift ;;
  esac
done
PYTHON=${PYTHON:-python3}
[ -x .venv/bin/python ] && [ "$PYTHON" = python3 ] && PYTHON=.venv/bin/python

# NAME -> NAME==VERSION from requirements.lock, for a Python $PYVER target (the lock's markers are evaluated for it).
specs=$("$PYTHON" - "$PYVER" "${PACKAGES[@]}" ${EXTRA[@]+"${EXTRA[@]}"} <<'PY'
import re, sys
pyver, names = sys.argv[1], sys.argv[2:]
norm = lambda s: re.sub(r"[-_.]+", "-", s).lower()
pins = {}
for line in open("requirements.lock"):
  line = line.split("#", 1)[0].strip()
  if not line:
    continue
  req, _, marker = line.partition(";")
  m = re.search(r"python_version\s*(<|>=)\s*'([\d.]+)'", marker)
  if m:
    have = tuple(int(x) for x in pyver.split(".")); bound = tuple(int(x) for x in m.group(2).split("."))
    if (have < bound) != (m.group(1) == "<"):
      continue
  name, _, version = req.partition("==")
  pins[norm(name)] = version.strip()
missing = []
for n in names:
  if "==" in n:
    print(n)
  elif norm(n) in pins:
    print(f"{n}=={pins[norm(n)]}")
  else:
    missing.append(n)
if missing:
  sys.exit(f"gpu_wheels: not in requirements.lock: {', '.join(missing)} (give NAME==VERSION)")
PY
)
if [ "$LIST_ONLY" = 1 ]; then echo "$specs"; exit 0; fi

plat=()
for p in manylinux_2_28_x86_64 manylinux_2_27_x86_64 manylinux_2_17_x86_64 manylinux2014_x86_64 \
         manylinux_2_5_x86_64 manylinux1_x86_64; do
  plat+=(--platform "$p")
done
mkdir -p "$DEST"
echo "gpu_wheels: $(echo "$specs" | wc -l) wheels for CPython $PYVER, manylinux x86_64 -> $DEST"
# One pip call: every spec is pinned and --no-deps, so nothing is resolved beyond the list.
# shellcheck disable=SC2086
"$PYTHON" -m pip download -q --no-deps --only-binary=:all: --python-version "$PYVER" --implementation cp \
  "${plat[@]}" -d "$DEST" $specs
n=$(ls "$DEST"/*.whl | wc -l)
echo "gpu_wheels: $n wheels, $(du -sh "$DEST" | cut -f1) in $DEST"
# Wheels left in DEST from another set would install side by side with this one: name them (nothing is deleted).
"$PYTHON" - "$DEST" $specs <<'PY'
import pathlib, re, sys
norm = lambda s: re.sub(r"[-_.]+", "_", s).lower()
want = {norm(s.split("==")[0]): s.split("==")[1] for s in sys.argv[2:]}
stale = [w.name for w in sorted(pathlib.Path(sys.argv[1]).glob("*.whl"))
         if want.get(norm(w.name.split("-")[0])) != w.name.split("-")[1]]
if stale:
  print("gpu_wheels: not part of this set (remove them before installing *.whl):\n  " + "\n  ".join(stale))
PY
cat <<MSG

Copy the project and the wheels to the GPU machine (no package index needed there); from the project root:
  python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site WHEELS/*.whl
  export PYTHONPATH=/tmp/site:\$PWD
with WHEELS the copied $DEST. For ./.whl, \`source experiments/gpu_setup.sh\` does both and sets up EGL rendering.
--no-deps keeps the machine's own JAX, numpy and CUDA libraries; --target keeps the kit out of its site-packages.
MSG
