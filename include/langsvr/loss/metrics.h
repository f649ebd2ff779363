// SPDX-License-Identifier: Apache-2.0
/// @file metrics.h
/// @brief Image quality metrics for evaluation (no gradients).
///
/// Both images must have the same width, height and channel count (and data of that size);
/// otherwise langsvr::Error(Status::invalid_argument) is thrown, naming both shapes as WxHxC.
/// Float images are taken as [0,1] values (not clamped); 8-bit images are mapped to [0,1] by /255.
#pragma once

#include "langsvr/image.h"

namespace langsvr::loss {

/// Highest value psnr() returns (dB): identical images, or any mse <= 1e-10, give exactly this.
inline constexpr double psnr_cap = 100.0;

/// Peak signal-to-noise ratio for peak 1: 10 log10(1 / mse), capped at psnr_cap.
double psnr(const ImageF& a, const ImageF& b);
double psnr(const Image8& a, const Image8& b);

/// Mean SSIM, the same definition as loss::ssim_loss (11x11 Gaussian, sigma 1.5, valid positions
/// only, channel average), so ssim(a, b) == 1 - ssim_loss(a, b). Both sides must be >= 11 pixels.
double ssim(const ImageF& a, const ImageF& b);
double ssim(const Image8& a, const Image8& b);

}  // namespace langsvr::loss
