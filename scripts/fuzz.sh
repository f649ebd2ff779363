#!/usr/bin/env bash
# SPDX-License-Identifier: Apache-2.0
# Builds the libFuzzer targets (tests/fuzz) in a Clang tree of their own and runs them.
#
#   scripts/fuzz.sh [options] [target ...]        (default: every target)
#
#   --build-dir DIR   the fuzz build tree (default build-fuzz); configured when it has no CMakeCache.txt
#   --no-build        run what the tree holds, do not build
#   --build-jobs N    parallel compile jobs (default 2)
#   --runs N          executions per target, shared among its jobs (default 10000000)
#   --jobs N          libFuzzer -jobs: independent fuzzing processes per target (default 1)
#   --workers N       libFuzzer -workers: how many of them run at once (default: --jobs)
#   --max-time S      stop each job after S seconds even if its runs are not done (default: no limit)
#   --logs DIR        where logs, new corpus entries and failing inputs go (default fuzz-logs/<date-time>)
#   --                everything after it is passed to libFuzzer
#
# Targets: lsvr transforms_json colmap_text colmap_binary npy safetensors ovs_label image.
# Each target reads its committed seeds (tests/fuzz/corpus/<target>, never written to) and writes
# new inputs to <logs>/<target>/corpus. Prints per target the executions, exec/s, coverage and
# the failing inputs found; exits 1 if any target found one or did not finish cleanly.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD

all_targets=(lsvr transforms_json colmap_text colmap_binary npy safetensors ovs_label image)
build_dir=build-fuzz
build=1
build_jobs=2
runs=10000000
jobs=1
workers=
max_time=0
logs=
targets=()
extra=()
while [ $# -gt 0 ]; do
  case "$1" in
    --build-dir) build_dir=$2; shift 2 ;;
    --no-build) build=0; shift ;;
    --build-jobs) build_jobs=$2; shift 2 ;;
    --runs) runs=$2; shift 2 ;;
    --jobs) jobs=$2; shift 2 ;;
    --workers) workers=$2; shift 2 ;;
    --max-time) max_time=$2; shift 2 ;;
    --logs) logs=$2; shift 2 ;;
    --) shift; extra=("$@"); break ;;
    -h|--help) sed -n '3,21p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    -*) echo "fuzz.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
    *) targets+=("$1"); shift ;;
  esac
done
[ ${#targets[@]} -gt 0 ] || targets=("${all_targets[@]}")
for t in "${targets[@]}"; do
  [[ " ${all_targets[*]} " == *" $t "* ]] || { echo "fuzz.sh: unknown target '$t' (targets: ${all_targets[*]})" >&2; exit 2; }
done
workers=${workers:-$jobs}
logs=${logs:-fuzz-logs/$(date +%Y%m%d-%H%M%S)}
mkdir -p "$logs"
logs=$(cd "$logs" && pwd)

if [ "$build" = 1 ]; then
  if [ ! -f "$build_dir/CMakeCache.txt" ]; then
    # The whole project with the sanitizers and coverage instrumentation; the fuzz targets add
    # libFuzzer itself (-fsanitize=fuzzer) at their own compile and link.
    cmake -S . -B "$build_dir" -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_BUILD_TYPE=RelWithDebInfo \
      -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g" -DCMAKE_C_FLAGS_RELWITHDEBINFO="-O1 -g" \
      -DLANGSVR_SANITIZE=address,undefined -DLANGSVR_FUZZ_COVERAGE=ON \
      -DLANGSVR_BUILD_BENCH=OFF -DLANGSVR_BUILD_EXAMPLES=OFF -DLANGSVR_BUILD_TESTS=ON -DLANGSVR_FUZZ=ON -DLANGSVR_WITH_CUDA=OFF
  fi
  cmake --build "$build_dir" -j "$build_jobs" --target "${targets[@]/#/fuzz_}"
fi

per_job=$(( (runs + jobs - 1) / jobs ))
status=0
summary=()
for t in "${targets[@]}"; do
  exe="$root/$build_dir/tests/fuzz/fuzz_$t"
  [ -x "$exe" ] || { echo "fuzz.sh: $exe is not built (run without --no-build)" >&2; exit 1; }
  dir="$logs/$t"
  rm -rf "$dir"
  mkdir -p "$dir/corpus" "$dir/artifacts"
  args=(-runs="$per_job" -jobs="$jobs" -workers="$workers" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1
        -artifact_prefix="$dir/artifacts/")
  [ "$max_time" = 0 ] || args+=(-max_total_time="$max_time")
  [ -f "tests/fuzz/$t.dict" ] && args+=(-dict="$root/tests/fuzz/$t.dict")
  echo "== fuzz_$t: $runs executions ($jobs job(s) of $per_job, $workers at a time), logs in $dir"
  start=$(date +%s.%N)
  rc=0
  # With -jobs, libFuzzer writes each job's output to fuzz-<job>.log in the working folder.
  (cd "$dir" && "$exe" "${args[@]}" "${extra[@]}" "$dir/corpus" "$root/tests/fuzz/corpus/$t" > fuzz.log 2>&1) || rc=$?
  seconds=$(awk -v a="$start" -v b="$(date +%s.%N)" 'BEGIN {print b - a}')
  execs=$(cat "$dir"/fuzz-*.log 2>/dev/null | sed -n 's/^stat::number_of_executed_units: *//p' | awk '{s += $1} END {print s + 0}')
  job_rate=$(cat "$dir"/fuzz-*.log 2>/dev/null | sed -n 's/^stat::average_exec_per_sec: *//p' | awk '{s += $1; n++} END {print n ? int(s / n) : 0}')
  cov=$(cat "$dir"/fuzz-*.log 2>/dev/null | grep -o 'cov: [0-9]*' | awk '{if ($2 > m) m = $2} END {print m + 0}')
  ft=$(cat "$dir"/fuzz-*.log 2>/dev/null | grep -o 'ft: [0-9]*' | awk '{if ($2 > m) m = $2} END {print m + 0}')
  failures=$(find "$dir/artifacts" -type f \( -name 'crash-*' -o -name 'leak-*' -o -name 'timeout-*' -o -name 'oom-*' \) | wc -l)
  corpus=$(find "$dir/corpus" -type f | wc -l)
  line=$(printf '%-16s %12s execs  %8s exec/s per job  %8s exec/s total  cov %6s  ft %6s  new corpus %5s  failing inputs %s' \
         "$t" "$execs" "$job_rate" "$(awk -v e="$execs" -v s="$seconds" 'BEGIN {print int(e / s)}')" "$cov" "$ft" "$corpus" "$failures")
  if [ "$failures" -gt 0 ] || [ "$rc" -ne 0 ]; then
    status=1
    line="$line  FAILED (exit code $rc; inputs in $dir/artifacts)"
  fi
  echo "$line"
  summary+=("$line")
done

echo
echo "== summary (logs in $logs)"
printf '%s\n' "${summary[@]}" | tee "$logs/summary.txt"
exit $status
