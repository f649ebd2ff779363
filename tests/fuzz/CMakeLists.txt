# SPDX-License-Identifier: Apache-2.0
# libFuzzer targets, one per parser (docs/fuzzing.md). Built when LANGSVR_FUZZ is ON (the
# top-level CMakeLists.txt defines it, checks for Clang, and compiles the whole project with
# -fsanitize=fuzzer-no-link unless LANGSVR_FUZZ_COVERAGE is OFF); meant for a build tree of its
# own with LANGSVR_SANITIZE=address,undefined. This file adds -fsanitize=fuzzer to the fuzz
# targets only (libFuzzer's main and runtime). scripts/fuzz.sh configures such a tree and runs
# the targets; scripts/sanitize.sh address runs their short CTest runs without coverage.
if(NOT LANGSVR_FUZZ)
  return()
endif()
if(NOT LANGSVR_FUZZ_COVERAGE)
  message(STATUS "langsvr: fuzz targets without coverage instrumentation: short regression runs only")
endif()

# Target name suffix = source file fuzz_<name>.cpp = corpus folder corpus/<name> (= <name>.dict).
set(LANGSVR_FUZZ_TARGETS lsvr transforms_json colmap_text colmap_binary npy safetensors ovs_label image)
set(LANGSVR_FUZZ_CI_RUNS 200000 CACHE STRING "CTest fuzz_* runs: new executions after the seed corpus")
set(LANGSVR_FUZZ_CI_SECONDS 15 CACHE STRING "CTest fuzz_* runs: time limit of each, in seconds")

foreach(name ${LANGSVR_FUZZ_TARGETS})
  add_executable(fuzz_${name} fuzz_${name}.cpp)
  target_link_libraries(fuzz_${name} PRIVATE langsvr_core)
  target_compile_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  langsvr_set_warnings(fuzz_${name})

  set(dict "")
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${name}.dict)
    set(dict ${CMAKE_CURRENT_SOURCE_DIR}/${name}.dict)
  endif()
  # A short run over the seed corpus; new inputs go to a scratch folder in the build tree, so the
  # committed corpus is never written to. Failing inputs are left in fuzz-artifacts/.
  add_test(NAME fuzz_${name}
           COMMAND ${CMAKE_COMMAND} -DFUZZER=$<TARGET_FILE:fuzz_${name}>
                   -DSEEDS=${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name} -DDICT=${dict}
                   -DWORK=${CMAKE_CURRENT_BINARY_DIR}/fuzz-run/${name}
                   -DARTIFACTS=${CMAKE_CURRENT_BINARY_DIR}/fuzz-artifacts
                   -DRUNS=${LANGSVR_FUZZ_CI_RUNS} -DSECONDS=${LANGSVR_FUZZ_CI_SECONDS}
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/run_fuzz_test.cmake)
  set_tests_properties(fuzz_${name} PROPERTIES TIMEOUT 300 LABELS fuzz)
endforeach()

# stb's decoders instrumented (see the file). Without two of UBSan's checks, for arithmetic that
# stb 2.27 gets wrong on corrupt JPEG data and that langsvr cannot prevent from outside (the
# values come out of the entropy-coded data), neither of which touches memory (docs/fuzzing.md):
#  - shift: its bit reader shifts by 32 or more (its code_bits goes negative);
#  - signed-integer-overflow: DC prediction times the quantizer overflows an int
#    (stbi__jpeg_decode_block; stb 2.28 added the checks).
# ASan and every other UBSan check stay on.
target_sources(fuzz_image PRIVATE stb_image_instrumented.cpp)
set_source_files_properties(stb_image_instrumented.cpp PROPERTIES COMPILE_OPTIONS "-fno-sanitize=shift,signed-integer-overflow")
target_link_libraries(fuzz_image PRIVATE langsvr_stb)

# Writes the seed corpora from the library's own writers (tests/fuzz/make_corpus.cpp).
add_executable(fuzz_make_corpus make_corpus.cpp)
target_link_libraries(fuzz_make_corpus PRIVATE langsvr_core OpenEXR::OpenEXR ZLIB::ZLIB langsvr_stb)
target_compile_definitions(fuzz_make_corpus PRIVATE LANGSVR_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
langsvr_set_warnings(fuzz_make_corpus)
