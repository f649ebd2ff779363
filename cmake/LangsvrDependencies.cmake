# SPDX-License-Identifier: Apache-2.0
# Finds every third-party dependency from Debian's packages. A missing one stops the configure
# step with the name of the Debian package to install (scripts/setup.sh installs them all).

function(langsvr_require_package name debian_package)
  find_package(${name} ${ARGN} QUIET)
  if(NOT ${name}_FOUND)
    message(FATAL_ERROR
      "langsvr: dependency '${name}' not found. Install the Debian package '${debian_package}' "
      "(apt-get install ${debian_package}), or run scripts/setup.sh as root.")
  endif()
endfunction()

find_package(Threads REQUIRED)
langsvr_require_package(Eigen3 libeigen3-dev CONFIG)
langsvr_require_package(fmt libfmt-dev CONFIG)
langsvr_require_package(nlohmann_json nlohmann-json3-dev CONFIG)
langsvr_require_package(OpenEXR libopenexr-dev CONFIG)
# tinygltf: the header only; the core compiles its implementation (src/io/tinygltf_impl.cpp).
langsvr_require_package(TinyGLTF libtinygltf-dev CONFIG)
# zlib reads CLIP's gzip'd BPE merge list (src/language/clip_tokenizer.cpp).
langsvr_require_package(ZLIB zlib1g-dev)
# cpp-httplib serves the viewer (`langsvr serve`). Debian ships it compiled (libcpp-httplib.so, with
# TLS and compression), so its compile definitions come from its pkg-config file.
if(LANGSVR_BUILD_TOOLS)
  find_package(PkgConfig QUIET)
  if(PkgConfig_FOUND)
    pkg_check_modules(LANGSVR_HTTPLIB QUIET IMPORTED_TARGET cpp-httplib)
  endif()
  if(NOT LANGSVR_HTTPLIB_FOUND)
    message(FATAL_ERROR
      "langsvr: dependency 'cpp-httplib' not found. Install the Debian package 'libcpp-httplib-dev' "
      "(apt-get install libcpp-httplib-dev pkg-config), or run scripts/setup.sh as root.")
  endif()
  add_library(langsvr_httplib INTERFACE)
  target_link_libraries(langsvr_httplib INTERFACE PkgConfig::LANGSVR_HTTPLIB)
endif()
if(LANGSVR_BUILD_TESTS)
  langsvr_require_package(doctest doctest-dev CONFIG)
endif()

# stb ships headers plus a compiled libstb.so in Debian, without a CMake config.
find_path(LANGSVR_STB_INCLUDE_DIR stb_image.h PATH_SUFFIXES stb)
find_library(LANGSVR_STB_LIBRARY stb)
if(NOT LANGSVR_STB_INCLUDE_DIR OR NOT LANGSVR_STB_LIBRARY)
  message(FATAL_ERROR
    "langsvr: dependency 'stb' not found. Install the Debian package 'libstb-dev' "
    "(apt-get install libstb-dev), or run scripts/setup.sh as root.")
endif()
add_library(langsvr_stb INTERFACE)
target_include_directories(langsvr_stb SYSTEM INTERFACE ${LANGSVR_STB_INCLUDE_DIR})
target_link_libraries(langsvr_stb INTERFACE ${LANGSVR_STB_LIBRARY})
