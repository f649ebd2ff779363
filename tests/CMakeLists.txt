# SPDX-License-Identifier: Apache-2.0
# One doctest executable per folder of tests/unit (one module each), registered with CTest.
# Folders are globbed, so a new module's tests need no edit here.

# Tests that read ../shared (real datasets, CLIP data) find it here; they skip when it is absent.
set(LANGSVR_SHARED_DIR "${CMAKE_SOURCE_DIR}/../shared" CACHE PATH "The project's shared/ folder")

add_library(langsvr_test_support STATIC support/test_main.cpp support/test_support.cpp support/test_scenes.cpp)
target_link_libraries(langsvr_test_support PUBLIC langsvr_core doctest::doctest fmt::fmt)
target_include_directories(langsvr_test_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/support
                           ${CMAKE_SOURCE_DIR}/src)
# Tests read glTF through src/io/tinygltf_config.h: tinygltf's header, and the core's one copy of
# its implementation (linking libtinygltf.so too would give two).
target_include_directories(langsvr_test_support SYSTEM PUBLIC
                           $<TARGET_PROPERTY:TinyGLTF::TinyGLTF,INTERFACE_INCLUDE_DIRECTORIES>)
target_compile_definitions(langsvr_test_support PUBLIC
  LANGSVR_SHARED_DIR="${LANGSVR_SHARED_DIR}" LANGSVR_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data")

# Which modules to build: all by default. CI's trees split them (docs/testing.md): the Release
# tree builds only what needs optimised code, the sanitized tree everything else.
set(LANGSVR_TEST_MODULES "all" CACHE STRING "tests/unit folders to build as test modules (\"all\" or a list)")
set(LANGSVR_SKIP_TEST_MODULES "" CACHE STRING "tests/unit folders not to build")
file(GLOB _langsvr_module_dirs LIST_DIRECTORIES true "${CMAKE_CURRENT_SOURCE_DIR}/unit/*")
foreach(module_dir ${_langsvr_module_dirs})
  get_filename_component(module ${module_dir} NAME)
  if(NOT "${LANGSVR_TEST_MODULES}" STREQUAL "all" AND NOT module IN_LIST LANGSVR_TEST_MODULES)
    continue()
  endif()
  if(module IN_LIST LANGSVR_SKIP_TEST_MODULES)
    continue()
  endif()
  if(IS_DIRECTORY ${module_dir})
    file(GLOB module_sources CONFIGURE_DEPENDS "${module_dir}/*.cpp")
    if(module_sources)
      add_executable(test_${module} ${module_sources})
      target_link_libraries(test_${module} PRIVATE langsvr_test_support nlohmann_json::nlohmann_json
                            OpenEXR::OpenEXR langsvr_stb)
      langsvr_set_warnings(test_${module})
      add_test(NAME ${module} COMMAND test_${module})
      set_tests_properties(${module} PROPERTIES TIMEOUT 900)
    endif()
  endif()
endforeach()

# The CLI tests and the crash test (SIGKILL and resume of `langsvr train`) run the built tool;
# they skip with a message where LANGSVR_CLI is unset.
foreach(module cli crash)
  if(TARGET langsvr_cli AND TARGET test_${module})
    set_tests_properties(${module} PROPERTIES ENVIRONMENT "LANGSVR_CLI=$<TARGET_FILE:langsvr_cli>")
    add_dependencies(test_${module} langsvr_cli)
  endif()
endforeach()

# The CLI tests talk to `langsvr serve` over HTTP.
if(TARGET test_cli AND TARGET langsvr_httplib)
  target_link_libraries(test_cli PRIVATE langsvr_httplib)
  target_compile_definitions(test_cli PRIVATE LANGSVR_TEST_HAS_HTTPLIB=1)
endif()

# The concurrency test queries one scene from many threads through the C ABI (the shared
# library) as well as through the C++ core.
if(TARGET test_concurrency)
  target_link_libraries(test_concurrency PRIVATE langsvr)
endif()

# The end-to-end reconstruction test trains for about 3 minutes; pin its thread count so its
# result is the recorded one (gradient sums are per thread).
if(TARGET test_acceptance)
  set_tests_properties(acceptance PROPERTIES ENVIRONMENT "LANGSVR_NUM_THREADS=2")
endif()

# The C ABI from C (tests/capi) and the installed package from outside (tests/package).
add_subdirectory(capi)
add_subdirectory(package)
# libFuzzer targets for every parser, with LANGSVR_FUZZ=ON in a Clang tree (docs/fuzzing.md).
add_subdirectory(fuzz)

# The Python binding's tests, over the shared library just built. They need Debian's python3 and
# python3-numpy (scripts/setup.sh installs them); without NumPy every case is skipped.
find_program(LANGSVR_SYSTEM_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(LANGSVR_SYSTEM_PYTHON)
  add_test(NAME python
           COMMAND ${LANGSVR_SYSTEM_PYTHON} -m unittest discover -s ${CMAKE_SOURCE_DIR}/bindings/python/tests -v)
  set_tests_properties(python PROPERTIES ENVIRONMENT "LANGSVR_LIBRARY=$<TARGET_FILE:langsvr>" TIMEOUT 600)
endif()

# The viewer end to end in headless Chromium (tests/e2e, docs/viewer.md): `langsvr train --serve`
# and `langsvr serve` driven by playwright-core. It needs node, Debian's chromium and
# tests/e2e/node_modules (scripts/setup.sh --tests installs them) and is skipped (exit code 77,
# with the reason) without them. Screenshots land in <build>/test-artifacts/viewer.
find_program(LANGSVR_NODE node)
if(TARGET langsvr_cli AND LANGSVR_NODE)
  add_test(NAME viewer_e2e
           COMMAND ${LANGSVR_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/e2e/viewer_e2e.mjs --langsvr $<TARGET_FILE:langsvr_cli>
                   --work ${CMAKE_CURRENT_BINARY_DIR}/e2e-work --artifacts ${CMAKE_BINARY_DIR}/test-artifacts/viewer)
  set_tests_properties(viewer_e2e PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 900)
endif()
