// SPDX-License-Identifier: Apache-2.0
/// @file system_info.h
/// @brief What the machine offers langsvr: CPU, memory, GPU and how this build was made. Read by
/// `langsvr doctor` and by the memory budgets (train/trainer.h, io/loading.h). Linux first: on
/// other systems the fields that need /proc stay empty or 0.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace langsvr {

/// How langsvr itself was built.
struct BuildInfo {
    std::string version;      ///< "0.1.0"
    std::string compiler;     ///< "GCC 12.2.0", "Clang 14.0.6"
    bool release = false;     ///< NDEBUG was defined (Release / RelWithDebInfo)
    bool with_cuda = false;   ///< the CUDA backend is compiled in
    std::vector<std::string> sanitizers;  ///< "address", "undefined", "thread" when instrumented
    std::vector<std::string> simd;        ///< instruction sets the compiler was allowed to use (avx2, fma, ...)
};

struct CpuInfo {
    std::string model;          ///< /proc/cpuinfo "model name", or "" when unknown
    int logical_cores = 0;      ///< std::thread::hardware_concurrency()
    std::vector<std::string> simd;  ///< of {sse4_2, avx, avx2, fma, avx512f} those the CPU has
};

struct MemoryInfo {
    uint64_t total_bytes = 0;      ///< physical memory (MemTotal), 0 when unknown
    uint64_t available_bytes = 0;  ///< what new allocations can use now (MemAvailable; cgroup limit if lower)
};

BuildInfo build_info();
CpuInfo cpu_info();
MemoryInfo memory_info();

/// The NVIDIA kernel driver's version line (/proc/driver/nvidia/version), "" when none is loaded.
std::string nvidia_driver_version();

/// "12.5 GiB", "640 MiB", "12 KiB": bytes for messages.
std::string format_bytes(uint64_t bytes);

}  // namespace langsvr
