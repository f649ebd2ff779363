// SPDX-License-Identifier: Apache-2.0
// tinygltf as langsvr compiles it: src/io/tinygltf_impl.cpp holds its one implementation (so
// liblangsvr.so needs no libtinygltf at run time), and every file that uses it includes this
// header, so that all see the same class definitions. No image decoding or encoding: the meshes
// we write and read carry no textures.
#pragma once

#define TINYGLTF_NO_STB_IMAGE
#define TINYGLTF_NO_STB_IMAGE_WRITE
#define TINYGLTF_NO_EXTERNAL_IMAGE
#include <tiny_gltf.h>
