#!/usr/bin/env bash
# Makes .gl/: the GL vendor-neutral loader (glvnd: libEGL, libOpenGL, libGLdispatch) for a GPU
# machine that has NVIDIA's EGL driver (libEGL_nvidia.so.0) but no loader, so MuJoCo's EGL
# renderer can start there. Run on a Debian/Ubuntu machine with libegl1 and libopengl0, then carry
# .gl with the device run; experiments/gpu_setup.sh uses it only when EGL does not work without it.
set -euo pipefail
src=${1:-/usr/lib/x86_64-linux-gnu}
libs=(libEGL.so.1 libOpenGL.so.0 libGLdispatch.so.0)
for lib in "${libs[@]}"; do  # all present before anything is written
  [ -e "$src/$lib" ] || { echo "make_gl_loader: $src/$lib not found (install libegl1 libopengl0)" >&2; exit 1; }
done
mkdir -p .gl
for lib in "${libs[@]}"; do cp -L "$src/$lib" ".gl/$lib"; done

cat > .gl/10_nvidia.json <<'JSON'
{"file_format_version": "1.0.0", "ICD": {"library_path": "libEGL_nvidia.so.0"}}
JSON
ls -la .gl
