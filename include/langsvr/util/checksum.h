// SPDX-License-Identifier: Apache-2.0
/// @file checksum.h
/// @brief CRC-32 (IEEE 802.3, the zlib/PNG/gzip one): reflected polynomial 0xEDB88320, initial
/// value and final XOR 0xFFFFFFFF. crc32("123456789") == 0xCBF43926.
///
/// The incremental form follows zlib's convention: the running value is the finished CRC of the
/// bytes so far, starting from 0, so crc32_update(crc32(a), b) == crc32(a + b).
#pragma once

#include <cstddef>
#include <cstdint>

namespace langsvr {

/// CRC-32 of `size` bytes.
uint32_t crc32(const void* data, size_t size);

/// Extends `crc` (the CRC-32 of the preceding bytes, 0 for none) with `size` more bytes.
uint32_t crc32_update(uint32_t crc, const void* data, size_t size);

/// Accumulates a CRC-32 over several buffers.
class Crc32 {
public:
    void update(const void* data, size_t size) { m_value = crc32_update(m_value, data, size); }
    uint32_t value() const { return m_value; }

private:
    uint32_t m_value = 0;
};

}  // namespace langsvr
