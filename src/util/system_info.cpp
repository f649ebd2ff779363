// SPDX-License-Identifier: Apache-2.0
#include "langsvr/util/system_info.h"

#include <fmt/format.h>

#include <algorithm>
#include <fstream>
#include <iterator>
#include <sstream>
#include <thread>

#include "langsvr/langsvr_version.h"

namespace langsvr {

namespace {

/// The first line of a small text file, "" when it cannot be read.
std::string first_line(const char* path) {
    std::ifstream in(path);
    std::string line;
    std::getline(in, line);
    return line;
}

/// "MemAvailable:   123456 kB" -> bytes; 0 when the key is absent.
uint64_t meminfo_bytes(const std::string& text, const std::string& key) {
    const size_t at = text.find(key + ":");
    if (at == std::string::npos) return 0;
    std::istringstream in(text.substr(at + key.size() + 1));
    uint64_t kib = 0;
    in >> kib;
    return kib * 1024;
}

/// A cgroup's memory limit minus its usage (v2, then v1); 0 when unlimited or unknown.
uint64_t cgroup_headroom() {
    for (const auto& [limit_path, usage_path] :
         {std::pair{"/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"},
          std::pair{"/sys/fs/cgroup/memory/memory.limit_in_bytes", "/sys/fs/cgroup/memory/memory.usage_in_bytes"}}) {
        const std::string limit = first_line(limit_path);
        if (limit.empty() || limit == "max") continue;
        try {
            const uint64_t l = std::stoull(limit), u = std::stoull(first_line(usage_path));
            if (l >= (uint64_t(1) << 60)) continue;  // v1 reports "unlimited" as a huge number
            return l > u ? l - u : 1;
        } catch (...) {
            continue;
        }
    }
    return 0;
}

}  // namespace

BuildInfo build_info() {
    BuildInfo b;
    b.version = LANGSVR_VERSION_STRING;
#if defined(__clang__)
    b.compiler = fmt::format("Clang {}.{}.{}", __clang_major__, __clang_minor__, __clang_patchlevel__);
#elif defined(__GNUC__)
    b.compiler = fmt::format("GCC {}.{}.{}", __GNUC__, __GNUC_MINOR__, __GNUC_PATCHLEVEL__);
#elif defined(_MSC_VER)
    b.compiler = fmt::format("MSVC {}", _MSC_VER);
#endif
#if defined(NDEBUG)
    b.release = true;
#endif
#if defined(LANGSVR_HAS_CUDA)
    b.with_cuda = true;
#endif
#if defined(__SANITIZE_ADDRESS__)
    b.sanitizers.push_back("address");
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
    b.sanitizers.push_back("address");
#endif
#endif
#if defined(__SANITIZE_THREAD__)
    b.sanitizers.push_back("thread");
#elif defined(__has_feature)
#if __has_feature(thread_sanitizer)
    b.sanitizers.push_back("thread");
#endif
#endif
#if defined(__AVX512F__)
    b.simd.push_back("avx512f");
#endif
#if defined(__AVX2__)
    b.simd.push_back("avx2");
#endif
#if defined(__FMA__)
    b.simd.push_back("fma");
#endif
#if defined(__AVX__)
    b.simd.push_back("avx");
#endif
#if defined(__SSE4_2__)
    b.simd.push_back("sse4_2");
#endif
    return b;
}

CpuInfo cpu_info() {
    CpuInfo c;
    c.logical_cores = int(std::thread::hardware_concurrency());
    std::ifstream in("/proc/cpuinfo");
    std::string line;
    bool have_model = false, have_flags = false;
    while ((!have_model || !have_flags) && std::getline(in, line)) {
        const size_t colon = line.find(':');
        if (colon == std::string::npos) continue;
        std::string key = line.substr(0, colon);
        key.erase(key.find_last_not_of(" \t") + 1);
        const std::string value = colon + 2 <= line.size() ? line.substr(colon + 2) : "";
        if (key == "model name" && !have_model) {
            c.model = value;
            have_model = true;
        } else if (key == "flags" && !have_flags) {
            std::istringstream words(value);
            std::vector<std::string> flags{std::istream_iterator<std::string>(words), {}};
            for (const char* want : {"avx512f", "avx2", "fma", "avx", "sse4_2"})
                if (std::find(flags.begin(), flags.end(), want) != flags.end()) c.simd.push_back(want);
            have_flags = true;
        }
    }
    return c;
}

MemoryInfo memory_info() {
    MemoryInfo m;
    std::ifstream in("/proc/meminfo");
    const std::string text{std::istreambuf_iterator<char>(in), {}};
    m.total_bytes = meminfo_bytes(text, "MemTotal");
    m.available_bytes = meminfo_bytes(text, "MemAvailable");
    if (const uint64_t headroom = cgroup_headroom(); headroom && (!m.available_bytes || headroom < m.available_bytes))
        m.available_bytes = headroom;
    return m;
}

std::string nvidia_driver_version() { return first_line("/proc/driver/nvidia/version"); }

std::string format_bytes(uint64_t bytes) {
    const double b = double(bytes);
    if (b >= 1024.0 * 1024 * 1024) return fmt::format("{:.1f} GiB", b / (1024.0 * 1024 * 1024));
    if (b >= 1024.0 * 1024) return fmt::format("{:.0f} MiB", b / (1024.0 * 1024));
    if (b >= 1024.0) return fmt::format("{:.0f} KiB", b / 1024.0);
    return fmt::format("{} B", bytes);
}

}  // namespace langsvr
