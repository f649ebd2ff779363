# SPDX-License-Identifier: Apache-2.0
# The .lsvr corruption tests (tests/unit/io/test_lsvr_file.cpp: truncation at every offset, byte
# flips in every section, hand-made malformed files) rebuilt under AddressSanitizer and
# UndefinedBehaviorSanitizer together with the sources they exercise, so a bad file that slipped
# past a check would show up as a sanitizer report rather than silently.
option(LANGSVR_SANITIZER_TESTS "Build the .lsvr reader tests under ASan + UBSan" ON)
if(NOT LANGSVR_SANITIZER_TESTS OR NOT CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  return()
endif()

set(src ${CMAKE_SOURCE_DIR}/src)
file(GLOB grid_sources ${src}/grid/*.cpp)
add_executable(test_lsvr_sanitized
  ${CMAKE_SOURCE_DIR}/tests/unit/io/test_lsvr_file.cpp
  ${CMAKE_SOURCE_DIR}/tests/support/test_main.cpp ${CMAKE_SOURCE_DIR}/tests/support/test_support.cpp
  ${src}/io/lsvr_file.cpp ${src}/scene.cpp ${src}/language/feature_codec.cpp ${src}/language/autoencoder.cpp
  ${src}/language/dense_kernels.cpp ${src}/language/feature_modulation.cpp ${src}/optim/adam.cpp ${src}/core/camera.cpp
  ${src}/util/checksum.cpp ${src}/util/files.cpp ${src}/util/parallel.cpp ${grid_sources})
target_include_directories(test_lsvr_sanitized PRIVATE ${CMAKE_SOURCE_DIR}/include ${CMAKE_BINARY_DIR}/include
                           ${CMAKE_SOURCE_DIR}/tests/support ${src})
target_compile_definitions(test_lsvr_sanitized PRIVATE LANGSVR_SHARED_DIR="${LANGSVR_SHARED_DIR}"
                           LANGSVR_TEST_DATA_DIR="${CMAKE_SOURCE_DIR}/tests/data")
target_link_libraries(test_lsvr_sanitized PRIVATE doctest::doctest fmt::fmt nlohmann_json::nlohmann_json Eigen3::Eigen
                      Threads::Threads)
set(sanitize -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
target_compile_options(test_lsvr_sanitized PRIVATE ${sanitize} -O1 -g)
target_link_options(test_lsvr_sanitized PRIVATE ${sanitize})
add_test(NAME lsvr_sanitized COMMAND test_lsvr_sanitized)
set_tests_properties(lsvr_sanitized PROPERTIES TIMEOUT 900 ENVIRONMENT "ASAN_OPTIONS=detect_leaks=1:abort_on_error=0")
