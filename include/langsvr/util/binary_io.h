// SPDX-License-Identifier: Apache-2.0
/// @file binary_io.h
/// @brief Binary buffers in host byte order (little-endian on every supported platform): an appending writer and a bounds-checked reader whose
/// every failure is an Error naming the file, never a crash or an out-of-range read.
#pragma once

#include <cstdint>
#include <cstring>
#include <string>
#include <type_traits>
#include <vector>

#include "langsvr/common.h"

namespace langsvr {

class BinaryWriter {
public:
    template <class T>
    void put(const T& value) {
        static_assert(std::is_trivially_copyable_v<T>);
        const auto* p = reinterpret_cast<const uint8_t*>(&value);
        m_bytes.insert(m_bytes.end(), p, p + sizeof(T));
    }
    template <class T>
    void put_vector(const std::vector<T>& v) {
        put<uint64_t>(v.size());
        const auto* p = reinterpret_cast<const uint8_t*>(v.data());
        m_bytes.insert(m_bytes.end(), p, p + v.size() * sizeof(T));
    }
    void put_string(const std::string& s) {
        put<uint64_t>(s.size());
        m_bytes.insert(m_bytes.end(), s.begin(), s.end());
    }
    const std::vector<uint8_t>& bytes() const { return m_bytes; }

private:
    std::vector<uint8_t> m_bytes;
};

class BinaryReader {
public:
    BinaryReader(const uint8_t* data, size_t size, std::string source) : m_data(data), m_size(size), m_source(std::move(source)) {}

    template <class T>
    T get(const char* what) {
        static_assert(std::is_trivially_copyable_v<T>);
        T value;
        std::memcpy(&value, take(sizeof(T), what), sizeof(T));
        return value;
    }
    /// Reads a length-prefixed vector; `max_elements` guards against absurd lengths.
    template <class T>
    std::vector<T> get_vector(const char* what, uint64_t max_elements = uint64_t(1) << 34) {
        const uint64_t n = get<uint64_t>(what);
        if (n > max_elements || n > (m_size - m_pos) / sizeof(T))
            throw Error(Status::format_error, m_source + ": " + what + ": length " + std::to_string(n) + " exceeds the file");
        std::vector<T> v(n);
        if (n) std::memcpy(v.data(), take(n * sizeof(T), what), n * sizeof(T));
        return v;
    }
    std::string get_string(const char* what) {
        const auto v = get_vector<char>(what, 1 << 20);
        return std::string(v.begin(), v.end());
    }
    size_t remaining() const { return m_size - m_pos; }
    const std::string& source() const { return m_source; }

private:
    const uint8_t* take(size_t n, const char* what) {
        if (n > m_size - m_pos)
            throw Error(Status::format_error, m_source + ": truncated while reading " + what);
        const uint8_t* p = m_data + m_pos;
        m_pos += n;
        return p;
    }
    const uint8_t* m_data;
    size_t m_size;
    size_t m_pos = 0;
    std::string m_source;
};

}  // namespace langsvr
