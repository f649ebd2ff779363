// SPDX-License-Identifier: Apache-2.0
/// @file safetensors.h
/// @brief safetensors files: a validating reader (float tensors upcast to float) and a small writer.
///
/// Layout: an 8-byte little-endian header length N, N bytes of JSON (an object mapping each tensor
/// name to {"dtype", "shape", "data_offsets": [begin, end]}, plus an optional "__metadata__" object
/// of strings), then the data section, which the offsets index (relative to its start). Every check
/// the format allows is made before a byte of data is used; a malformed file gives
/// Error(format_error) naming the file and the problem, never a crash.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace langsvr {

/// One tensor's header entry.
struct SafetensorsTensorInfo {
    std::string name;
    std::string dtype;           ///< as stored: "F32", "F16", "BF16", "F64", "I64", "U8", ...
    std::vector<int64_t> shape;  ///< empty for a scalar
    uint64_t begin = 0;          ///< byte range [begin, end) within the data section
    uint64_t end = 0;

    uint64_t num_elements() const;
};

/// A safetensors file whose header has been read and validated. Tensor data is read on demand (a
/// full CLIP checkpoint holds a vision tower the text encoder never reads), or kept in memory for
/// from_bytes().
class SafetensorsFile {
public:
    /// Reads and validates the header of `path`. Error(io_error) if unreadable, Error(format_error)
    /// if malformed: truncated, header length beyond the file, bad JSON, unknown dtype, shape and
    /// byte size disagreeing, offsets out of range, overlapping or leaving holes.
    static SafetensorsFile open(const std::string& path);
    /// The same checks on a file held in memory; `source` names it in messages.
    static SafetensorsFile from_bytes(std::vector<uint8_t> bytes, const std::string& source);

    const std::string& source() const { return m_source; }
    /// The "__metadata__" strings (empty when the file has none).
    const std::map<std::string, std::string>& metadata() const { return m_metadata; }
    /// Every tensor, sorted by name.
    const std::vector<SafetensorsTensorInfo>& tensors() const { return m_tensors; }
    /// nullptr when there is no tensor of that name.
    const SafetensorsTensorInfo* find(const std::string& name) const;
    /// Error(not_found) naming the tensor and the file when absent.
    const SafetensorsTensorInfo& at(const std::string& name) const;

    /// The tensor's values as float: F32 as is, F16, BF16 and F64 converted (F64 rounded).
    /// Error(unsupported) for other dtypes, Error(io_error) if the file became unreadable.
    std::vector<float> read_floats(const std::string& name) const;
    /// The same into `out`, which must have room for exactly `count` = num_elements() floats
    /// (Error(invalid_argument) otherwise): a large tensor goes straight to its destination.
    void read_floats(const std::string& name, float* out, size_t count) const;
    /// The tensor's raw little-endian bytes.
    std::vector<uint8_t> read_bytes(const std::string& name) const;

private:
    std::string m_source;
    std::string m_path;             ///< set for open(): data is read from here
    std::vector<uint8_t> m_memory;  ///< set for from_bytes(): the whole file
    uint64_t m_data_start = 0;      ///< file offset of the data section
    std::map<std::string, std::string> m_metadata;
    std::vector<SafetensorsTensorInfo> m_tensors;
};

/// A tensor to write: float values stored as `dtype` ("F32", "F16" or "BF16"; round to nearest even).
struct SafetensorsWriteTensor {
    std::string name;
    std::vector<int64_t> shape;
    std::vector<float> values;  ///< product(shape) values, C order
    std::string dtype = "F32";
};

/// The bytes of a safetensors file holding `tensors` (in the given order) and `metadata`. The
/// header is padded with spaces to a multiple of 8 bytes so that the data section is aligned.
/// Error(invalid_argument) for duplicate or empty names, a bad dtype or a values/shape mismatch.
std::vector<uint8_t> encode_safetensors(const std::vector<SafetensorsWriteTensor>& tensors,
                                        const std::map<std::string, std::string>& metadata = {});
/// encode_safetensors written to `path` through a temporary file and a rename.
void write_safetensors(const std::string& path, const std::vector<SafetensorsWriteTensor>& tensors,
                       const std::map<std::string, std::string>& metadata = {});

/// IEEE half and bfloat16 conversions (exact upcasts; downcasts round to nearest even).
float half_to_float(uint16_t h);
uint16_t float_to_half(float f);
float bfloat16_to_float(uint16_t b);
uint16_t float_to_bfloat16(float f);

}  // namespace langsvr
