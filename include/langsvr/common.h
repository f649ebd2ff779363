// SPDX-License-Identifier: Apache-2.0
/// @file common.h
/// @brief Macros and the error type shared by every module of the C++ API.
#pragma once

#include <stdexcept>
#include <string>

// Functions marked LANGSVR_HOST_DEVICE compile for the host and, under nvcc, for the GPU too:
// the per-element math lives once and both backends call it.
#if defined(__CUDACC__)
#define LANGSVR_HOST_DEVICE __host__ __device__
#else
#define LANGSVR_HOST_DEVICE
#endif

namespace langsvr {

/// Error categories. The C ABI maps them one to one onto its status codes.
enum class Status : int {
    ok = 0,
    invalid_argument = 1,  ///< a caller passed a bad value
    io_error = 2,          ///< a file could not be opened, read or written
    format_error = 3,      ///< a file's contents are malformed
    unsupported = 4,       ///< valid input that this build cannot handle (camera model, backend)
    out_of_memory = 5,     ///< a budget or an allocation failed
    cancelled = 6,         ///< a progress callback asked to stop
    internal = 7,          ///< a bug: an invariant did not hold
    version_mismatch = 8,  ///< a file or struct of another major version
    not_found = 9,         ///< a named thing (section, camera, option) does not exist
};

/// The one exception type the C++ API throws. Messages name the file and the problem.
class Error : public std::runtime_error {
public:
    Error(Status status, const std::string& message) : std::runtime_error(message), m_status(status) {}
    Status status() const noexcept { return m_status; }

private:
    Status m_status;
};

}  // namespace langsvr
