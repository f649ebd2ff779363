// SPDX-License-Identifier: Apache-2.0
/// @file training_kernels_cuda.h
/// @brief The training arithmetic on the GPU, over device pointers: the photometric losses (MSE,
/// L1, SSIM) with their gradients and the Adam step, with the semantics of loss/image_losses.h
/// and optim/adam.h. They are the building blocks of a GPU trainer that keeps the scene, its
/// gradients and the training images in device memory (CudaRasterizer's device views).
///
/// Every function runs on `stream` (a cudaStream_t, null for the default stream). The losses
/// ADD weight * dLoss/dpred into dL_dpred (if non-null), exactly as the CPU versions, and return
/// the unweighted loss, which synchronizes the stream. Including this header needs no CUDA
/// header; without CUDA every function throws Error(unsupported). docs/cuda.md lists the parity
/// tolerances.
#pragma once

#include <cstddef>
#include <cstdint>

#include "langsvr/optim/adam.h"

namespace langsvr::cuda {

/// loss::mse on device images (H x W x C, channels innermost); mask: H x W weights or null.
double mse(const float* pred, const float* target, int width, int height, int channels, float* dL_dpred, double weight,
           const float* mask, void* stream);
/// loss::l1 on device images.
double l1(const float* pred, const float* target, int width, int height, int channels, float* dL_dpred, double weight,
          const float* mask, void* stream);
/// loss::ssim_loss (1 - SSIM, 11x11 Gaussian window, valid positions) on device images, in
/// double precision like the CPU. Images must be at least 11 x 11.
double ssim_loss(const float* pred, const float* target, int width, int height, int channels, float* dL_dpred, double weight,
                 void* stream);

/// optim::adam_step on device memory: columns [col_begin, col_end) of a row-major [rows, stride]
/// array (a flat array is rows = n, stride = 1, columns [0, 1)), with device moments m and v of
/// rows x (col_end - col_begin) values, for step number `step` (1 for the first step: the caller
/// counts, as AdamState::step after its increment). Bit-equal to the CPU step (the same float
/// operations, no contraction).
void adam_step(float* params, const float* grads, size_t rows, size_t stride, size_t col_begin, size_t col_end, float* m, float* v,
               int64_t step, const optim::AdamSettings& settings, void* stream);

/// Supersampled training (render/area_resample.h, per pixel the same code as the CPU): the box
/// average of a W x H x C device image into w x h x C ...
void area_downsample(const float* src, int W, int H, int channels, float* dst, int w, int h, void* stream);
/// ... its adjoint, g_dst (w x h x C) into g_src (W x H x C, overwritten) ...
void area_downsample_adjoint(const float* g_dst, int w, int h, int channels, float* g_src, int W, int H, void* stream);
/// ... and the w x h image at W x H, each pixel taking the one that holds its centre.
void nearest_upsample(const float* src, int w, int h, int channels, float* dst, int W, int H, void* stream);

}  // namespace langsvr::cuda
