// SPDX-License-Identifier: Apache-2.0
/// @file image_losses.h
/// @brief Photometric losses on interleaved images with analytic gradients.
///
/// Every image is H x W x C, row-major, channels innermost (as ImageT in image.h), passed as a
/// raw pointer so renders, GPU staging buffers and ImageF data all work. T is float or double
/// (explicitly instantiated); sums are accumulated in double whatever T is.
///
/// Gradient contract: each function returns the (unweighted) loss value and, when dL_dpred is
/// non-null, ADDS weight * dLoss/dpred into it (same layout as pred). Several losses can thus
/// accumulate into one zero-initialised buffer. The target is treated as a constant. dL_dpred
/// must not overlap pred, target or mask. The returned value does not include the weight.
///
/// Results do not depend on the thread count: rows are split across threads, each row writes its
/// own outputs and per-row partial sums are added in row order.
///
/// Invalid arguments (null pred/target, non-positive sizes, too small for SSIM) throw
/// langsvr::Error(Status::invalid_argument).
#pragma once

#include "langsvr/common.h"

namespace langsvr::loss {

/// Mean squared error: mean over all H*W*C values of (p - t)^2.
/// With a mask (H*W per-pixel weights m >= 0, shared by all channels) it is the weighted mean
/// sum(m (p - t)^2) / (C sum(m)); an all-zero mask gives 0 and no gradient.
template <class T>
double mse(const T* pred, const T* target, int width, int height, int channels, T* dL_dpred,
           double weight = 1.0, const T* mask = nullptr);

/// Mean absolute error: mean of |p - t|, with the subgradient 0 where p == t.
/// The mask, if given, weights pixels as in mse().
template <class T>
double l1(const T* pred, const T* target, int width, int height, int channels, T* dL_dpred,
          double weight = 1.0, const T* mask = nullptr);

/// 1 - SSIM. SSIM uses an 11x11 Gaussian window (sigma 1.5, normalised to sum 1), C1 = 0.01^2,
/// C2 = 0.03^2 (data range 1), and is computed per channel and averaged over the "valid"
/// positions only: the (W-10) x (H-10) window placements that lie wholly inside the image (no
/// padding), times C channels, all weighted equally. Both sides must therefore be >= 11 pixels.
/// The gradient w.r.t. pred is exact (target constant). Cost is separable: O(H W C * 22) per
/// filtered quantity.
template <class T>
double ssim_loss(const T* pred, const T* target, int width, int height, int channels, T* dL_dpred,
                 double weight = 1.0);

}  // namespace langsvr::loss
