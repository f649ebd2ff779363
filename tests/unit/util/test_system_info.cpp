// SPDX-License-Identifier: Apache-2.0
#include <doctest/doctest.h>

#include <filesystem>

#include "langsvr/langsvr_version.h"
#include "langsvr/util/system_info.h"

using namespace langsvr;

TEST_CASE("build_info names this build") {
    const BuildInfo b = build_info();
    CHECK(b.version == LANGSVR_VERSION_STRING);
    CHECK((b.compiler.rfind("GCC ", 0) == 0 || b.compiler.rfind("Clang ", 0) == 0));
#if defined(NDEBUG)
    CHECK(b.release);
#endif
}

TEST_CASE("cpu_info and memory_info read the machine") {
    const CpuInfo c = cpu_info();
    CHECK(c.logical_cores >= 1);
    const MemoryInfo m = memory_info();
    if (!std::filesystem::exists("/proc/meminfo")) {
        MESSAGE("no /proc/meminfo: memory sizes unknown");
        CHECK(m.total_bytes == 0);
        return;
    }
    CHECK(m.total_bytes > (uint64_t(64) << 20));
    CHECK(m.available_bytes > 0);
    CHECK(m.available_bytes <= m.total_bytes);
}

TEST_CASE("format_bytes picks the unit") {
    CHECK(format_bytes(0) == "0 B");
    CHECK(format_bytes(1023) == "1023 B");
    CHECK(format_bytes(1024) == "1 KiB");
    CHECK(format_bytes(uint64_t(5) << 20) == "5 MiB");
    CHECK(format_bytes((uint64_t(3) << 30) + (uint64_t(512) << 20)) == "3.5 GiB");
}
