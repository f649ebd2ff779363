// SPDX-License-Identifier: Apache-2.0
// The library's one copy of tinygltf's implementation (see tinygltf_config.h). It is built with
// the core's hidden visibility, and the shared library's version script exports langsvr_* only,
// so none of its symbols leaves liblangsvr.so.
#define TINYGLTF_IMPLEMENTATION
#include "io/tinygltf_config.h"
