# SPDX-License-Identifier: Apache-2.0
cmake_minimum_required(VERSION 3.20)
project(langsvr VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(LANGSVR_BUILD_TESTS "Build the test suite" ON)
option(LANGSVR_BUILD_TOOLS "Build the langsvr command-line tool" ON)
option(LANGSVR_BUILD_BENCH "Build the bench/ programs" ON)
option(LANGSVR_BUILD_EXAMPLES "Build the examples" ON)
# LANGSVR_WITH_CUDA (ON where nvcc is found) is defined in cmake/LangsvrCuda.cmake, included below
# after langsvr_core; the CPU build never needs CUDA.

# Instrumented builds for the test suite (docs/testing.md): "address,undefined" (with clang, also
# the fuzz targets' coverage) or "thread". Everything, the core included, is compiled with it.
set(LANGSVR_SANITIZE "" CACHE STRING "Sanitizers to build everything with: address,undefined or thread (empty: none)")
option(LANGSVR_FUZZ "Build the libFuzzer targets of tests/fuzz (clang only; docs/fuzzing.md)" OFF)
if(LANGSVR_SANITIZE)
  add_compile_options(-fsanitize=${LANGSVR_SANITIZE} -fno-sanitize-recover=all -fno-omit-frame-pointer)
  add_link_options(-fsanitize=${LANGSVR_SANITIZE})
endif()
if(LANGSVR_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "langsvr: LANGSVR_FUZZ needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++ "
                        "(Debian packages clang and libclang-rt-14-dev; scripts/setup.sh installs them)")
  endif()
  # Coverage for libFuzzer in everything the fuzz targets reach; only they link the fuzzer itself.
  # CI's short runs over the seed corpora turn it off: it costs a third more compile time.
  option(LANGSVR_FUZZ_COVERAGE "Instrument the whole build for libFuzzer's coverage feedback" ON)
  if(LANGSVR_FUZZ_COVERAGE)
    add_compile_options(-fsanitize=fuzzer-no-link)
  endif()
endif()

list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")
include(LangsvrDependencies)
include(LangsvrWarnings)

# ---- the C++ core ----------------------------------------------------------------------------
# Everything in src/ as one static library (position-independent). The tools, benchmarks and
# tests use its C++ API directly; the shared library below wraps it in the C ABI. Sources are
# globbed per module folder so adding a file needs no edit here; CONFIGURE_DEPENDS re-globs.
configure_file(cmake/langsvr_version.h.in ${CMAKE_CURRENT_BINARY_DIR}/include/langsvr/langsvr_version.h @ONLY)
file(GLOB_RECURSE LANGSVR_CORE_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp")
add_library(langsvr_core STATIC ${LANGSVR_CORE_SOURCES})
add_library(langsvr::core ALIAS langsvr_core)
target_include_directories(langsvr_core
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<BUILD_INTERFACE:${CMAKE_CURRENT_BINARY_DIR}/include>
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(langsvr_core
  PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json
  PRIVATE fmt::fmt OpenEXR::OpenEXR langsvr_stb Threads::Threads ZLIB::ZLIB)
# tinygltf: only its header. src/io/tinygltf_impl.cpp compiles the implementation into the core
# (hidden, like all of it), so nothing links Debian's libtinygltf.so.
target_include_directories(langsvr_core SYSTEM PRIVATE $<TARGET_PROPERTY:TinyGLTF::TinyGLTF,INTERFACE_INCLUDE_DIRECTORIES>)
set_target_properties(langsvr_core PROPERTIES
  POSITION_INDEPENDENT_CODE ON CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
langsvr_set_warnings(langsvr_core)

# ---- the CUDA backend (optional) ---------------------------------------------------------------
# langsvr_cuda (src/cuda/*.cu), linked into langsvr_core when LANGSVR_WITH_CUDA is ON.
include(LangsvrCuda)

# ---- the shared library: the stable C ABI ---------------------------------------------------
# liblangsvr.so = capi/ over the core; a version script exports langsvr_* only.
file(GLOB LANGSVR_CAPI_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/capi/*.cpp")
add_library(langsvr SHARED ${LANGSVR_CAPI_SOURCES})
add_library(langsvr::langsvr ALIAS langsvr)
target_include_directories(langsvr
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<BUILD_INTERFACE:${CMAKE_CURRENT_BINARY_DIR}/include>
         $<INSTALL_INTERFACE:include>)
target_link_libraries(langsvr PRIVATE langsvr_core)
# capi/ formats messages with fmt: its headers only (the library itself comes with langsvr_core),
# so the exported target names no fmt dependency.
target_include_directories(langsvr PRIVATE $<TARGET_PROPERTY:fmt::fmt,INTERFACE_INCLUDE_DIRECTORIES>)
target_compile_definitions(langsvr PRIVATE $<TARGET_PROPERTY:fmt::fmt,INTERFACE_COMPILE_DEFINITIONS>)
target_compile_definitions(langsvr PRIVATE LANGSVR_BUILDING_LIBRARY)
target_link_options(langsvr PRIVATE "LINKER:--version-script=${CMAKE_CURRENT_SOURCE_DIR}/capi/langsvr.map")
if(NOT LANGSVR_SANITIZE)
  # A sanitized shared library leaves the sanitizer runtime to the executable that loads it.
  target_link_options(langsvr PRIVATE "LINKER:--no-undefined")
endif()
set_target_properties(langsvr PROPERTIES
  VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR}.${PROJECT_VERSION_MINOR}
  C_VISIBILITY_PRESET hidden CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON
  LINK_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/capi/langsvr.map)
langsvr_set_warnings(langsvr)

if(LANGSVR_BUILD_TOOLS OR LANGSVR_BUILD_BENCH)
  add_subdirectory(tools)  # the bench programs share its argument parser
endif()
if(LANGSVR_BUILD_BENCH)
  add_subdirectory(bench)
endif()
if(LANGSVR_BUILD_EXAMPLES)
  add_subdirectory(examples)
endif()
if(LANGSVR_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
include(LangsvrInstall)
