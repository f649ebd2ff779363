// SPDX-License-Identifier: Apache-2.0
/// @file test_scenes.h
/// @brief Small hand-built scenes shared by the unit tests.
#pragma once

#include <cstdint>
#include <vector>

#include "langsvr/scene.h"

namespace langsvr::test {

/// A 4^3 dense scene in the unit cube around the origin whose voxels are opaque where `solid`
/// says, with features encoding `vec` (through `codec`) there and `other` elsewhere; one
/// language level (2) and the lexicon text encoder. Empty voxels next to solid ones share their
/// corners, so they are partly opaque too: their features must say something else.
/// A PCA codec (512 -> 4) fitted on 100 noisy copies (noise sd 0.05) of the lexicon encoder's
/// vectors of "ball", "mug" and "wall", so that those words' directions are representable.
FeatureCodec ball_mug_wall_codec(uint64_t seed);

Scene block_language_scene(const FeatureCodec& codec, const std::vector<float>& vec, const std::vector<uint8_t>& solid,
                           const std::vector<float>& other);

}  // namespace langsvr::test
