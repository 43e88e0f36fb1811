#!/usr/bin/env bash
# camreloc quickstart (Debian 12, as root):
#   bash setup.sh        install what is missing, build, run the demo on the default data in data/
#   bash setup.sh test   install what is missing, build, run the whole test suite
set -euo pipefail
cd "$(dirname "$0")"

MODE=${1:-demo}
BUILD_DIR=${CAMRELOC_BUILD_DIR:-build}
PACKAGES=(
  build-essential cmake pkg-config
  libpcl-dev liboctomap-dev libopencv-dev libeigen3-dev libflann-dev libgeographiclib-dev
  libtorch-dev libopenblas0-openmp
  libcli11-dev nlohmann-json3-dev libyaml-cpp-dev libgtest-dev libbenchmark-dev
  chromium  # headless, for the test that opens an eval's report.html in a browser
)

# Another apt or dpkg (an unattended upgrade at boot, a second install) may hold the package locks
# for minutes: wait for them, saying so, up to CAMRELOC_APT_LOCK_TIMEOUT seconds (default 600).
APT_LOCK_TIMEOUT=${CAMRELOC_APT_LOCK_TIMEOUT:-600}
APT_LOCKS=(/var/lib/dpkg/lock-frontend /var/lib/dpkg/lock /var/lib/apt/lists/lock
  /var/cache/apt/archives/lock)

# Prints the PID holding one of APT_LOCKS (from /proc/locks, by inode); fails when none is held.
package_lock_holder() {
  local f inode pid
  for f in "${APT_LOCKS[@]}"; do
    [ -e "$f" ] || continue
    inode=$(stat -c %i "$f")
    pid=$(awk -v i=":${inode}\$" '$6 ~ i { print $5; exit }' /proc/locks 2>/dev/null)
    [ -n "$pid" ] && echo "$pid" && return 0
  done
  return 1
}

wait_for_package_lock() {
  local pid waited=0
  pid=$(package_lock_holder) || return 0
  echo "setup: waiting for the package lock, held by process $pid ($(ps -o comm= -p "$pid" \
2>/dev/null || echo '?')), for up to ${APT_LOCK_TIMEOUT}s" >&2
  while package_lock_holder >/dev/null; do
    if [ "$waited" -ge "$APT_LOCK_TIMEOUT" ]; then
      echo "setup: error: the package lock is still held after ${APT_LOCK_TIMEOUT}s" >&2
      return 1
    fi
    sleep 5
    waited=$((waited + 5))
  done
  echo "setup: package lock free after ${waited}s" >&2
}

# apt-get that waits for the locks (also for one taken between the check and apt's own try).
apt_get() {
  wait_for_package_lock
  $sudo apt-get -o DPkg::Lock::Timeout="$APT_LOCK_TIMEOUT" "$@"
}

install_missing() {
  local missing=()
  for p in "${PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  echo "setup: installing ${missing[*]}" >&2
  sudo=""
  [ "$(id -u)" -ne 0 ] && sudo="sudo"
  apt_get update -qq
  DEBIAN_FRONTEND=noninteractive apt_get install -y -qq --no-install-recommends "${missing[@]}"
}

build() {
  cmake -S . -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=Release -DCAMRELOC_BUILD_BENCHMARKS=ON >/dev/null
  cmake --build "$BUILD_DIR" -j"$(nproc)"
}

demo() {
  local cli="$BUILD_DIR/camreloc" out="$BUILD_DIR/demo"
  rm -rf "$out" && mkdir -p "$out"
  echo "== 1. synthetic street sequence from data/default_scene.json"
  "$cli" synth --config data/default_scene.json --out "$out/sequence" > "$out/synth.json"
  echo "== 2. tiled map from the sequence's posed scans"
  "$cli" map build --dataset "$out/sequence" --out "$out/map" --carve-dynamic --json "$out/map_build.json"
  "$cli" map info --map "$out/map"
  echo "== 3. virtual views of the map at three camera poses of the sequence"
  for frame in 000000 000010 000020; do
    "$cli" render --dataset "$out/sequence" --frame "$frame" --map "$out/map" --out "$out/render_$frame" >/dev/null
    echo "   $out/render_$frame/{intensity,depth,overlay}.png"
  done
  echo "== 4. localize the query cameras off the trajectory from perturbed priors (paper protocol)"
  "$cli" eval --dataset "$out/sequence/queries_frames.json" --map "$out/map" --protocol paper \
    --trials 3 --seed 1 --report --out "$out/eval"
  cat "$out/eval/summary.md"
  echo "   report to look at in a browser: $out/eval/report.html"
}

install_missing
build
case "$MODE" in
  demo) demo ;;
  test) ctest --test-dir "$BUILD_DIR" --output-on-failure -j"$(nproc)" ;;
  *) echo "usage: bash setup.sh [demo|test]" >&2; exit 2 ;;
esac
