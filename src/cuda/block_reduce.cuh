// SPDX-License-Identifier: Apache-2.0
// Block-wide sums for the CUDA kernels: a warp shuffle tree, then one atomic per block.
// Internal to src/cuda.
#pragma once

namespace langsvr::gpu_reduce {

/// Adds the sum of `v` over the calling block into *total (one atomicAdd per block). Every
/// thread of the block must call it; blockDim.x must be a multiple of 32 and at most kMaxThreads.
template <int kMaxThreads>
__device__ void block_sum_into(double v, double* total) {
    static_assert(kMaxThreads % 32 == 0 && kMaxThreads <= 1024, "whole warps, at most 1024 threads");
    __shared__ double partial[kMaxThreads / 32];
    for (int o = 16; o > 0; o /= 2) v += __shfl_down_sync(0xffffffffu, v, o);
    if (threadIdx.x % 32 == 0) partial[threadIdx.x / 32] = v;
    __syncthreads();
    if (threadIdx.x < 32) {
        v = threadIdx.x < blockDim.x / 32 ? partial[threadIdx.x] : 0.0;
        for (int o = 16; o > 0; o /= 2) v += __shfl_down_sync(0xffffffffu, v, o);
        if (threadIdx.x == 0) atomicAdd(total, v);
    }
}

}  // namespace langsvr::gpu_reduce
