// SPDX-License-Identifier: Apache-2.0
// Error checks of the CUDA backend: every runtime call goes through LANGSVR_CUDA_CHECK, and every
// kernel launch through check_launch, which turn failures into langsvr::Error naming the call,
// the source line and cudaGetErrorString. Internal to src/cuda.
#pragma once

#include <cuda_runtime_api.h>

#include <cstdlib>
#include <string>

#include "langsvr/common.h"

namespace langsvr::raster::gpu_detail {

/// Status of a CUDA error: a missing or unusable device/driver is `unsupported`, allocation
/// failure `out_of_memory`, everything else `internal`.
inline Status status_of(cudaError_t e) {
    switch (e) {
    case cudaErrorMemoryAllocation:
        return Status::out_of_memory;
    case cudaErrorNoDevice:
    case cudaErrorInsufficientDriver:
    case cudaErrorInvalidDevice:
    case cudaErrorNoKernelImageForDevice:
    case cudaErrorInvalidDeviceFunction:
    case cudaErrorDevicesUnavailable:
    case cudaErrorSystemDriverMismatch:
    case cudaErrorCompatNotSupportedOnDevice:
    case cudaErrorUnsupportedPtxVersion:
        return Status::unsupported;
    default:
        return Status::internal;
    }
}

inline std::string cuda_error_text(cudaError_t e) {
    return std::string(cudaGetErrorName(e)) + ": " + cudaGetErrorString(e);
}

[[noreturn]] inline void throw_cuda_error(cudaError_t e, const char* what, const char* file, int line) {
    (void)cudaGetLastError();  // clear a non-sticky error so later calls start clean
    throw Error(status_of(e), std::string("CUDA backend: ") + what + " failed (" + file + ":" + std::to_string(line) +
                                  "): " + cuda_error_text(e));
}

inline void check_cuda(cudaError_t e, const char* what, const char* file, int line) {
    if (e != cudaSuccess) throw_cuda_error(e, what, file, line);
}

/// True when LANGSVR_CUDA_SYNC_CHECK is set (non-empty, not "0"): every launch is then followed
/// by a stream synchronization, so an execution error names the kernel that caused it.
inline bool sync_after_launch() {
    static const bool on = [] {
        const char* v = std::getenv("LANGSVR_CUDA_SYNC_CHECK");
        return v && *v && std::string(v) != "0";
    }();
    return on;
}

inline void check_launch_impl(const char* kernel, cudaStream_t stream, const char* file, int line) {
    cudaError_t e = cudaGetLastError();
    if (e != cudaSuccess) throw_cuda_error(e, (std::string("launch of ") + kernel).c_str(), file, line);
    if (sync_after_launch()) {
        e = cudaStreamSynchronize(stream);
        if (e != cudaSuccess) throw_cuda_error(e, (std::string("execution of ") + kernel).c_str(), file, line);
    }
}

}  // namespace langsvr::raster::gpu_detail

#define LANGSVR_CUDA_CHECK(call) ::langsvr::raster::gpu_detail::check_cuda((call), #call, __FILE__, __LINE__)
#define LANGSVR_CUDA_CHECK_LAUNCH(kernel, stream) \
    ::langsvr::raster::gpu_detail::check_launch_impl(kernel, stream, __FILE__, __LINE__)
