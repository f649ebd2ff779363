// SPDX-License-Identifier: Apache-2.0
/// @file test_support.h
/// @brief Helpers shared by the unit tests: temporary folders, shared/ data, error checks.
#pragma once

#include <doctest/doctest.h>

#include <filesystem>
#include <string>

#include "langsvr/common.h"

namespace langsvr::test {

/// A fresh, empty folder under the system temp dir, removed when the object dies.
class TempDir {
public:
    TempDir();
    ~TempDir();
    TempDir(const TempDir&) = delete;
    TempDir& operator=(const TempDir&) = delete;
    const std::filesystem::path& path() const { return m_path; }
    std::string file(const std::string& name) const { return (m_path / name).string(); }

private:
    std::filesystem::path m_path;
};

/// ../shared (or $LANGSVR_SHARED_DIR); empty if absent so tests can skip with a message.
std::filesystem::path shared_dir();
/// Writes `text` into `path` (binary, truncating).
void write_file(const std::string& path, const std::string& text);

}  // namespace langsvr::test

/// Checks that `expr` throws langsvr::Error whose message contains `fragment`.
#define LANGSVR_CHECK_ERROR_CONTAINS(expr, fragment)                                          \
    do {                                                                                      \
        bool langsvr_threw_ = false;                                                          \
        try {                                                                                 \
            (void)(expr);                                                                     \
        } catch (const langsvr::Error& e) {                                                   \
            langsvr_threw_ = true;                                                            \
            INFO("message: " << e.what());                                                    \
            CHECK(std::string(e.what()).find(fragment) != std::string::npos);                 \
        }                                                                                     \
        CHECK_MESSAGE(langsvr_threw_, "expected langsvr::Error from " #expr);                 \
    } while (0)

/// Checks that `expr` throws langsvr::Error with status `expected` (a langsvr::Status).
#define LANGSVR_CHECK_ERROR_STATUS(expr, expected)                                            \
    do {                                                                                      \
        bool langsvr_threw_ = false;                                                          \
        try {                                                                                 \
            (void)(expr);                                                                     \
        } catch (const langsvr::Error& e) {                                                   \
            langsvr_threw_ = true;                                                            \
            INFO("message: " << e.what());                                                    \
            CHECK(int(e.status()) == int(expected));                                          \
        }                                                                                     \
        CHECK_MESSAGE(langsvr_threw_, "expected langsvr::Error from " #expr);                 \
    } while (0)
