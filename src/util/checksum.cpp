// SPDX-License-Identifier: Apache-2.0
// Table-driven CRC-32, slicing by 8: eight 256-entry tables let the loop consume 8 bytes per step
// (a scene file runs to gigabytes, and every section is checked on load).
#include "langsvr/util/checksum.h"

#include <array>
#include <bit>
#include <cstring>

namespace langsvr {

namespace {

constexpr uint32_t kPolynomial = 0xEDB88320u;  // 0x04C11DB7 bit-reversed

using Tables = std::array<std::array<uint32_t, 256>, 8>;

constexpr Tables make_tables() {
    Tables t{};
    for (uint32_t i = 0; i < 256; ++i) {
        uint32_t c = i;
        for (int k = 0; k < 8; ++k) c = (c & 1u) ? (c >> 1) ^ kPolynomial : c >> 1;
        t[0][i] = c;
    }
    // t[k][i]: the CRC contribution of byte i followed by k zero bytes.
    for (int k = 1; k < 8; ++k)
        for (uint32_t i = 0; i < 256; ++i) t[k][i] = (t[k - 1][i] >> 8) ^ t[0][t[k - 1][i] & 0xffu];
    return t;
}

constexpr Tables kTables = make_tables();

}  // namespace

uint32_t crc32_update(uint32_t crc, const void* data, size_t size) {
    const auto* p = static_cast<const uint8_t*>(data);
    uint32_t c = ~crc;
    if constexpr (std::endian::native == std::endian::little) {
        while (size >= 8) {
            uint64_t word;
            std::memcpy(&word, p, 8);  // memcpy: no alignment requirement on the input
            word ^= c;
            c = kTables[7][word & 0xff] ^ kTables[6][(word >> 8) & 0xff] ^ kTables[5][(word >> 16) & 0xff] ^
                kTables[4][(word >> 24) & 0xff] ^ kTables[3][(word >> 32) & 0xff] ^ kTables[2][(word >> 40) & 0xff] ^
                kTables[1][(word >> 48) & 0xff] ^ kTables[0][word >> 56];
            p += 8;
            size -= 8;
        }
    }
    while (size--) c = (c >> 8) ^ kTables[0][(c ^ *p++) & 0xffu];
    return ~c;
}

uint32_t crc32(const void* data, size_t size) { return crc32_update(0, data, size); }

}  // namespace langsvr
