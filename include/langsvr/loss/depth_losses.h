// SPDX-License-Identifier: Apache-2.0
/// @file depth_losses.h
/// @brief Depth-correlation loss against a monocular depth prior (scale and shift invariant).
#pragma once

#include <cstddef>

namespace langsvr::loss {

/// L_d = mean over valid pixels of (1 - zscore(D_r) * zscore(D_d)) = 1 - Pearson(D_r, D_d),
/// where zscore uses the mean and (population) standard deviation over the valid pixels. A pixel
/// is valid where valid == nullptr or valid[i] != 0. Returns 0 (and adds no gradient) when fewer
/// than two pixels are valid or either map is constant there. If dL_drendered is non-null,
/// ADDS weight * dL/dD_r into it. Accumulates in double.
template <class T>
double depth_correlation_loss(const T* rendered, const T* prior, const unsigned char* valid, size_t count,
                              T* dL_drendered, double weight = 1.0);

}  // namespace langsvr::loss
