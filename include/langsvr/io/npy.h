// SPDX-License-Identifier: Apache-2.0
/// @file npy.h
/// @brief NumPy .npy arrays (format versions 1.0, 2.0 and 3.0, C order, little-endian).
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace langsvr {

/// A raw .npy array. `dtype` is the NumPy descr string, normalized to one of
/// "<f2" "<f4" "<f8" "|i1" "|u1" "<i2" "<u2" "<i4" "<u4" "<i8" "|b1".
struct NpyArray {
    std::vector<int64_t> shape;  ///< empty for a 0-d array (one element)
    std::string dtype;
    std::vector<uint8_t> bytes;  ///< num_elements() * item_size() bytes, C order, little-endian
    std::string source;          ///< file it came from, for messages

    size_t num_elements() const;
    size_t item_size() const;
};

/// Reads a .npy file. Error(io_error) if unreadable, Error(format_error) if malformed or
/// truncated, Error(unsupported) for Fortran order, big-endian or non-numeric dtypes.
NpyArray read_npy(const std::string& path);
/// Parses a .npy file held in memory (`size` bytes at `data`); `source` names it in messages and
/// becomes NpyArray::source. Errors as for read_npy; every size in the header is checked against
/// `size` before anything is allocated.
NpyArray parse_npy(const uint8_t* data, size_t size, const std::string& source);
/// Any numeric dtype converted to float (half and double included).
std::vector<float> npy_as_float(const NpyArray& array);
/// Integer or bool dtypes converted to int32; Error(format_error) if a value does not fit,
/// Error(unsupported) for float dtypes.
std::vector<int32_t> npy_as_int32(const NpyArray& array);

/// Writes a C-order array (dtype <f4 or <i4) through a temporary file and a rename.
void write_npy(const std::string& path, const std::vector<int64_t>& shape, const float* data);
void write_npy(const std::string& path, const std::vector<int64_t>& shape, const int32_t* data);
/// Writes any NpyArray whose dtype is one read_npy accepts.
void write_npy(const std::string& path, const NpyArray& array);

}  // namespace langsvr
