// SPDX-License-Identifier: Apache-2.0
/// @file morton.h
/// @brief Octree paths: the identity of a voxel as an MSB-first Morton code.
///
/// A voxel at level L (1..16) with integer coordinate ijk in [0, 2^L)^3 inside the scene cube has
/// a 48-bit path whose level-l child index (1-based) sits in bits [3(16-l), 3(16-l)+2]; bits
/// below its own level are zero. In each 3-bit child index bit 2 is x, bit 1 is y, bit 0 is z, and
/// the same bit order numbers a voxel's 8 corners. Sorting paths gives a depth-first traversal of
/// the implicit tree; XOR-ing every level's 3 bits with a ray's octant mask turns that traversal
/// into exact front-to-back order for the ray (see rasterizer.h).
#pragma once

#include <cstdint>

#include "langsvr/common.h"

namespace langsvr {

inline constexpr int kMaxLevel = 16;         ///< finest level: 65536^3 cells over the scene cube
inline constexpr int kCornerBits = 17;       ///< corner coordinates at level 16 span [0, 65536]

/// Spreads the low 16 bits of v so that bit i moves to bit 3i.
LANGSVR_HOST_DEVICE inline uint64_t spread_bits_by_3(uint32_t v) {
    uint64_t x = v & 0xffffu;
    x = (x | (x << 16)) & 0x0000ff0000ffull;
    x = (x | (x << 8)) & 0x00f00f00f00full;
    x = (x | (x << 4)) & 0x0c30c30c30c3ull;
    x = (x | (x << 2)) & 0x249249249249ull;
    return x;
}

/// Inverse of spread_bits_by_3.
LANGSVR_HOST_DEVICE inline uint32_t compact_bits_by_3(uint64_t x) {
    x &= 0x249249249249ull;
    x = (x | (x >> 2)) & 0x0c30c30c30c3ull;
    x = (x | (x >> 4)) & 0x00f00f00f00full;
    x = (x | (x >> 8)) & 0x0000ff0000ffull;
    x = (x | (x >> 16)) & 0xffffull;
    return uint32_t(x);
}

/// Path of the level-`level` voxel with integer coordinate (i, j, k).
LANGSVR_HOST_DEVICE inline uint64_t path_from_ijk(uint32_t i, uint32_t j, uint32_t k, int level) {
    const uint64_t interleaved = (spread_bits_by_3(i) << 2) | (spread_bits_by_3(j) << 1) | spread_bits_by_3(k);
    return interleaved << (3 * (kMaxLevel - level));
}

/// Integer coordinate of a level-`level` path.
LANGSVR_HOST_DEVICE inline void ijk_from_path(uint64_t path, int level, uint32_t& i, uint32_t& j, uint32_t& k) {
    const uint64_t interleaved = path >> (3 * (kMaxLevel - level));
    i = compact_bits_by_3(interleaved >> 2);
    j = compact_bits_by_3(interleaved >> 1);
    k = compact_bits_by_3(interleaved);
}

/// The 3-bit octant mask repeated in all 16 level slots (XOR with a path for ray order).
LANGSVR_HOST_DEVICE inline uint64_t repeat_octant(uint32_t octant) {
    uint64_t r = 0;
    for (int l = 0; l < kMaxLevel; ++l) r |= uint64_t(octant & 7u) << (3 * l);
    return r;
}

/// Packs a level-16 corner coordinate (each axis in [0, 65536]) into one sortable key.
LANGSVR_HOST_DEVICE inline uint64_t pack_corner_key(uint32_t x, uint32_t y, uint32_t z) {
    return (uint64_t(x) << (2 * kCornerBits)) | (uint64_t(y) << kCornerBits) | uint64_t(z);
}

LANGSVR_HOST_DEVICE inline void unpack_corner_key(uint64_t key, uint32_t& x, uint32_t& y, uint32_t& z) {
    const uint64_t mask = (uint64_t(1) << kCornerBits) - 1;
    x = uint32_t((key >> (2 * kCornerBits)) & mask);
    y = uint32_t((key >> kCornerBits) & mask);
    z = uint32_t(key & mask);
}

}  // namespace langsvr
