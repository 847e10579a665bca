#!/usr/bin/env bash
# Set up roadcalc_ros from a fresh clone and run the main job.
#
#   ./setup.sh            venv + pinned dependencies + message/package build, then the main job
#   ./setup.sh --no-run   the same without the main job (used by ./test.sh)
#
# Idempotent: each stage is skipped when its inputs have not changed since the last run
# (stamps in .venv/.roadcalc-stamps), so a second run takes seconds and changes nothing.
set -euo pipefail
cd "$(dirname "$0")"
ROOT=$PWD
VENV=$ROOT/.venv
STAMPS=$VENV/.roadcalc-stamps
RUN_MAIN=1
[[ ${1:-} == --no-run ]] && RUN_MAIN=0

log() { printf '[setup] %s\n' "$*"; }

pick_python() {
  for c in "${PYTHON:-}" python3.11 python3; do
    [[ -n $c ]] || continue
    if command -v "$c" >/dev/null 2>&1 && "$c" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
      echo "$c"; return 0
    fi
  done
  echo "setup.sh: Python 3.11 is required (set PYTHON=/path/to/python3.11)" >&2
  return 2
}

hash_of() { cat "$@" 2>/dev/null | sha256sum | cut -d' ' -f1; }

# 1. virtual environment
if [[ ! -x $VENV/bin/python ]]; then
  PY=$(pick_python)
  log "creating $VENV with $PY"
  "$PY" -m venv "$VENV"
fi
mkdir -p "$STAMPS"

# 2. pinned dependencies (ROS 2 Kilted wheels, numpy, scipy, rosbags, mcap, pytest, cmake, ...)
req_hash=$(hash_of requirements.lock)
if [[ $(cat "$STAMPS/requirements" 2>/dev/null) != "$req_hash" ]]; then
  log "installing pinned dependencies (requirements.lock)"
  "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check -r requirements.lock
  echo "$req_hash" > "$STAMPS/requirements"
fi

# 3. messages + Python package + executables, installed into the venv prefix (ament_cmake).
#    AMENT_PREFIX_PATH must name the venv while building (else "No 'rosidl_typesupport_c' found").
src_hash=$( { cat CMakeLists.txt package.xml scripts/launcher.py.in msg/*.msg;
              find roadcalc_ros config -type f \( -name '*.py' -o -name '*.yaml' \) | sort;   # names: a move rebuilds
              find roadcalc_ros config -type f \( -name '*.py' -o -name '*.yaml' \) -print0 | sort -z | xargs -0 cat; } | sha256sum | cut -d' ' -f1)
if [[ $(cat "$STAMPS/build" 2>/dev/null) != "$src_hash" || ! -x $VENV/lib/roadcalc_ros/replay_node ]]; then
  log "building messages and package (cmake, install prefix $VENV)"
  export AMENT_PREFIX_PATH=$VENV
  export PATH=$VENV/bin:$PATH
  if [[ ! -f build/CMakeCache.txt ]]; then
    cmake -S . -B build -DCMAKE_INSTALL_PREFIX="$VENV" -DPython3_EXECUTABLE="$VENV/bin/python" \
      -DBUILD_TESTING=OFF > build.log 2>&1 || { cat build.log; exit 1; }
  fi
  # the install replaces core/ whole: keep the kernels' numba cache (valid while their sources
  # are unchanged, numba checks the source stamps) across the rebuild
  kc="$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_path("purelib"))')/roadcalc_ros/core/kernels/__pycache__"
  rm -rf "$STAMPS/kernel-cache"; [[ -d $kc ]] && mv "$kc" "$STAMPS/kernel-cache"
  { cmake --build build -j2 && cmake --install build; } >> build.log 2>&1 || { tail -50 build.log; exit 1; }
  [[ -d $STAMPS/kernel-cache && ! -e $kc && -d ${kc%/__pycache__} ]] && mv "$STAMPS/kernel-cache" "$kc"
  # byte-compile the installed package as pip does (issue 12): else, with PYTHONDONTWRITEBYTECODE
  # or a read-only prefix, every start compiles its ~50 modules again (0.2-0.3 s of an invert)
  "$VENV/bin/python" -m compileall -q "${kc%/core/kernels/__pycache__}" >/dev/null
  echo "$src_hash" > "$STAMPS/build"
fi
"$VENV/bin/python" -c 'import rclpy, roadcalc_ros.msg' || { echo "setup.sh: the installed package does not import" >&2; exit 1; }
# 3b. compiled kernels (issue 12, numba): warm the on-disk cache of the installed package and of
#     the source tree (tests import it), so that no run compiles; NUMBA_CACHE_DIR moves the cache.
for where in installed source; do
  if [[ $where == source ]]; then pp=$ROOT; else pp=; fi
  if ! (cd /tmp && PYTHONPATH=$pp "$VENV/bin/python" -m roadcalc_ros.core.kernels --check >/dev/null 2>&1); then
    log "compiling kernels ($where package; once, about a minute)"
    (cd /tmp && PYTHONPATH=$pp "$VENV/bin/python" -m roadcalc_ros.core.kernels) || { echo "setup.sh: compiling the kernels failed" >&2; exit 1; }
  fi
done
# 3c. ahead-of-time kernels (issue 12, numba.pycc: loaded without importing numba) for the
#     installed package; the source tree uses them while its kernels equal the installed ones.
#     Needs a C compiler: without one numba's JIT runs (the cache above).
if ! (cd /tmp && "$VENV/bin/python" -m roadcalc_ros.core.kernels --aot --check >/dev/null 2>&1); then
  log "building the kernels ahead of time (installed package; once, about two minutes)"
  (cd /tmp && "$VENV/bin/python" -m roadcalc_ros.core.kernels --aot) ||
    log "warning: the AOT build failed; numba's JIT runs the kernels (about 0.6 s more per start)"
fi
log "ready: $VENV (roadcalc: $VENV/bin/roadcalc, executables: $VENV/lib/roadcalc_ros/)"

# 4. the main job
# The node suite (replay -> vehicle -> four inversions -> recorder) in one process on the shipped
# reference drive, with the Theorem-2 check (roadcalc run prints a summary).
if (( RUN_MAIN )); then
  bag=$(ls -d bags/ref_*/ | head -1)
  bag=${bag%/}
  mkdir -p out
  exec "$VENV/bin/roadcalc" run "$bag" -o out/ref_run --overwrite
fi
