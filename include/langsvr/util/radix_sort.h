// SPDX-License-Identifier: Apache-2.0
/// @file radix_sort.h
/// @brief A stable LSD radix sort of 64-bit keys with a value carried along: the grid's corner
/// deduplication sorts 8 keys per voxel at every structure change, where std::sort of 20 M keys
/// took most of a second.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <utility>
#include <vector>

#include "langsvr/common.h"

namespace langsvr {

/// Sorts `keys` ascending and permutes `values` (same length) with them; equal keys keep their
/// order (stable). Only the bits up to and including the highest set bit of any key are sorted
/// on, 11 bits a pass, so 51-bit keys take 5 passes over the data. Single-threaded and
/// deterministic. Extra memory: one more copy of the keys and of the values.
template <class Value>
void radix_sort_pairs(std::vector<uint64_t>& keys, std::vector<Value>& values) {
    if (keys.size() != values.size()) throw Error(Status::internal, "radix_sort_pairs: keys and values differ in length");
    const size_t n = keys.size();
    if (n < 2) return;
    uint64_t max_key = 0;
    for (uint64_t k : keys) max_key |= k;
    int bits = 0;
    while (bits < 64 && (max_key >> bits) != 0) ++bits;
    constexpr int kDigitBits = 11;
    constexpr size_t kBuckets = size_t(1) << kDigitBits;
    std::vector<uint64_t> key_tmp(n);
    std::vector<Value> value_tmp(n);
    for (int shift = 0; shift < bits; shift += kDigitBits) {
        std::array<size_t, kBuckets> start{};
        for (uint64_t k : keys) ++start[(k >> shift) & (kBuckets - 1)];
        size_t sum = 0;
        for (size_t& s : start) sum += std::exchange(s, sum);  // counts -> exclusive offsets
        for (size_t i = 0; i < n; ++i) {
            const size_t dst = start[(keys[i] >> shift) & (kBuckets - 1)]++;
            key_tmp[dst] = keys[i];
            value_tmp[dst] = std::move(values[i]);
        }
        keys.swap(key_tmp);
        values.swap(value_tmp);
    }
}

}  // namespace langsvr
