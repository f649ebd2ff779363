// SPDX-License-Identifier: Apache-2.0
// safetensors reader and writer, written from the format's description (huggingface/safetensors
// README: header length, JSON header, data offsets relative to the data section, the buffer
// entirely indexed without holes). No value taken from the file is used before it is checked.
#include "langsvr/io/safetensors.h"

#include <fmt/format.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <set>

#include "langsvr/common.h"
#include "langsvr/util/files.h"

static_assert(std::endian::native == std::endian::little, "safetensors data is little-endian and is copied verbatim");

namespace langsvr {

namespace {

// The reference implementation's limit; a CLIP model's header with its BPE merges is ~0.5 MB.
constexpr uint64_t kMaxHeaderBytes = 100ull << 20;
// Real headers nest two levels; the cap keeps a hostile header from exhausting the stack.
constexpr int kMaxJsonDepth = 32;

struct DtypeSize {
    const char* name;
    uint64_t bytes;
};
// Every whole-byte dtype of the format; sub-byte ones (F4, F6_*) are refused as unknown.
constexpr DtypeSize kDtypes[] = {{"BOOL", 1}, {"U8", 1},  {"I8", 1},  {"F8_E5M2", 1}, {"F8_E4M3", 1}, {"F8_E8M0", 1},
                                 {"I16", 2},  {"U16", 2}, {"F16", 2}, {"BF16", 2},    {"I32", 4},     {"U32", 4},
                                 {"F32", 4},  {"I64", 8}, {"U64", 8}, {"F64", 8},     {"C64", 8}};

uint64_t dtype_bytes(const std::string& dtype) {
    for (const auto& d : kDtypes)
        if (dtype == d.name) return d.bytes;
    return 0;
}

[[noreturn]] void fail(const std::string& source, const std::string& problem) {
    throw Error(Status::format_error, fmt::format("{}: {}", source, problem));
}

// Deepest nesting of objects and arrays, outside strings.
int json_depth(const char* s, size_t n) {
    int depth = 0, deepest = 0;
    bool in_string = false;
    for (size_t i = 0; i < n; ++i) {
        const char c = s[i];
        if (in_string) {
            if (c == '\\') ++i;
            else if (c == '"') in_string = false;
        } else if (c == '"') {
            in_string = true;
        } else if (c == '{' || c == '[') {
            deepest = std::max(deepest, ++depth);
        } else if (c == '}' || c == ']') {
            --depth;
        }
    }
    return deepest;
}

uint64_t json_uint(const nlohmann::json& v, const std::string& source, const std::string& what) {
    if (v.is_number_unsigned()) return v.get<uint64_t>();
    if (v.is_number_integer() && v.get<int64_t>() >= 0) return uint64_t(v.get<int64_t>());
    fail(source, fmt::format("{} is not a non-negative integer: {}", what, v.dump()));
}

struct Parsed {
    std::map<std::string, std::string> metadata;
    std::vector<SafetensorsTensorInfo> tensors;
};

// Validates the header text against a data section of `data_size` bytes.
Parsed parse_header(const char* text, size_t size, uint64_t data_size, const std::string& source) {
    if (size == 0 || text[0] != '{') fail(source, "safetensors header does not begin with '{'");
    if (json_depth(text, size) > kMaxJsonDepth) fail(source, fmt::format("safetensors header nests deeper than {} levels", kMaxJsonDepth));
    nlohmann::json header;
    try {
        header = nlohmann::json::parse(text, text + size);
    } catch (const nlohmann::json::exception& e) {
        fail(source, fmt::format("safetensors header is not valid JSON: {}", e.what()));
    }
    if (!header.is_object()) fail(source, "safetensors header is not a JSON object");

    Parsed out;
    for (const auto& [name, entry] : header.items()) {
        if (name == "__metadata__") {
            if (!entry.is_object()) fail(source, "__metadata__ is not an object");
            for (const auto& [k, v] : entry.items()) {
                if (!v.is_string()) fail(source, fmt::format("__metadata__ value of '{}' is not a string", k));
                out.metadata[k] = v.get<std::string>();
            }
            continue;
        }
        const std::string what = fmt::format("tensor '{}'", name);
        if (!entry.is_object()) fail(source, fmt::format("{}: entry is not an object", what));
        SafetensorsTensorInfo t;
        t.name = name;
        const auto dt = entry.find("dtype");
        if (dt == entry.end() || !dt->is_string()) fail(source, fmt::format("{}: no dtype string", what));
        t.dtype = dt->get<std::string>();
        const uint64_t item = dtype_bytes(t.dtype);
        if (item == 0) fail(source, fmt::format("{}: unknown dtype '{}'", what, t.dtype));

        const auto sh = entry.find("shape");
        if (sh == entry.end() || !sh->is_array()) fail(source, fmt::format("{}: no shape array", what));
        uint64_t count = 1;
        bool overflow = false, empty = false;
        for (const auto& d : *sh) {
            const uint64_t n = json_uint(d, source, what + " shape entry");
            if (n > uint64_t(std::numeric_limits<int64_t>::max())) fail(source, fmt::format("{}: shape {} is too large", what, sh->dump()));
            t.shape.push_back(int64_t(n));
            if (n == 0) empty = true;
            else if (count > std::numeric_limits<uint64_t>::max() / n) overflow = true;
            else count *= n;
        }
        if (empty) {  // a zero dimension makes any product empty
            count = 0;
            overflow = false;
        }

        const auto off = entry.find("data_offsets");
        if (off == entry.end() || !off->is_array() || off->size() != 2) fail(source, fmt::format("{}: data_offsets is not a [begin, end] pair", what));
        t.begin = json_uint((*off)[0], source, what + " data_offsets begin");
        t.end = json_uint((*off)[1], source, what + " data_offsets end");
        if (t.begin > t.end) fail(source, fmt::format("{}: data_offsets [{}, {}] end before they begin", what, t.begin, t.end));
        if (t.end > data_size)
            fail(source, fmt::format("{}: data_offsets [{}, {}] lie beyond the {}-byte data section", what, t.begin, t.end, data_size));
        if (overflow || (count != 0 && count > std::numeric_limits<uint64_t>::max() / item))
            fail(source, fmt::format("{}: shape {} is too large", what, sh->dump()));
        if (count * item != t.end - t.begin)
            fail(source, fmt::format("{}: shape {} of {} needs {} bytes but data_offsets [{}, {}] hold {}", what, sh->dump(), t.dtype,
                                     count * item, t.begin, t.end, t.end - t.begin));
        out.tensors.push_back(std::move(t));
    }

    // The data section must be exactly covered: no overlap, no hole, nothing left over.
    std::vector<const SafetensorsTensorInfo*> by_offset;
    for (const auto& t : out.tensors) by_offset.push_back(&t);
    std::sort(by_offset.begin(), by_offset.end(),
              [](const auto* a, const auto* b) { return a->begin != b->begin ? a->begin < b->begin : a->end < b->end; });
    uint64_t covered = 0;
    const SafetensorsTensorInfo* previous = nullptr;
    for (const auto* t : by_offset) {
        if (t->begin < covered)
            fail(source, fmt::format("tensors '{}' and '{}' overlap (data_offsets [{}, {}] and [{}, {}])", previous->name, t->name,
                                     previous->begin, previous->end, t->begin, t->end));
        if (t->begin > covered) fail(source, fmt::format("data bytes [{}, {}) belong to no tensor (a hole before '{}')", covered, t->begin, t->name));
        covered = t->end;
        if (t->end > t->begin || !previous) previous = t;
    }
    if (covered != data_size) fail(source, fmt::format("data bytes [{}, {}) after the last tensor belong to no tensor", covered, data_size));

    std::sort(out.tensors.begin(), out.tensors.end(), [](const auto& a, const auto& b) { return a.name < b.name; });
    return out;
}

uint64_t read_u64_le(const uint8_t* p) {
    uint64_t v;
    std::memcpy(&v, p, 8);
    return v;
}

void check_header_length(uint64_t n, uint64_t file_size, const std::string& source) {
    if (file_size < 8) fail(source, fmt::format("{} bytes: too short for a safetensors file (8-byte header length)", file_size));
    if (n > file_size - 8) fail(source, fmt::format("safetensors header length {} exceeds the file ({} bytes)", n, file_size));
    if (n > kMaxHeaderBytes) fail(source, fmt::format("safetensors header length {} is over the {} MB limit", n, kMaxHeaderBytes >> 20));
}

}  // namespace

uint64_t SafetensorsTensorInfo::num_elements() const {
    uint64_t n = 1;
    for (int64_t d : shape) n *= uint64_t(d);
    return n;
}

SafetensorsFile SafetensorsFile::open(const std::string& path) {
    std::error_code ec;
    if (!std::filesystem::is_regular_file(path, ec)) throw Error(Status::io_error, fmt::format("{}: file not found or not a regular file", path));
    const uint64_t file_size = std::filesystem::file_size(path, ec);
    if (ec) throw Error(Status::io_error, fmt::format("{}: cannot read its size: {}", path, ec.message()));
    std::ifstream in(path, std::ios::binary);
    if (!in) throw Error(Status::io_error, fmt::format("{}: cannot open", path));
    uint8_t len[8] = {};
    if (file_size >= 8 && !in.read(reinterpret_cast<char*>(len), 8)) throw Error(Status::io_error, fmt::format("{}: read failed", path));
    const uint64_t n = file_size >= 8 ? read_u64_le(len) : 0;
    check_header_length(n, file_size, path);
    std::string text(size_t(n), '\0');
    if (n && !in.read(text.data(), std::streamsize(n))) throw Error(Status::io_error, fmt::format("{}: read failed in the header", path));

    SafetensorsFile f;
    f.m_source = f.m_path = path;
    f.m_data_start = 8 + n;
    Parsed p = parse_header(text.data(), text.size(), file_size - 8 - n, path);
    f.m_metadata = std::move(p.metadata);
    f.m_tensors = std::move(p.tensors);
    return f;
}

SafetensorsFile SafetensorsFile::from_bytes(std::vector<uint8_t> bytes, const std::string& source) {
    const uint64_t n = bytes.size() >= 8 ? read_u64_le(bytes.data()) : 0;
    check_header_length(n, bytes.size(), source);
    Parsed p = parse_header(reinterpret_cast<const char*>(bytes.data()) + 8, size_t(n), bytes.size() - 8 - n, source);
    SafetensorsFile f;
    f.m_source = source;
    f.m_memory = std::move(bytes);
    f.m_data_start = 8 + n;
    f.m_metadata = std::move(p.metadata);
    f.m_tensors = std::move(p.tensors);
    return f;
}

const SafetensorsTensorInfo* SafetensorsFile::find(const std::string& name) const {
    const auto it = std::lower_bound(m_tensors.begin(), m_tensors.end(), name, [](const auto& t, const std::string& n) { return t.name < n; });
    return it != m_tensors.end() && it->name == name ? &*it : nullptr;
}

const SafetensorsTensorInfo& SafetensorsFile::at(const std::string& name) const {
    const SafetensorsTensorInfo* t = find(name);
    if (!t) throw Error(Status::not_found, fmt::format("{}: no tensor '{}'", m_source, name));
    return *t;
}

std::vector<uint8_t> SafetensorsFile::read_bytes(const std::string& name) const {
    const SafetensorsTensorInfo& t = at(name);
    const uint64_t size = t.end - t.begin;
    if (m_path.empty()) {
        const auto* p = m_memory.data() + m_data_start + t.begin;
        return std::vector<uint8_t>(p, p + size);
    }
    std::vector<uint8_t> out(size);
    std::ifstream in(m_path, std::ios::binary);
    if (!in) throw Error(Status::io_error, fmt::format("{}: cannot open to read tensor '{}'", m_path, name));
    in.seekg(std::streamoff(m_data_start + t.begin));
    if (size && !in.read(reinterpret_cast<char*>(out.data()), std::streamsize(size)))
        throw Error(Status::io_error, fmt::format("{}: truncated while reading tensor '{}' (the file changed after it was opened?)", m_path, name));
    return out;
}

namespace {

// `n` values of a float dtype at `p` (little-endian) into `out`.
void convert_floats(const std::string& dtype, const uint8_t* p, size_t n, float* out) {
    if (dtype == "F32") {
        if (n) std::memcpy(out, p, n * 4);
    } else if (dtype == "F64") {
        for (size_t i = 0; i < n; ++i) {
            double d;
            std::memcpy(&d, p + 8 * i, 8);
            out[i] = float(d);
        }
    } else {
        const bool half = dtype == "F16";
        for (size_t i = 0; i < n; ++i) {
            uint16_t h;
            std::memcpy(&h, p + 2 * i, 2);
            out[i] = half ? half_to_float(h) : bfloat16_to_float(h);
        }
    }
}

}  // namespace

std::vector<float> SafetensorsFile::read_floats(const std::string& name) const {
    std::vector<float> out(size_t(at(name).num_elements()));
    read_floats(name, out.data(), out.size());
    return out;
}

void SafetensorsFile::read_floats(const std::string& name, float* out, size_t count) const {
    const SafetensorsTensorInfo& t = at(name);
    if (t.dtype != "F32" && t.dtype != "F16" && t.dtype != "BF16" && t.dtype != "F64")
        throw Error(Status::unsupported, fmt::format("{}: tensor '{}' is {}, not a float type (F32, F16, BF16, F64)", m_source, name, t.dtype));
    const size_t n = size_t(t.num_elements());
    if (count != n) throw Error(Status::invalid_argument, fmt::format("{}: tensor '{}' has {} values, not {}", m_source, name, n, count));
    const size_t item = size_t(dtype_bytes(t.dtype));
    if (m_path.empty()) return convert_floats(t.dtype, m_memory.data() + m_data_start + t.begin, n, out);
    std::ifstream in(m_path, std::ios::binary);
    if (!in) throw Error(Status::io_error, fmt::format("{}: cannot open to read tensor '{}'", m_path, name));
    in.seekg(std::streamoff(m_data_start + t.begin));
    auto fail_read = [&] {
        throw Error(Status::io_error, fmt::format("{}: truncated while reading tensor '{}' (the file changed after it was opened?)", m_path, name));
    };
    if (t.dtype == "F32") {  // straight into place
        if (n && !in.read(reinterpret_cast<char*>(out), std::streamsize(n * 4))) fail_read();
        return;
    }
    // Other types through a small buffer, so a large tensor is never held twice.
    constexpr size_t kChunk = size_t(1) << 18;
    std::vector<uint8_t> buf(std::min(n, kChunk) * item);
    for (size_t done = 0; done < n;) {
        const size_t m = std::min(kChunk, n - done);
        if (!in.read(reinterpret_cast<char*>(buf.data()), std::streamsize(m * item))) fail_read();
        convert_floats(t.dtype, buf.data(), m, out + done);
        done += m;
    }
}

std::vector<uint8_t> encode_safetensors(const std::vector<SafetensorsWriteTensor>& tensors, const std::map<std::string, std::string>& metadata) {
    nlohmann::json header = nlohmann::json::object();
    if (!metadata.empty()) header["__metadata__"] = metadata;
    std::set<std::string> names;
    uint64_t offset = 0;
    for (const auto& t : tensors) {
        if (t.name.empty() || t.name == "__metadata__" || !names.insert(t.name).second)
            throw Error(Status::invalid_argument, fmt::format("safetensors writer: tensor name '{}' is empty, reserved or repeated", t.name));
        uint64_t count = 1;
        for (int64_t d : t.shape) {
            if (d < 0) throw Error(Status::invalid_argument, fmt::format("safetensors writer: tensor '{}' has a negative dimension", t.name));
            count *= uint64_t(d);
        }
        if (count != t.values.size())
            throw Error(Status::invalid_argument,
                        fmt::format("safetensors writer: tensor '{}' has {} values for a shape of {}", t.name, t.values.size(), count));
        if (t.dtype != "F32" && t.dtype != "F16" && t.dtype != "BF16")
            throw Error(Status::invalid_argument, fmt::format("safetensors writer: tensor '{}': dtype '{}' is not F32, F16 or BF16", t.name, t.dtype));
        const uint64_t bytes = count * dtype_bytes(t.dtype);
        header[t.name] = {{"dtype", t.dtype}, {"shape", t.shape}, {"data_offsets", {offset, offset + bytes}}};
        offset += bytes;
    }
    std::string text;
    try {
        text = header.dump();
    } catch (const nlohmann::json::exception& e) {
        throw Error(Status::invalid_argument, fmt::format("safetensors writer: a name or metadata string is not valid UTF-8: {}", e.what()));
    }
    text.append((8 - text.size() % 8) % 8, ' ');

    std::vector<uint8_t> out(8 + text.size() + offset);
    const uint64_t n = text.size();
    std::memcpy(out.data(), &n, 8);
    std::memcpy(out.data() + 8, text.data(), text.size());
    uint8_t* p = out.data() + 8 + text.size();
    for (const auto& t : tensors) {
        if (t.dtype == "F32") {
            if (!t.values.empty()) std::memcpy(p, t.values.data(), t.values.size() * 4);
            p += t.values.size() * 4;
            continue;
        }
        for (float v : t.values) {
            const uint16_t h = t.dtype == "F16" ? float_to_half(v) : float_to_bfloat16(v);
            std::memcpy(p, &h, 2);
            p += 2;
        }
    }
    return out;
}

void write_safetensors(const std::string& path, const std::vector<SafetensorsWriteTensor>& tensors, const std::map<std::string, std::string>& metadata) {
    const std::vector<uint8_t> bytes = encode_safetensors(tensors, metadata);
    write_file_atomically(path, bytes.data(), bytes.size());
}

float half_to_float(uint16_t h) {
    const uint32_t sign = uint32_t(h & 0x8000u) << 16;
    const uint32_t exponent = (h >> 10) & 0x1Fu;
    const uint32_t mantissa = h & 0x3FFu;
    if (exponent == 0) {  // zero or subnormal: mantissa * 2^-24
        const float v = std::ldexp(float(mantissa), -24);
        return sign ? -v : v;
    }
    if (exponent == 31) return std::bit_cast<float>(sign | 0x7F800000u | (mantissa << 13));
    return std::bit_cast<float>(sign | ((exponent + 112) << 23) | (mantissa << 13));
}

uint16_t float_to_half(float f) {
    const uint32_t x = std::bit_cast<uint32_t>(f);
    const uint16_t sign = uint16_t((x >> 16) & 0x8000u);
    const uint32_t a = x & 0x7FFFFFFFu;
    if (a >= 0x7F800000u) return uint16_t(sign | 0x7C00u | (a > 0x7F800000u ? 0x200u | ((a >> 13) & 0x3FFu) : 0u));
    if (a >= 0x477FF000u) return uint16_t(sign | 0x7C00u);  // >= 65520 rounds to infinity
    auto round_shift = [](uint32_t v, int shift) {  // v >> shift, rounded to nearest even
        const uint32_t q = v >> shift, rem = v & ((1u << shift) - 1), half = 1u << (shift - 1);
        return q + ((rem > half || (rem == half && (q & 1))) ? 1u : 0u);
    };
    if (a < 0x38800000u) {                   // below 2^-14: a half subnormal (or zero)
        if (a < 0x33000000u) return sign;    // below 2^-25 (2^-25 itself ties to 0)
        const uint32_t mantissa = (a & 0x7FFFFFu) | 0x800000u;
        return uint16_t(sign | round_shift(mantissa, 126 - int(a >> 23)));
    }
    return uint16_t(sign | round_shift(a - 0x38000000u, 13));  // rebias 127 -> 15; a carry moves into the exponent
}

float bfloat16_to_float(uint16_t b) { return std::bit_cast<float>(uint32_t(b) << 16); }

uint16_t float_to_bfloat16(float f) {
    const uint32_t x = std::bit_cast<uint32_t>(f);
    if ((x & 0x7FFFFFFFu) > 0x7F800000u) return uint16_t((x >> 16) | 0x40u);  // quiet NaN
    return uint16_t((x + 0x7FFFu + ((x >> 16) & 1u)) >> 16);
}

}  // namespace langsvr
