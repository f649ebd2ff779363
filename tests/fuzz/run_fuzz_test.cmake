# SPDX-License-Identifier: Apache-2.0
# One CTest fuzz run (tests/fuzz/CMakeLists.txt): a fresh scratch corpus folder, the seeds read
# from their committed folder, a bounded number of new executions. Fails when the fuzzer does.
file(REMOVE_RECURSE ${WORK})
file(MAKE_DIRECTORY ${WORK} ${ARTIFACTS})
get_filename_component(name ${FUZZER} NAME)
set(args -runs=${RUNS} -max_total_time=${SECONDS} -timeout=10 -rss_limit_mb=2048 -print_final_stats=1
         -artifact_prefix=${ARTIFACTS}/${name}-)
if(DICT)
  list(APPEND args -dict=${DICT})
endif()
execute_process(COMMAND ${FUZZER} ${args} ${WORK} ${SEEDS} RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "${name} failed (exit code ${rc}); the failing input is in ${ARTIFACTS}")
endif()
