# SPDX-License-Identifier: Apache-2.0
# A standalone C++17 consumer of the installed package, through the header-only langsvr.hpp:
#   cmake -S examples/cpp_embed -B build-cpp_embed -DCMAKE_PREFIX_PATH=<langsvr prefix> && cmake --build build-cpp_embed
cmake_minimum_required(VERSION 3.16)
project(langsvr_cpp_embed LANGUAGES CXX)

# Built from the langsvr tree (examples/CMakeLists.txt), langsvr::langsvr is the in-tree target.
if(NOT LANGSVR_EXAMPLES_IN_TREE)
  find_package(langsvr CONFIG REQUIRED)
endif()

add_executable(cpp_embed cpp_embed.cpp)
set_target_properties(cpp_embed PROPERTIES CXX_STANDARD 17 CXX_STANDARD_REQUIRED ON CXX_EXTENSIONS OFF)
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(cpp_embed PRIVATE -Wall -Wextra -pedantic)
endif()
target_link_libraries(cpp_embed PRIVATE langsvr::langsvr)
