#!/usr/bin/env bash
# `make setup`: brings a clone from nothing to a built workspace, and does nothing when it is
# already there. Three steps, each skipped while its stamp matches:
#   1. the venv (CPython 3.11) at $CAPSULE_VENV (default .venv),
#   2. pinned packages: pip install -r requirements -c constraints (stamp: hash of both files),
#      then the repair of the wheels' hard-coded CMake paths and the venv hook that makes the
#      workspace importable without sourcing anything (tools/venv_hook.py),
#   3. colcon build of the four packages into ros2_ws/ (stamp per package: hash of the files
#      that a --symlink-install build copies or generates from; .py edits need no rebuild).
#
# Usage: tools/setup.sh [--quiet] [--check]
#   --quiet  print nothing when nothing is to be done (./capsule uses this)
#   --check  do nothing; exit 0 when set up, 1 when a step would run
# Environment (for tests and unusual machines):
#   CAPSULE_VENV          venv directory            (default <repo>/.venv)
#   CAPSULE_REQUIREMENTS  pinned direct deps        (default tools/requirements.in)
#   CAPSULE_CONSTRAINTS   full pinned set           (default tools/constraints.txt)
#   CAPSULE_PYTHON        interpreter for the venv  (default python3.11)
# All output goes to stderr so that ./capsule's stdout stays the subcommand's.
set -euo pipefail
exec 3>&1 1>&2

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${CAPSULE_VENV:-$ROOT/.venv}"
REQ="${CAPSULE_REQUIREMENTS:-$ROOT/tools/requirements.in}"
CON="${CAPSULE_CONSTRAINTS:-$ROOT/tools/constraints.txt}"
PY="${CAPSULE_PYTHON:-python3.11}"
WS="$ROOT/ros2_ws"
PACKAGES=(capsule_msgs capsule_params capsule_graph capsule_model capsule_coil capsule_control capsule_sim capsule_analysis capsule_bag capsule_inspect capsule_bringup capsule_view)
# Bump when the way a step is done changes, so that existing trees redo that step.
DEPS_RECIPE=1
BUILD_RECIPE=1

QUIET=0 CHECK=0
for arg in "$@"; do
  case "$arg" in
    --quiet) QUIET=1 ;;
    --check) CHECK=1 ;;
    -h|--help) sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *) echo "setup: unknown option $arg (try --help)"; exit 2 ;;
  esac
done

# The venv hook (tools/venv_hook.py) stays out of setup's own Python runs (pip, colcon).
export CAPSULE_NO_WS_HOOK=1

say() { echo "setup: $*"; }
die() { echo "setup: FAILED: $*"; exit 1; }

DEPS_STAMP="$VENV/.capsule-deps.stamp"
STAMP_DIR="$WS/install/.capsule-stamps"

deps_hash() {
  { echo "recipe $DEPS_RECIPE $PY"; cat "$REQ" "$CON"; } | sha256sum | cut -d' ' -f1
}

# What a build of one package depends on. Python sources are symlinked by --symlink-install,
# so for ament_python packages only the packaging files count.
pkg_hash() {
  local pkg="$1"
  (
    echo "recipe $BUILD_RECIPE"
    cat "$DEPS_STAMP" 2>/dev/null || true
    cd "$ROOT/$pkg" || exit 1
    if [ -f CMakeLists.txt ]; then
      find . -type f ! -path '*/__pycache__/*' -print0 | LC_ALL=C sort -z | xargs -0 -r sha256sum
    else
      find . -maxdepth 2 -type f \( -name package.xml -o -name setup.py -o -name setup.cfg \
        -o -path './resource/*' \) -print0 | LC_ALL=C sort -z | xargs -0 -r sha256sum
      # launch files are installed (symlinked) by name: a new one needs a build
      find . -maxdepth 2 -path './launch/*' -type f | LC_ALL=C sort
    fi
  ) | sha256sum | cut -d' ' -f1
}

SITE="$VENV/lib/python3.11/site-packages"
hook_pth() {
  local q="${ROOT//\\/\\\\}"
  printf 'import capsule_ws_env; capsule_ws_env.activate("%s")\n' "${q//\"/\\\"}"
}
hook_ok() {
  cmp -s "$ROOT/tools/venv_hook.py" "$SITE/capsule_ws_env.py" \
    && [ "$(cat "$SITE/capsule_ws.pth" 2>/dev/null)" = "$(hook_pth)" ]
}

venv_ok() { [ -x "$VENV/bin/python" ] && [ -f "$VENV/pyvenv.cfg" ]; }
deps_ok() { [ -f "$DEPS_STAMP" ] && [ "$(cat "$DEPS_STAMP")" = "$(deps_hash)" ]; }

# Packages whose build is missing or stale, one per line.
stale_packages() {
  local pkg
  for pkg in "${PACKAGES[@]}"; do
    if [ "$(cat "$STAMP_DIR/$pkg" 2>/dev/null)" != "$(pkg_hash "$pkg")" ]; then
      echo "$pkg"
    elif [ ! -f "$ROOT/$pkg/CMakeLists.txt" ] && [ ! -e "$WS/build/$pkg/$pkg" ]; then
      echo "$pkg"   # the symlinked sources of a python package were removed
    fi
  done
}

NUMBA_DIR="$ROOT/.cache/numba"
kernel_hash() { cat "$ROOT"/capsule_model/capsule_model/*.py | sha256sum | cut -d' ' -f1; }
kernel_ok() { [ "$(cat "$NUMBA_DIR/.kernel.stamp" 2>/dev/null)" = "$(kernel_hash)" ]; }

# Lab coil driver packages recorded by `./capsule coil install PATH` (capsule_coil/install.py):
# re-installed (pip install -e) whenever the record, or the venv's packages, changed.
DRIVERS_FILE="${CAPSULE_COIL_DRIVERS:-$ROOT/coil_drivers.txt}"
DRIVERS_STAMP="$VENV/.capsule-drivers.stamp"
drivers_hash() { { cat "$DEPS_STAMP" 2>/dev/null; cat "$DRIVERS_FILE" 2>/dev/null; } | sha256sum | cut -d' ' -f1; }
drivers_ok() { [ ! -s "$DRIVERS_FILE" ] || [ "$(cat "$DRIVERS_STAMP" 2>/dev/null)" = "$(drivers_hash)" ]; }

is_set_up() { venv_ok && deps_ok && hook_ok && [ -f "$WS/install/capsule_env" ] && [ -z "$(stale_packages)" ] && kernel_ok && drivers_ok; }

# The quick check: name, size and modification time of every file the checks above read, in one
# find, hashed once. It equals the key saved when the full check last passed: nothing it reads
# changed, so it would pass again (each ./capsule call runs this; measured: the full check
# starts 141 processes, 0.3 s of CPU; this one 12, 0.02 s). Any difference runs the full check, which hashes
# contents. Python sources are in the listing too: an edit costs one full check, then is quick.
# One key per setting of the environment variables above (a test's own venv or driver record
# does not overwrite the tree's).
QUICK_RECIPE="recipe $DEPS_RECIPE $BUILD_RECIPE $PY $VENV $REQ $CON $DRIVERS_FILE"
QUICK_KEY="$STAMP_DIR/.quick-$(echo "$QUICK_RECIPE" | sha256sum | cut -c1-16)"
quick_key() {
  local pkgs=()
  for pkg in "${PACKAGES[@]}"; do pkgs+=("$ROOT/$pkg"); done
  {
    echo "$QUICK_RECIPE"
    # a missing path (a fresh clone: no venv, no build) is one line fewer, not a failure
    find "${pkgs[@]}" -name __pycache__ -prune -o -printf '%p %s %T@ %y\n' 2>/dev/null || true
    find "$REQ" "$CON" "$ROOT/tools/venv_hook.py" "$SITE/capsule_ws_env.py" "$SITE/capsule_ws.pth" \
      "$VENV/bin/python" "$VENV/pyvenv.cfg" "$DEPS_STAMP" "$WS/install/capsule_env" \
      "$NUMBA_DIR/.kernel.stamp" "$DRIVERS_FILE" "$DRIVERS_STAMP" -maxdepth 0 -printf '%p %s %T@ %y %l\n' 2>/dev/null || true
    find "$STAMP_DIR" -mindepth 1 -maxdepth 1 ! -name '.quick*' -printf '%p %s %T@\n' 2>/dev/null || true
    find "$WS/build" -mindepth 2 -maxdepth 2 -printf '%p %y %l\n' 2>/dev/null || true
  } | sha256sum | cut -d' ' -f1
}
key="$(quick_key)"
save_key() {
  if [ "$CHECK" != 1 ] && [ -d "$STAMP_DIR" ]; then
    echo "$key" > "$QUICK_KEY.$$" && mv -f "$QUICK_KEY.$$" "$QUICK_KEY"
  fi
}
if [ "$(cat "$QUICK_KEY" 2>/dev/null)" = "$key" ] || { is_set_up && save_key; }; then
  [ "$QUIET" = 1 ] || say "up to date (venv $VENV, workspace $WS/install)"
  exit 0
fi
[ "$CHECK" = 1 ] && exit 1

# Serialize concurrent setups (two ./capsule calls in a fresh tree); re-check under the lock.
mkdir -p "$ROOT/.cache"
LOCK="$ROOT/.cache/setup-$(echo "$VENV" | sha256sum | cut -c1-12).lock"
exec 9>"$LOCK"
flock 9
if is_set_up; then exit 0; fi

t_start=$SECONDS

# --- 1. venv -----------------------------------------------------------------------------
if ! venv_ok; then
  command -v "$PY" >/dev/null || die "$PY not found: CPython 3.11 is required (set CAPSULE_PYTHON)"
  say "creating venv $VENV with $("$PY" -c 'import sys; print(sys.executable, sys.version.split()[0])')"
  "$PY" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' \
    || die "$PY is not CPython 3.11 (the ROS wheels are cp311)"
  rm -rf "$VENV"
  "$PY" -m venv "$VENV" || die "python -m venv $VENV"
  rm -f "$DEPS_STAMP"
fi

# --- 2. pinned packages, CMake repair, venv hook ----------------------------------------
if ! deps_ok; then
  [ -f "$REQ" ] || die "requirements file $REQ not found"
  [ -f "$CON" ] || die "constraints file $CON not found"
  say "installing pinned packages: -r ${REQ#"$ROOT"/} -c ${CON#"$ROOT"/}"
  log="$(mktemp)"
  set +e
  "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check --no-input \
    -r "$REQ" -c "$CON" 2>&1 | tee "$log"
  rc=${PIPESTATUS[0]}
  set -e
  if [ "$rc" != 0 ]; then
    missing="$(sed -nE 's/.*(No matching distribution found for|Could not find a version that satisfies the requirement) ([^ ]+).*/\2/p' "$log" | sort -u | tr '\n' ' ')"
    conflict="$(sed -nE 's/^ERROR: Cannot install (.*) because these package versions have conflicting dependencies.*/\1/p' "$log" | head -1)"
    echo
    echo "setup: FAILED: pip could not install the pinned packages of ${REQ} (exit $rc)."
    [ -n "$missing" ] && echo "setup: not available: $missing"
    [ -n "$conflict" ] && echo "setup: conflicting pins: $conflict"
    grep '^ERROR' "$log" | sed 's/^/setup: pip: /' || true
    sed -n '/The conflict is caused by:/,/^$/p' "$log" | sed 's/^/setup: pip: /' || true
    rm -f "$log"
    exit 1
  fi
  rm -f "$log"

  # The wheels' exported CMake files name the wheel build machine's Python and numpy
  # include dirs; point them at this interpreter's.
  read -r py_inc np_inc < <("$VENV/bin/python" -c \
    'import sysconfig, numpy; print(sysconfig.get_paths()["include"], numpy.get_include())')
  mapfile -t bad < <(grep -l '/opt/python/cp311-cp311' "$VENV"/share/*/cmake/*.cmake 2>/dev/null || true)
  if [ "${#bad[@]}" -gt 0 ]; then
    say "repairing hard-coded include paths in ${#bad[@]} CMake files"
    sed -i -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$np_inc#g" \
           -e "s#/opt/python/cp311-cp311/include/python3.11#$py_inc#g" "${bad[@]}"
  fi

  deps_hash > "$DEPS_STAMP"
  say "packages installed"
fi

# The hook (see tools/venv_hook.py) runs at every start of the venv's Python, before the
# ROS wheels' bootstrapper (.pth files run in name order: capsule_ws < ros_wheels...).
if ! hook_ok; then
  cp "$ROOT/tools/venv_hook.py" "$SITE/capsule_ws_env.py"
  hook_pth > "$SITE/capsule_ws.pth"
fi

# --- 3. colcon build ---------------------------------------------------------------------
mapfile -t stale < <(stale_packages)
if [ "${#stale[@]}" -gt 0 ] || [ ! -f "$WS/install/capsule_env" ]; then
  [ "${#stale[@]}" -gt 0 ] || stale=("${PACKAGES[@]}")
  say "colcon build: ${stale[*]}"
  base_paths=()
  for pkg in "${PACKAGES[@]}"; do base_paths+=("$ROOT/$pkg"); done
  mkdir -p "$WS"
  (
    cd "$WS"
    # A build environment of the venv alone: what the shell had sourced must not leak in.
    export PATH="$VENV/bin:$PATH" AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV"
    export CAPSULE_NO_WS_HOOK=1 VIRTUAL_ENV="$VENV"
    unset PYTHONPATH COLCON_PREFIX_PATH
    "$VENV/bin/colcon" --log-base "$WS/log" build \
      --merge-install --symlink-install \
      --build-base "$WS/build" --install-base "$WS/install" \
      --base-paths "${base_paths[@]}" --packages-select "${stale[@]}" \
      --event-handlers desktop_notification- terminal_title- \
      --cmake-args -DBUILD_TESTING=OFF "-DPython3_EXECUTABLE=$VENV/bin/python3"
  ) || die "colcon build of ${stale[*]} (logs: $WS/log/latest_build)"

  # What sourcing install/setup.bash would add, captured once so that tools/env.sh and the
  # venv hook apply it without running colcon's scripts at every start.
  env -i HOME="$HOME" PATH=/usr/bin:/bin COLCON_PYTHON_EXECUTABLE="$VENV/bin/python" \
    CAPSULE_NO_WS_HOOK=1 bash -c '
      . "$1/install/setup.bash"
      for v in PYTHONPATH LD_LIBRARY_PATH AMENT_PREFIX_PATH CMAKE_PREFIX_PATH PATH; do
        val=""
        IFS=: read -ra parts <<< "${!v:-}"
        for p in "${parts[@]}"; do
          case "$p" in ""|/usr/bin|/bin) ;; *) val="${val:+$val:}$p" ;; esac
        done
        echo "$v=$val"
      done' _ "$WS" > "$WS/install/capsule_env.tmp"
  mv "$WS/install/capsule_env.tmp" "$WS/install/capsule_env"

  mkdir -p "$STAMP_DIR"
  for pkg in "${stale[@]}"; do pkg_hash "$pkg" > "$STAMP_DIR/$pkg"; done
fi

# --- 3b. lab coil driver packages (./capsule coil install PATH) -------------------------
# After the build and with the venv hook on, so a lab's setup.py may import capsule_coil and
# pip sees it installed. A recorded directory that is gone is named, not fatal.
if ! drivers_ok; then
  while IFS= read -r path; do
    case "$path" in ""|"#"*) continue ;; esac
    if [ ! -d "$path" ]; then
      say "lab coil driver package $path (${DRIVERS_FILE#"$ROOT"/}) not found: skipped (./capsule coil uninstall $path forgets it)"
      continue
    fi
    say "re-installing lab coil driver package $path"
    env -u CAPSULE_NO_WS_HOOK "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check \
      --no-input --no-build-isolation -c "$CON" -e "$path" || die "pip install -e $path (from $DRIVERS_FILE)"
  done < "$DRIVERS_FILE"
  drivers_hash > "$DRIVERS_STAMP"
fi

# --- 4. the model's numba kernel, compiled once into .cache/numba ------------------------
# The kernel is compiled with cache=True; doing it here keeps the first test, node or demo
# from paying the compile (tens of seconds). Redone only when the model's source changes.
if ! kernel_ok; then
  say "compiling the model's kernel (numba, cached in .cache/numba)"
  mkdir -p "$NUMBA_DIR"
  env -u CAPSULE_NO_WS_HOOK NUMBA_CACHE_DIR="$NUMBA_DIR" "$VENV/bin/python" -c '
from capsule_model import Model, load_fold, simulate
simulate(Model.build(fold=load_fold("case3")), 0.2, 45.0, 0.05)
simulate(Model.build(closed_form=False), 0.2, 45.0, 0.05)' || die "compiling the model kernel"
  kernel_hash > "$NUMBA_DIR/.kernel.stamp"
fi

say "done in $((SECONDS - t_start)) s"
