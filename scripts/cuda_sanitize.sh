#!/usr/bin/env bash
# SPDX-License-Identifier: Apache-2.0
# Runs every test_cuda case but the timing one under compute-sanitizer, one case per process, so
# that a slow case cannot hide the others and each result names its case (docs/cuda.md, "GPU run
# of record"). LANGSVR_TEST_REQUIRE_CUDA=1 makes a case fail, not skip, without a usable GPU.
#
#   scripts/cuda_sanitize.sh memcheck|racecheck [deadline-seconds] [done-list]
#
# Environment: TEST_CUDA (default build-cuda/tests/test_cuda), OUT (default cuda-sanitize/).
# Appends "TOOL rc=N Ns CASE" per case to $OUT/sanitize_summary.txt and the sanitizer's summary
# lines to $OUT/sanitize_TOOL.txt (the whole log tail when a case fails). Stops before a case once
# fewer than 20 s of the deadline are left; cases listed as "TOOL CASE" in done-list are skipped.
set -u
tool=${1:?usage: cuda_sanitize.sh memcheck|racecheck [deadline-seconds] [done-list]}
deadline=${2:-3600}
done_list=${3:-/dev/null}
test_cuda=${TEST_CUDA:-build-cuda/tests/test_cuda}
out=${OUT:-cuda-sanitize}
mkdir -p "$out"
export LANGSVR_TEST_REQUIRE_CUDA=1
sanitizer=$(command -v compute-sanitizer || ls /usr/local/cuda*/bin/compute-sanitizer 2>/dev/null | head -1)
if [[ -z "$sanitizer" ]]; then echo "cuda_sanitize: compute-sanitizer not found (CUDA toolkit's bin/)" >&2; exit 2; fi
case "$tool" in
  memcheck) extra=(--leak-check full) ;;
  racecheck) extra=(--racecheck-report all) ;;
  *) echo "cuda_sanitize: unknown tool '$tool' (memcheck or racecheck)" >&2; exit 2 ;;
esac
cases=$(mktemp)
log=$(mktemp)
trap 'rm -f "$cases" "$log"' EXIT
"$test_cuda" --list-test-cases --no-version 2>/dev/null | grep -v -E '^\[doctest\]|^=+$|timing' | sed '/^$/d' > "$cases"
while IFS= read -r name; do
  grep -qxF "$tool $name" "$done_list" && continue
  left=$((deadline - SECONDS))
  if (( left < 20 )); then echo "$tool deadline: stopped before: $name" >> "$out/sanitize_summary.txt"; break; fi
  pattern=$(printf '%s' "$name" | sed 's/[][*?,\\]/?/g')  # doctest filters: commas separate, * and ? match
  start=$SECONDS
  timeout "$left" "$sanitizer" --tool "$tool" "${extra[@]}" --error-exitcode 3 "$test_cuda" -tc="$pattern" > "$log" 2>&1
  rc=$?
  echo "$tool rc=$rc $((SECONDS - start))s $name" >> "$out/sanitize_summary.txt"
  { echo "=== $tool: $name (rc=$rc)"
    grep -E 'SKIPPED|ERROR SUMMARY|LEAK SUMMARY|RACECHECK SUMMARY|Error|Hazard|test cases:|Status:' "$log" | head -20
    (( rc != 0 )) && tail -60 "$log"; } >> "$out/sanitize_$tool.txt"
done < "$cases"
