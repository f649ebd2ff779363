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
# CUDA is filled in by the CUDA backend work; the CPU build never needs it.
option(LANGSVR_WITH_CUDA "Build the CUDA backend (needs nvcc)" OFF)

list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")
include(LangsvrDependencies)
include(LangsvrWarnings)

# ---- the library ----------------------------------------------------------------------------
# One shared library from src/ and capi/. Sources are globbed per module folder so adding a file
# needs no edit here; CONFIGURE_DEPENDS re-globs on every build.
file(GLOB_RECURSE LANGSVR_SOURCES CONFIGURE_DEPENDS
     "${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp" "${CMAKE_CURRENT_SOURCE_DIR}/capi/*.cpp")
add_library(langsvr SHARED ${LANGSVR_SOURCES})
add_library(langsvr::langsvr ALIAS langsvr)
target_include_directories(langsvr
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(langsvr
  PUBLIC Eigen3::Eigen
  PRIVATE fmt::fmt nlohmann_json::nlohmann_json OpenEXR::OpenEXR langsvr_stb Threads::Threads)
set_target_properties(langsvr PROPERTIES
  VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR}.${PROJECT_VERSION_MINOR}
  POSITION_INDEPENDENT_CODE ON)
langsvr_set_warnings(langsvr)

if(LANGSVR_BUILD_TOOLS)
  add_subdirectory(tools)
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
