#!/usr/bin/env bash
# Runs every fuzz harness of a CAMRELOC_FUZZ build one after the other (README "Fuzzing").
#   tests/fuzz/run_fuzzers.sh BUILD_DIR SECONDS_PER_HARNESS WORK_DIR [HARNESS...]
# WORK_DIR/<harness>/ gets the corpus (seeded by make_seeds.py from ../shared/data/real), the log
# and any crashing input (crash-*, leak-*, timeout-*, oom-*).
set -euo pipefail
build=$1 seconds=$2 work=$3
shift 3
harnesses=("$@")
[ ${#harnesses[@]} -gt 0 ] || harnesses=(kitti_bin kitti_calib pcd poses frames_json opencalib_json)
here=$(cd "$(dirname "$0")" && pwd)
python3 "$here/make_seeds.py" "$here/../../../shared/data/real" "$work/seeds"
for h in "${harnesses[@]}"; do
  mkdir -p "$work/$h/corpus"
  cp -n "$work/seeds/$h/"* "$work/$h/corpus/" 2>/dev/null || true
  echo "== $h: ${seconds}s"
  # UBSan reports are fatal in the build (-fno-sanitize-recover); libFuzzer keeps the input.
  "$build/tests/fuzz/fuzz_$h" "$work/$h/corpus" -max_total_time="$seconds" -max_len=8192 \
    -rss_limit_mb=2048 -timeout=20 -print_final_stats=1 -artifact_prefix="$work/$h/" \
    >"$work/$h/log.txt" 2>&1 || echo "$h: exit $? (see $work/$h/log.txt)"
  grep -E "stat::number_of_executed_units|Done [0-9]+ runs" "$work/$h/log.txt" || true
done
