# SPDX-License-Identifier: Apache-2.0
# Tests of the C ABI, written in C against the shared library only (no C++ core on the path).

# The public C headers under strict C99 (compile-only: an object library nothing links).
add_library(langsvr_c99_headers OBJECT c99_headers.c)
target_link_libraries(langsvr_c99_headers PRIVATE langsvr)  # its include directories only
set_target_properties(langsvr_c99_headers PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
target_compile_options(langsvr_c99_headers PRIVATE -std=c99 -Wall -Wextra -pedantic -Werror -Wstrict-prototypes)

# langsvr.hpp under strict C++17, the same way.
add_library(langsvr_cpp17_header OBJECT cpp17_header.cpp)
target_link_libraries(langsvr_cpp17_header PRIVATE langsvr)  # its include directories only
set_target_properties(langsvr_cpp17_header PROPERTIES CXX_STANDARD 17 CXX_STANDARD_REQUIRED ON CXX_EXTENSIONS OFF)
target_compile_options(langsvr_cpp17_header PRIVATE -Wall -Wextra -pedantic -Werror)

# The behaviour of the C ABI, from C.
find_package(Threads REQUIRED)
add_executable(test_capi test_capi.c)
target_link_libraries(test_capi PRIVATE langsvr Threads::Threads m)
set_target_properties(test_capi PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
if(LANGSVR_SANITIZE)
  # The C++ core inside liblangsvr.so needs the sanitizers' C++ runtime, which a C link omits.
  set_target_properties(test_capi PROPERTIES LINKER_LANGUAGE CXX)
endif()
target_compile_options(test_capi PRIVATE -Wall -Wextra -pedantic)
add_test(NAME capi COMMAND test_capi ${CMAKE_CURRENT_BINARY_DIR})
set_tests_properties(capi PROPERTIES TIMEOUT 300 ENVIRONMENT "LANGSVR_NUM_THREADS=2")

# Only langsvr_* leaves the shared library.
find_program(LANGSVR_NM NAMES ${CMAKE_NM} nm)
if(LANGSVR_NM)
  add_test(NAME capi_exports COMMAND ${CMAKE_COMMAND} -DNM=${LANGSVR_NM} -DLIBRARY=$<TARGET_FILE:langsvr>
           -P ${CMAKE_CURRENT_SOURCE_DIR}/check_exports.cmake)
endif()
