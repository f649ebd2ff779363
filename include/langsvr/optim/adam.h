// SPDX-License-Identifier: Apache-2.0
/// @file adam.h
/// @brief Adam with bias correction, one state per parameter group.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace langsvr::optim {

struct AdamSettings {
    double lr = 1e-3;
    double beta1 = 0.1;   ///< SVRaster's low first-moment decay
    double beta2 = 0.99;
    double eps = 1e-15;
};

/// Moments and step count of one parameter group.
struct AdamState {
    std::vector<float> m, v;
    int64_t step = 0;
    void reset(size_t size) {
        m.assign(size, 0.0f);
        v.assign(size, 0.0f);
        step = 0;
    }
};

/// One Adam step on a block of columns [col_begin, col_end) of a row-major [rows, stride] array
/// (the whole array is rows = n, stride = 1, columns [0, 1)). `state` covers the same block and
/// is (re)sized if it does not match. The update uses bias-corrected moments:
///   m = b1 m + (1-b1) g;  v = b2 v + (1-b2) g^2;  p -= lr * (m / (1-b1^t)) / (sqrt(v / (1-b2^t)) + eps).
void adam_step(float* params, const float* grads, size_t rows, size_t stride, size_t col_begin, size_t col_end,
               AdamState& state, const AdamSettings& settings);

/// The common case: a whole flat array.
inline void adam_step(std::vector<float>& params, const std::vector<float>& grads, AdamState& state, const AdamSettings& s) {
    adam_step(params.data(), grads.data(), params.size(), 1, 0, 1, state, s);
}

}  // namespace langsvr::optim
