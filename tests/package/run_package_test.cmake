# SPDX-License-Identifier: Apache-2.0
# The package test (CTest "package"), run as `cmake -D... -P run_package_test.cmake`:
#   1. cmake --install the build tree into WORK_DIR/prefix; check the installed file set;
#   2. configure and build examples/c_query and examples/cpp_embed with find_package(langsvr)
#      against that prefix only;
#   3. compile pkgconfig_consumer.c with `cc $(pkg-config --cflags --libs langsvr)` and run it:
#      it trains the tiny procedural scene and saves WORK_DIR/scene.lsvr;
#   4. run c_query and cpp_embed on that scene, with LD_LIBRARY_PATH set to the prefix's lib.
foreach(var LANGSVR_SOURCE_DIR LANGSVR_BUILD_DIR LANGSVR_VERSION LANGSVR_LIBDIR WORK_DIR GENERATOR C_COMPILER
            CXX_COMPILER)
  if(NOT DEFINED ${var} OR "${${var}}" STREQUAL "")
    message(FATAL_ERROR "run_package_test.cmake: -D${var}=... is required")
  endif()
endforeach()
if(NOT CONFIG)
  set(CONFIG Release)
endif()

set(prefix "${WORK_DIR}/prefix")
set(libdir "${prefix}/${LANGSVR_LIBDIR}")
file(REMOVE_RECURSE "${WORK_DIR}")
file(MAKE_DIRECTORY "${WORK_DIR}")

# Runs a command; stops the test with its output if it fails. Extra args: the command.
function(run_step name)
  execute_process(COMMAND ${ARGN} WORKING_DIRECTORY "${WORK_DIR}"
    RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "package test: ${name} failed (${rc})\ncommand: ${ARGN}\n${out}\n${err}")
  endif()
  set(step_output "${out}${err}" PARENT_SCOPE)
  message(STATUS "package test: ${name}: ok")
endfunction()

# ---- 1. install ----------------------------------------------------------------------------------
run_step("install" ${CMAKE_COMMAND} --install "${LANGSVR_BUILD_DIR}" --prefix "${prefix}" --config ${CONFIG})

string(REGEX MATCH "^([0-9]+)\\.([0-9]+)" _ "${LANGSVR_VERSION}")
set(soversion "${CMAKE_MATCH_1}.${CMAKE_MATCH_2}")
set(expected
  include/langsvr/langsvr.h include/langsvr/langsvr_format.h include/langsvr/langsvr.hpp
  include/langsvr/langsvr_version.h
  ${LANGSVR_LIBDIR}/liblangsvr.so ${LANGSVR_LIBDIR}/liblangsvr.so.${soversion}
  ${LANGSVR_LIBDIR}/liblangsvr.so.${LANGSVR_VERSION}
  ${LANGSVR_LIBDIR}/cmake/langsvr/langsvrConfig.cmake ${LANGSVR_LIBDIR}/cmake/langsvr/langsvrConfigVersion.cmake
  ${LANGSVR_LIBDIR}/cmake/langsvr/langsvrTargets.cmake ${LANGSVR_LIBDIR}/pkgconfig/langsvr.pc)
foreach(f IN LISTS expected)
  if(NOT EXISTS "${prefix}/${f}")
    message(FATAL_ERROR "package test: ${f} was not installed")
  endif()
endforeach()
if(NOT IS_SYMLINK "${libdir}/liblangsvr.so" OR NOT IS_SYMLINK "${libdir}/liblangsvr.so.${soversion}")
  message(FATAL_ERROR "package test: liblangsvr.so and liblangsvr.so.${soversion} must be symlinks")
endif()
# Only the public headers: the C++ core stays inside the library.
file(GLOB_RECURSE installed_headers RELATIVE "${prefix}/include" "${prefix}/include/*")
list(SORT installed_headers)
set(public_headers langsvr/langsvr.h langsvr/langsvr.hpp langsvr/langsvr_format.h langsvr/langsvr_version.h)
if(NOT installed_headers STREQUAL public_headers)
  message(FATAL_ERROR "package test: installed headers are '${installed_headers}', expected '${public_headers}'")
endif()
file(GLOB installed_libs RELATIVE "${libdir}" "${libdir}/*.a")
if(installed_libs)
  message(FATAL_ERROR "package test: static libraries were installed: ${installed_libs}")
endif()
file(GLOB target_files "${libdir}/cmake/langsvr/langsvrTargets*.cmake")
foreach(f IN LISTS target_files)
  file(READ "${f}" text)
  # The imported target has include/ as its whole interface: no link interface, no C++ deps.
  foreach(word INTERFACE_LINK_LIBRARIES INTERFACE_COMPILE_OPTIONS langsvr_core Eigen OpenEXR nlohmann
               "${LANGSVR_SOURCE_DIR}/" "${LANGSVR_BUILD_DIR}/")
    string(FIND "${text}" "${word}" at)
    if(NOT at EQUAL -1)
      message(FATAL_ERROR "package test: ${f} mentions '${word}': the exported package must stand alone")
    endif()
  endforeach()
  # A PRIVATE shared dependency is only recorded for the linker's -rpath-link; consumers without
  # that target skip it. Tolerated, but reported.
  if(text MATCHES "IMPORTED_LINK_DEPENDENT_LIBRARIES[A-Z_]* \"([^\"]*)\"")
    message(STATUS "package test: note: ${f} records IMPORTED_LINK_DEPENDENT_LIBRARIES '${CMAKE_MATCH_1}'")
  endif()
endforeach()

# ---- 2. the examples, with find_package(langsvr) --------------------------------------------------
foreach(example c_query cpp_embed)
  set(bin "${WORK_DIR}/build-${example}")
  run_step("configure examples/${example}" ${CMAKE_COMMAND} -S "${LANGSVR_SOURCE_DIR}/examples/${example}" -B "${bin}"
    -G "${GENERATOR}" -DCMAKE_BUILD_TYPE=${CONFIG} -DCMAKE_PREFIX_PATH=${prefix}
    -DCMAKE_C_COMPILER=${C_COMPILER} -DCMAKE_CXX_COMPILER=${CXX_COMPILER}
    -DCMAKE_FIND_USE_PACKAGE_REGISTRY=OFF -DCMAKE_FIND_USE_SYSTEM_PACKAGE_REGISTRY=OFF)
  # It must have found the scratch prefix, not the build tree or a system install.
  file(STRINGS "${bin}/CMakeCache.txt" found_dir REGEX "^langsvr_DIR:")
  string(FIND "${found_dir}" "${prefix}/" at)
  if(NOT at GREATER -1)
    message(FATAL_ERROR "package test: examples/${example} found langsvr elsewhere: ${found_dir}")
  endif()
  run_step("build examples/${example}" ${CMAKE_COMMAND} --build "${bin}" --config ${CONFIG} --parallel 2)
endforeach()
# A version outside the same major.minor must be refused (SameMinorVersion).
file(WRITE "${WORK_DIR}/version-check/CMakeLists.txt"
  "cmake_minimum_required(VERSION 3.16)\nproject(version_check NONE)\n"
  "find_package(langsvr ${LANGSVR_VERSION} CONFIG REQUIRED)\n"
  "find_package(langsvr 99.0 CONFIG QUIET)\nif(langsvr_FOUND)\n  message(FATAL_ERROR \"99.0 accepted\")\nendif()\n")
run_step("find_package version check" ${CMAKE_COMMAND} -S "${WORK_DIR}/version-check"
  -B "${WORK_DIR}/version-check/build" -G "${GENERATOR}" -DCMAKE_PREFIX_PATH=${prefix})

# ---- 3. a pkg-config consumer ------------------------------------------------------------------------
find_program(PKG_CONFIG NAMES pkg-config pkgconf)
if(NOT PKG_CONFIG)
  message(FATAL_ERROR "package test: pkg-config not found (apt-get install pkg-config)")
endif()
set(pc_env "PKG_CONFIG_PATH=${libdir}/pkgconfig")
run_step("pkg-config --modversion" ${CMAKE_COMMAND} -E env ${pc_env} ${PKG_CONFIG} --modversion langsvr)
string(STRIP "${step_output}" pc_version)
if(NOT pc_version STREQUAL LANGSVR_VERSION)
  message(FATAL_ERROR "package test: pkg-config says version '${pc_version}', expected ${LANGSVR_VERSION}")
endif()
run_step("pkg-config --cflags --libs" ${CMAKE_COMMAND} -E env ${pc_env} ${PKG_CONFIG} --cflags --libs langsvr)
string(STRIP "${step_output}" pc_flags)
separate_arguments(pc_flags UNIX_COMMAND "${pc_flags}")
run_step("cc pkgconfig_consumer.c $(pkg-config --cflags --libs langsvr)" ${C_COMPILER} -std=c99 -Wall -Wextra -pedantic
  -Werror "${LANGSVR_SOURCE_DIR}/tests/package/pkgconfig_consumer.c" ${pc_flags} -o "${WORK_DIR}/pkgconfig_consumer")

# ---- 4. run them against the installed library -----------------------------------------------------
set(run_env "LD_LIBRARY_PATH=${libdir}")
run_step("pkgconfig_consumer (tiny training)" ${CMAKE_COMMAND} -E env ${run_env}
  "${WORK_DIR}/pkgconfig_consumer" "${WORK_DIR}/scene.lsvr")
# The consumer must have used the installed library, not one from the build tree.
run_step("ldd pkgconfig_consumer" ${CMAKE_COMMAND} -E env ${run_env} ldd "${WORK_DIR}/pkgconfig_consumer")
string(FIND "${step_output}" "${libdir}/liblangsvr.so.${soversion}" at)
if(at EQUAL -1)
  message(FATAL_ERROR
    "package test: pkgconfig_consumer does not load ${libdir}/liblangsvr.so.${soversion}:\n${step_output}")
endif()

run_step("c_query" ${CMAKE_COMMAND} -E env ${run_env}
  "${WORK_DIR}/build-c_query/c_query" "${WORK_DIR}/scene.lsvr" "red ball" "${WORK_DIR}/c_query.ppm")
message(STATUS "c_query output:\n${step_output}")
foreach(needle "best pixel: (" "instances: " "relevancy map ")
  string(FIND "${step_output}" "${needle}" at)
  if(at EQUAL -1)
    message(FATAL_ERROR "package test: c_query printed no '${needle}'")
  endif()
endforeach()
foreach(f c_query.ppm c_query.relevancy.pgm)
  file(READ "${WORK_DIR}/${f}" magic LIMIT 3)
  if(NOT magic MATCHES "^P[56]")
    message(FATAL_ERROR "package test: ${f} is not a binary PPM/PGM")
  endif()
endforeach()
# A failure is reported with the library's message and exit code 1.
execute_process(COMMAND ${CMAKE_COMMAND} -E env ${run_env} "${WORK_DIR}/build-c_query/c_query"
  "${WORK_DIR}/missing.lsvr" "red ball" "${WORK_DIR}/x.ppm" RESULT_VARIABLE rc ERROR_VARIABLE err OUTPUT_QUIET)
if(NOT rc EQUAL 1 OR NOT err MATCHES "LANGSVR_ERROR_IO.*missing\\.lsvr")
  message(FATAL_ERROR "package test: c_query on a missing file: exit ${rc}, stderr '${err}'")
endif()

file(MAKE_DIRECTORY "${WORK_DIR}/frames")
run_step("cpp_embed" ${CMAKE_COMMAND} -E env ${run_env} "${WORK_DIR}/build-cpp_embed/cpp_embed"
  "${WORK_DIR}/scene.lsvr" "red ball" --frames 3 --size 64x48 --out "${WORK_DIR}/frames")
message(STATUS "cpp_embed output:\n${step_output}")
foreach(i 000 001 002)
  if(NOT EXISTS "${WORK_DIR}/frames/frame_${i}.ppm")
    message(FATAL_ERROR "package test: cpp_embed wrote no frames/frame_${i}.ppm")
  endif()
endforeach()
message(STATUS "package test: all steps passed")
