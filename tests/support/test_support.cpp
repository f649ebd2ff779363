// SPDX-License-Identifier: Apache-2.0
#include "test_support.h"

#include <atomic>
#include <cstdlib>
#include <fstream>
#include <random>

namespace langsvr::test {

TempDir::TempDir() {
    static std::atomic<int> counter{0};
    std::random_device rd;
    m_path = std::filesystem::temp_directory_path() /
             ("langsvr-test-" + std::to_string(rd()) + "-" + std::to_string(counter++));
    std::filesystem::create_directories(m_path);
}

TempDir::~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(m_path, ec);
}

std::filesystem::path shared_dir() {
    if (const char* env = std::getenv("LANGSVR_SHARED_DIR")) return env;
    std::filesystem::path p = LANGSVR_SHARED_DIR;
    std::error_code ec;
    return std::filesystem::exists(p / "README.md", ec) ? p : std::filesystem::path{};
}

void write_file(const std::string& path, const std::string& text) {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out << text;
}

}  // namespace langsvr::test
