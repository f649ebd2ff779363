// SPDX-License-Identifier: Apache-2.0
// `langsvr doctor`: what this machine and this build offer langsvr, and how to fix what is
// missing. Every line is a check; a problem line is followed by a "fix:" line.
#include <fmt/format.h>

#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "cli_args.h"
#include "commands.h"
#include "langsvr/render/rasterizer_cuda.h"
#include "langsvr/util/parallel.h"
#include "langsvr/util/system_info.h"

namespace langsvr::cli {

namespace {

std::string join(const std::vector<std::string>& words) {
    std::string s;
    for (const auto& w : words) s += (s.empty() ? "" : " ") + w;
    return s.empty() ? "none" : s;
}

/// Prints "  name  value" and, for a problem, "        fix: ..." under it.
struct Report {
    int problems = 0;
    void line(const std::string& name, const std::string& value) { fmt::print("  {:<9} {}\n", name, value); }
    void problem(const std::string& name, const std::string& value, const std::string& fix) {
        line(name, value);
        fmt::print("  {:<9} fix: {}\n", "", fix);
        ++problems;
    }
};

}  // namespace

int cmd_doctor(int argc, char** argv) {
    const Args args(argc, argv, 2, {.values = {"threads"}, .flags = {"require-gpu"}});
    if (args.help()) {
        fmt::print("usage: langsvr doctor [--require-gpu]\n"
                   "Reports the build, CPU, memory and GPU; with --require-gpu exits 1 when no GPU is usable.\n");
        return 0;
    }
    Report r;
    const BuildInfo build = build_info();
    fmt::print("langsvr doctor\n\nbuild\n");
    r.line("version", build.version);
    r.line("compiler", build.compiler);
    if (build.release)
        r.line("type", "optimized (NDEBUG)");
    else
        r.problem("type", "debug build: training and rendering are several times slower",
                  "configure with -DCMAKE_BUILD_TYPE=Release (scripts/build.sh does)");
    r.line("backends", build.with_cuda ? "CPU, CUDA" : "CPU only (built without CUDA)");
    r.line("simd", (build.simd.empty() ? std::string("x86-64 baseline (SSE2)") : join(build.simd)) + " (compiled for)");
    if (!build.sanitizers.empty()) r.line("sanitize", join(build.sanitizers) + " (instrumented: slow, for testing only)");

    fmt::print("\ncpu\n");
    const CpuInfo cpu = cpu_info();
    r.line("model", cpu.model.empty() ? "unknown" : cpu.model);
    r.line("cores", fmt::format("{} logical", cpu.logical_cores));
    const char* env_threads = std::getenv("LANGSVR_NUM_THREADS");
    r.line("threads", fmt::format("{} ({})", num_threads(),
                                  env_threads ? fmt::format("LANGSVR_NUM_THREADS={}", env_threads) : std::string("all cores")));
    r.line("simd", join(cpu.simd) + " (this CPU)");

    fmt::print("\nmemory\n");
    const MemoryInfo mem = memory_info();
    if (mem.total_bytes == 0) {
        r.line("total", "unknown (no /proc/meminfo)");
    } else {
        r.line("total", format_bytes(mem.total_bytes));
        const std::string available = format_bytes(mem.available_bytes) + " available";
        if (mem.available_bytes < (uint64_t(4) << 30))
            r.problem("free", available + ": real scenes (lego, fox) need several GiB to train",
                      "close other programs, or train at lower resolution (--downscale, --max-width) and fewer voxels (--max-voxels)");
        else
            r.line("free", available);
    }

    fmt::print("\ngpu\n");
    const std::string driver = nvidia_driver_version();
    if (!driver.empty()) r.line("driver", driver);
    std::string reason;
    const bool gpu = raster::cuda_device_available(&reason);
    if (gpu) {
        r.line("device", raster::cuda_device_description());
    } else if (!build.with_cuda && !driver.empty()) {
        r.problem("device", "an NVIDIA driver is loaded but this build has no CUDA backend",
                  "install the CUDA toolkit (nvcc) and rebuild: scripts/build.sh -DLANGSVR_WITH_CUDA=ON");
    } else if (!build.with_cuda) {
        r.line("device", "none: no NVIDIA driver, and this build has no CUDA backend (the CPU backend does everything)");
    } else {
        r.problem("device", "not usable: " + reason,
                  driver.empty() ? "install the NVIDIA driver (a GPU of compute capability 9.0 or newer runs the sm_90 kernels; others JIT the PTX)"
                                 : "check nvidia-smi; CUDA_VISIBLE_DEVICES may hide the GPU");
    }

    fmt::print("\n{}\n", r.problems == 0 ? "everything langsvr needs is in place"
                                         : fmt::format("{} problem{}, each with the fix under it", r.problems, r.problems == 1 ? "" : "s"));
    std::fflush(stdout);
    return args.flag("require-gpu") && !gpu ? 1 : 0;
}

}  // namespace langsvr::cli
