# SPDX-License-Identifier: Apache-2.0
# Benchmark programs (see bench/README.md). Results name the commit they were built from.

# The commit, read at configure time; configure re-runs when HEAD moves so the stamp stays true.
execute_process(
  COMMAND git rev-parse --short HEAD
  WORKING_DIRECTORY ${CMAKE_SOURCE_DIR}
  OUTPUT_VARIABLE LANGSVR_GIT_COMMIT
  OUTPUT_STRIP_TRAILING_WHITESPACE
  RESULT_VARIABLE langsvr_git_result
  ERROR_QUIET)
if(NOT langsvr_git_result EQUAL 0 OR LANGSVR_GIT_COMMIT STREQUAL "")
  set(LANGSVR_GIT_COMMIT "unknown")
endif()
execute_process(
  COMMAND git rev-parse --absolute-git-dir
  WORKING_DIRECTORY ${CMAKE_SOURCE_DIR}
  OUTPUT_VARIABLE langsvr_git_dir
  OUTPUT_STRIP_TRAILING_WHITESPACE
  RESULT_VARIABLE langsvr_git_dir_result
  ERROR_QUIET)
if(langsvr_git_dir_result EQUAL 0 AND EXISTS "${langsvr_git_dir}/logs/HEAD")
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS "${langsvr_git_dir}/logs/HEAD")
endif()

foreach(program bench_train bench_render bench_clip bench_query bench_geometry bench_language bench_viewer bench_grid)
  add_executable(${program} ${program}.cpp)
  set_target_properties(${program} PROPERTIES OUTPUT_NAME ${program})
  target_link_libraries(${program} PRIVATE langsvr_core langsvr_cli_args fmt::fmt nlohmann_json::nlohmann_json)
  target_compile_definitions(${program} PRIVATE LANGSVR_GIT_COMMIT="${LANGSVR_GIT_COMMIT}")
  langsvr_set_warnings(${program})
endforeach()
