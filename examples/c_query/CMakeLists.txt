# SPDX-License-Identifier: Apache-2.0
# A standalone C99 consumer of the installed package:
#   cmake -S examples/c_query -B build-c_query -DCMAKE_PREFIX_PATH=<langsvr prefix> && cmake --build build-c_query
cmake_minimum_required(VERSION 3.16)
project(langsvr_c_query LANGUAGES C)

# Built from the langsvr tree (examples/CMakeLists.txt), langsvr::langsvr is the in-tree target.
if(NOT LANGSVR_EXAMPLES_IN_TREE)
  find_package(langsvr CONFIG REQUIRED)
endif()

add_executable(c_query c_query.c)
set_target_properties(c_query PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
if(CMAKE_C_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(c_query PRIVATE -Wall -Wextra -pedantic)
endif()
target_link_libraries(c_query PRIVATE langsvr::langsvr)
