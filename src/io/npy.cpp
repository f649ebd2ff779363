// SPDX-License-Identifier: Apache-2.0
// NumPy .npy reader/writer, written from the format description in NumPy's NEP 1
// ("A simple file format for NumPy arrays").
#include "langsvr/io/npy.h"

#include <fmt/format.h>

#include <cmath>
#include <cstring>
#include <limits>

#include "langsvr/common.h"
#include "langsvr/util/files.h"

namespace langsvr {

namespace {

constexpr char kMagic[] = "\x93NUMPY";
constexpr size_t kMagicLen = 6;

struct DtypeInfo {
    const char* name;
    size_t size;
    char kind;  // 'f' float, 'i' signed, 'u' unsigned, 'b' bool
};

constexpr DtypeInfo kDtypes[] = {
    {"<f2", 2, 'f'}, {"<f4", 4, 'f'}, {"<f8", 8, 'f'}, {"|i1", 1, 'i'}, {"|u1", 1, 'u'}, {"<i2", 2, 'i'},
    {"<u2", 2, 'u'}, {"<i4", 4, 'i'}, {"<u4", 4, 'u'}, {"<i8", 8, 'i'}, {"|b1", 1, 'b'},
};

const DtypeInfo* find_dtype(const std::string& name) {
    for (const auto& d : kDtypes)
        if (name == d.name) return &d;
    return nullptr;
}

// Maps equivalent spellings ("=f4", "<u1", "u1", "?") onto the canonical names above.
std::string normalize_dtype(std::string d) {
    if (d == "?" || d == "b1" || d == "<b1" || d == "=b1") return "|b1";
    if (d.size() == 2) d = "<" + d;
    if (d.size() == 3 && d[0] == '=') d[0] = '<';  // every supported host is little-endian
    if (d.size() == 3 && (d[2] == '1') && (d[0] == '<' || d[0] == '>')) d[0] = '|';
    return d;
}

const DtypeInfo& dtype_info(const NpyArray& a) {
    const DtypeInfo* d = find_dtype(a.dtype);
    if (!d) throw Error(Status::unsupported, fmt::format("{}: unsupported npy dtype '{}'", a.source, a.dtype));
    return *d;
}

// ---- a tiny parser for the header's Python dict literal ----

struct PyValue {
    enum Kind { string, boolean, integer, tuple, none, other } kind = other;
    std::string str;
    bool b = false;
    int64_t i = 0;
    std::vector<PyValue> items;
};

class HeaderParser {
public:
    HeaderParser(const std::string& text, const std::string& path) : m_s(text), m_path(path) {}

    std::vector<std::pair<std::string, PyValue>> parse_dict() {
        std::vector<std::pair<std::string, PyValue>> out;
        expect('{');
        for (;;) {
            skip_ws();
            if (peek() == '}') {
                ++m_pos;
                break;
            }
            PyValue key = parse_value(0);
            if (key.kind != PyValue::string) fail("dictionary key is not a string");
            expect(':');
            out.emplace_back(key.str, parse_value(0));
            skip_ws();
            if (peek() == ',') {
                ++m_pos;
            } else if (peek() == '}') {
                ++m_pos;
                break;
            } else {
                fail("expected ',' or '}'");
            }
        }
        return out;
    }

private:
    [[noreturn]] void fail(const std::string& what) const {
        throw Error(Status::format_error, fmt::format("{}: malformed npy header at offset {}: {}", m_path, m_pos, what));
    }
    void skip_ws() {
        while (m_pos < m_s.size() && (m_s[m_pos] == ' ' || m_s[m_pos] == '\t' || m_s[m_pos] == '\n' || m_s[m_pos] == '\r'))
            ++m_pos;
    }
    char peek() const { return m_pos < m_s.size() ? m_s[m_pos] : '\0'; }
    void expect(char c) {
        skip_ws();
        if (peek() != c) fail(fmt::format("expected '{}'", c));
        ++m_pos;
    }

    PyValue parse_value(int depth) {
        if (depth > 8) fail("nesting too deep");
        skip_ws();
        PyValue v;
        const char c = peek();
        if (c == '\'' || c == '"') {
            ++m_pos;
            const size_t end = m_s.find(c, m_pos);
            if (end == std::string::npos) fail("unterminated string");
            v.kind = PyValue::string;
            v.str = m_s.substr(m_pos, end - m_pos);
            m_pos = end + 1;
        } else if (c == '(' || c == '[') {
            const char close = c == '(' ? ')' : ']';
            ++m_pos;
            v.kind = c == '(' ? PyValue::tuple : PyValue::other;
            for (;;) {
                skip_ws();
                if (peek() == close) {
                    ++m_pos;
                    break;
                }
                v.items.push_back(parse_value(depth + 1));
                skip_ws();
                if (peek() == ',') {
                    ++m_pos;
                } else if (peek() == close) {
                    ++m_pos;
                    break;
                } else {
                    fail(fmt::format("expected ',' or '{}'", close));
                }
            }
        } else if (c >= '0' && c <= '9') {
            v.kind = PyValue::integer;
            while (m_pos < m_s.size() && m_s[m_pos] >= '0' && m_s[m_pos] <= '9') {
                if (v.i > (std::numeric_limits<int64_t>::max() - 9) / 10) fail("integer too large");
                v.i = v.i * 10 + (m_s[m_pos++] - '0');
            }
            if (peek() == 'L') ++m_pos;  // Python 2 long suffix
        } else if (m_s.compare(m_pos, 4, "True") == 0) {
            v.kind = PyValue::boolean;
            v.b = true;
            m_pos += 4;
        } else if (m_s.compare(m_pos, 5, "False") == 0) {
            v.kind = PyValue::boolean;
            m_pos += 5;
        } else if (m_s.compare(m_pos, 4, "None") == 0) {
            v.kind = PyValue::none;
            m_pos += 4;
        } else {
            fail("unexpected character");
        }
        return v;
    }

    const std::string& m_s;
    const std::string& m_path;
    size_t m_pos = 0;
};

uint32_t read_le(const uint8_t* p, int n) {
    uint32_t v = 0;
    for (int i = n - 1; i >= 0; --i) v = (v << 8) | p[i];
    return v;
}

float half_to_float(uint16_t h) {
    const uint32_t sign = uint32_t(h >> 15) << 31;
    const uint32_t exp = (h >> 10) & 0x1F, mant = h & 0x3FF;
    uint32_t bits;
    if (exp == 0) {
        if (mant == 0) {
            bits = sign;
        } else {  // subnormal half: value = mant * 2^-24, exact in float
            const float f = float(mant) * (1.0f / 16777216.0f);
            return sign ? -f : f;
        }
    } else if (exp == 31) {
        bits = sign | 0x7F800000u | (mant << 13);
    } else {
        bits = sign | ((exp + 112) << 23) | (mant << 13);
    }
    float f;
    std::memcpy(&f, &bits, 4);
    return f;
}

template <class T>
T load(const uint8_t* p) {
    T v;
    std::memcpy(&v, p, sizeof(T));
    return v;
}

template <class T, class Fn>
void convert_all(const uint8_t* p, size_t n, Fn&& fn) {
    for (size_t i = 0; i < n; ++i) fn(double(load<T>(p + i * sizeof(T))));
}

// Calls fn(value) per element, converted through double (exact for every dtype but large <i8).
// The dtype switch sits outside the loop: feature arrays hold millions of values.
template <class Fn>
void for_each_value(const NpyArray& a, const DtypeInfo& d, Fn&& fn) {
    const size_t n = a.num_elements();
    if (a.bytes.size() < n * d.size)
        throw Error(Status::format_error, fmt::format("{}: npy data has {} bytes, expected {}", a.source, a.bytes.size(), n * d.size));
    const uint8_t* p = a.bytes.data();
    const std::string name = d.name;
    if (name == "<f2") {
        for (size_t i = 0; i < n; ++i) fn(double(half_to_float(load<uint16_t>(p + 2 * i))));
    } else if (name == "<f4") convert_all<float>(p, n, fn);
    else if (name == "<f8") convert_all<double>(p, n, fn);
    else if (name == "|i1") convert_all<int8_t>(p, n, fn);
    else if (name == "|u1" || name == "|b1") convert_all<uint8_t>(p, n, fn);
    else if (name == "<i2") convert_all<int16_t>(p, n, fn);
    else if (name == "<u2") convert_all<uint16_t>(p, n, fn);
    else if (name == "<i4") convert_all<int32_t>(p, n, fn);
    else if (name == "<u4") convert_all<uint32_t>(p, n, fn);
    else if (name == "<i8") convert_all<int64_t>(p, n, fn);
}

}  // namespace

size_t NpyArray::num_elements() const {
    size_t n = 1;
    for (int64_t s : shape) n *= size_t(s < 0 ? 0 : s);
    return n;
}

size_t NpyArray::item_size() const {
    const DtypeInfo* d = find_dtype(dtype);
    return d ? d->size : 0;
}

NpyArray read_npy(const std::string& path) {
    const std::vector<uint8_t> bytes = read_file_bytes(path);
    return parse_npy(bytes.data(), bytes.size(), path);
}

NpyArray parse_npy(const uint8_t* data, size_t size, const std::string& source) {
    NpyArray a;
    a.source = source;
    if (size == 0) throw Error(Status::format_error, fmt::format("{}: empty file, not a .npy array", source));
    if (size < kMagicLen + 2 || std::memcmp(data, kMagic, kMagicLen) != 0)
        throw Error(Status::format_error, fmt::format("{}: not a .npy file (bad magic)", source));
    const int major = data[6], minor = data[7];
    size_t len_bytes = 0;
    if (major == 1) len_bytes = 2;
    else if (major == 2 || major == 3) len_bytes = 4;
    else throw Error(Status::unsupported, fmt::format("{}: unsupported npy format version {}.{}", source, major, minor));
    const size_t pre = kMagicLen + 2 + len_bytes;
    if (size < pre) throw Error(Status::format_error, fmt::format("{}: truncated npy header", source));
    const size_t header_len = read_le(data + kMagicLen + 2, int(len_bytes));
    if (header_len > size - pre)
        throw Error(Status::format_error,
                    fmt::format("{}: npy header claims {} bytes but the file has only {} after the preamble", source,
                                header_len, size - pre));
    const std::string header(reinterpret_cast<const char*>(data + pre), header_len);

    HeaderParser parser(header, source);
    bool have_descr = false, have_order = false, have_shape = false;
    for (const auto& [key, value] : parser.parse_dict()) {
        if (key == "descr") {
            if (value.kind != PyValue::string)
                throw Error(Status::unsupported, fmt::format("{}: structured npy dtypes are not supported", source));
            a.dtype = normalize_dtype(value.str);
            have_descr = true;
        } else if (key == "fortran_order") {
            if (value.kind != PyValue::boolean)
                throw Error(Status::format_error, fmt::format("{}: npy 'fortran_order' is not True/False", source));
            if (value.b)
                throw Error(Status::unsupported, fmt::format("{}: Fortran-order npy arrays are not supported", source));
            have_order = true;
        } else if (key == "shape") {
            if (value.kind != PyValue::tuple)
                throw Error(Status::format_error, fmt::format("{}: npy 'shape' is not a tuple", source));
            for (const auto& item : value.items) {
                if (item.kind != PyValue::integer)
                    throw Error(Status::format_error, fmt::format("{}: npy 'shape' holds a non-integer", source));
                a.shape.push_back(item.i);
            }
            have_shape = true;
        }
    }
    if (!have_descr || !have_order || !have_shape)
        throw Error(Status::format_error,
                    fmt::format("{}: npy header lacks {}", source, !have_descr ? "'descr'" : !have_order ? "'fortran_order'" : "'shape'"));
    if (a.dtype.size() == 3 && a.dtype[0] == '>')
        throw Error(Status::unsupported, fmt::format("{}: big-endian npy dtype '{}' is not supported", source, a.dtype));
    const DtypeInfo* d = find_dtype(a.dtype);
    if (!d) throw Error(Status::unsupported, fmt::format("{}: unsupported npy dtype '{}'", source, a.dtype));

    // Element count with overflow checks: a lying shape must not wrap around to a small size.
    size_t count = 1;
    for (int64_t s : a.shape) {
        if (s < 0) throw Error(Status::format_error, fmt::format("{}: negative npy dimension {}", source, s));
        if (s != 0 && count > std::numeric_limits<size_t>::max() / size_t(s) / d->size)
            throw Error(Status::format_error, fmt::format("{}: npy shape is too large", source));
        count *= size_t(s);
    }
    const size_t data_bytes = count * d->size;
    const size_t available = size - pre - header_len;
    if (available < data_bytes)
        throw Error(Status::format_error,
                    fmt::format("{}: truncated npy data: shape needs {} bytes, file has {}", source, data_bytes, available));
    a.bytes.assign(data + pre + header_len, data + pre + header_len + data_bytes);
    return a;
}

std::vector<float> npy_as_float(const NpyArray& a) {
    const DtypeInfo& d = dtype_info(a);
    std::vector<float> out;
    out.reserve(a.num_elements());
    for_each_value(a, d, [&](double v) { out.push_back(float(v)); });
    return out;
}

std::vector<int32_t> npy_as_int32(const NpyArray& a) {
    const DtypeInfo& d = dtype_info(a);
    if (d.kind == 'f')
        throw Error(Status::unsupported, fmt::format("{}: npy dtype '{}' is floating point, expected integers", a.source, a.dtype));
    const size_t n = a.num_elements();
    if (a.bytes.size() < n * d.size) throw Error(Status::format_error, fmt::format("{}: npy data is truncated", a.source));
    std::vector<int32_t> out(n);
    const uint8_t* p = a.bytes.data();
    for (size_t i = 0; i < n; ++i) {
        int64_t v = 0;
        switch (d.size) {
            case 1: v = d.kind == 'i' ? int64_t(load<int8_t>(p + i)) : int64_t(load<uint8_t>(p + i)); break;
            case 2: v = d.kind == 'i' ? int64_t(load<int16_t>(p + 2 * i)) : int64_t(load<uint16_t>(p + 2 * i)); break;
            case 4: v = d.kind == 'i' ? int64_t(load<int32_t>(p + 4 * i)) : int64_t(load<uint32_t>(p + 4 * i)); break;
            default: v = load<int64_t>(p + 8 * i); break;
        }
        if (v < std::numeric_limits<int32_t>::min() || v > std::numeric_limits<int32_t>::max())
            throw Error(Status::format_error, fmt::format("{}: npy value {} at index {} does not fit in int32", a.source, v, i));
        out[i] = int32_t(v);
    }
    return out;
}

void write_npy(const std::string& path, const NpyArray& a) {
    const DtypeInfo* d = find_dtype(a.dtype);
    if (!d) throw Error(Status::invalid_argument, fmt::format("{}: cannot write npy dtype '{}'", path, a.dtype));
    size_t count = 1;
    for (int64_t s : a.shape) {
        if (s < 0) throw Error(Status::invalid_argument, fmt::format("{}: negative npy dimension {}", path, s));
        count *= size_t(s);
    }
    if (a.bytes.size() != count * d->size)
        throw Error(Status::invalid_argument,
                    fmt::format("{}: npy data has {} bytes, shape and dtype need {}", path, a.bytes.size(), count * d->size));
    std::string shape = "(";
    for (size_t i = 0; i < a.shape.size(); ++i) shape += fmt::format("{}, ", a.shape[i]);
    if (a.shape.size() > 1) shape.resize(shape.size() - 2);
    else if (a.shape.size() == 1) shape.resize(shape.size() - 1);  // "(n,)"
    shape += ")";
    std::string dict = fmt::format("{{'descr': '{}', 'fortran_order': False, 'shape': {}, }}", a.dtype, shape);
    // Pad with spaces so that the data starts on a 64-byte boundary, ending in '\n'.
    const bool v2 = dict.size() + 1 + kMagicLen + 4 > 65535;
    const size_t pre = kMagicLen + 2 + (v2 ? 4 : 2);
    const size_t total = (pre + dict.size() + 1 + 63) / 64 * 64;
    dict.append(total - pre - dict.size() - 1, ' ');
    dict.push_back('\n');
    std::vector<uint8_t> out(kMagic, kMagic + kMagicLen);
    out.push_back(v2 ? 2 : 1);
    out.push_back(0);
    const uint32_t hl = uint32_t(dict.size());
    for (size_t i = 0; i < (v2 ? 4u : 2u); ++i) out.push_back(uint8_t(hl >> (8 * i)));
    out.insert(out.end(), dict.begin(), dict.end());
    out.insert(out.end(), a.bytes.begin(), a.bytes.end());
    write_file_atomically(path, out.data(), out.size());
}

namespace {

template <class T>
void write_typed(const std::string& path, const std::vector<int64_t>& shape, const T* data, const char* dtype) {
    NpyArray a;
    a.shape = shape;
    a.dtype = dtype;
    size_t count = 1;
    for (int64_t s : shape) {
        if (s < 0) throw Error(Status::invalid_argument, fmt::format("{}: negative npy dimension {}", path, s));
        count *= size_t(s);
    }
    if (count > 0 && !data) throw Error(Status::invalid_argument, fmt::format("{}: null data for a non-empty npy array", path));
    a.bytes.resize(count * sizeof(T));
    if (count) std::memcpy(a.bytes.data(), data, a.bytes.size());
    write_npy(path, a);
}

}  // namespace

void write_npy(const std::string& path, const std::vector<int64_t>& shape, const float* data) {
    write_typed(path, shape, data, "<f4");
}

void write_npy(const std::string& path, const std::vector<int64_t>& shape, const int32_t* data) {
    write_typed(path, shape, data, "<i4");
}

}  // namespace langsvr
