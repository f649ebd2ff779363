// SPDX-License-Identifier: Apache-2.0
// Image files: PNG/JPEG through stb (decoder compiled into Debian's libstb), EXR through OpenEXR.
#include "langsvr/image.h"

#include <fmt/format.h>
#include <stb_image.h>
#include <stb_image_write.h>

#include <IexBaseExc.h>
#include <ImfChannelList.h>
#include <ImfFrameBuffer.h>
#include <ImfHeader.h>
#include <ImfIO.h>
#include <ImfInputFile.h>
#include <ImfOutputFile.h>

#include <algorithm>
#include <climits>
#include <cmath>
#include <cstring>
#include <exception>
#include <memory>

#include "langsvr/common.h"
#include "langsvr/render/area_resample.h"
#include "langsvr/util/files.h"
#include "langsvr/util/parallel.h"

namespace langsvr {

namespace {

enum class FileKind { png, jpeg, exr, unknown };

FileKind sniff(const uint8_t* b, size_t n) {
    // Decide by content, never by extension: stb would otherwise take random bytes for a TGA.
    if (n >= 8 && std::memcmp(b, "\x89PNG\r\n\x1a\n", 8) == 0) return FileKind::png;
    if (n >= 3 && b[0] == 0xFF && b[1] == 0xD8 && b[2] == 0xFF) return FileKind::jpeg;
    if (n >= 4 && b[0] == 0x76 && b[1] == 0x2F && b[2] == 0x31 && b[3] == 0x01) return FileKind::exr;
    return FileKind::unknown;
}

// Two faults of stb_image 2.27 (Debian 12's libstb), found by fuzz_image, are kept away by
// checking the JPEG's segments first:
//  - it builds a Huffman table without checking that its 16 code counts sum to at most 256, and
//    then writes past the table's arrays (out of bounds, into the decoder's state);
//  - a scan may select a Huffman table that no DHT defined, and stb then decodes with the
//    uninitialized memory of that table (an assertion in Debian's build aborts the process).
// The walk follows the segment lengths as stb does, and between segments (in entropy-coded data)
// it takes every 0xFF followed by a byte other than 0x00 and 0xFF as a marker, as stb's bit reader
// does; RSTn, SOI and TEM carry no length. Bytes past the end read as 0, as in stb.
void check_jpeg_huffman_tables(const uint8_t* p, size_t n, const std::string& source) {
    auto at = [&](size_t i) -> unsigned { return i < n ? p[i] : 0u; };
    auto fail = [&](const std::string& what) { throw Error(Status::format_error, fmt::format("{}: corrupt JPEG: {}", source, what)); };
    bool defined[2][4] = {};  // [DC, AC][table id]
    bool progressive = false;
    size_t pos = 2;  // after SOI
    while (pos + 1 < n) {
        if (p[pos] != 0xFF || p[pos + 1] == 0x00 || p[pos + 1] == 0xFF) {
            ++pos;
            continue;
        }
        const uint8_t m = p[pos + 1];
        if (m == 0xD9) return;  // EOI: stb reads no further
        if ((m >= 0xD0 && m <= 0xD8) || m == 0x01 || pos + 3 >= n) {
            pos += 2;
            continue;
        }
        const size_t length = size_t(p[pos + 2]) << 8 | p[pos + 3];  // includes its own two bytes
        if (m == 0xC2) progressive = true;
        if (m == 0xC4) {
            // Tables as stb reads them: class/id byte, 16 counts, then the sum of counts values.
            long left = long(length) - 2;
            size_t t = pos + 4;
            while (left > 0) {
                const unsigned table_class = at(t) >> 4, id = at(t) & 15;
                int codes = 0;
                for (size_t i = 0; i < 16; ++i) codes += int(at(t + 1 + i));
                if (codes > 256) fail(fmt::format("a Huffman table (DHT at byte {}) declares {} codes, more than 256", pos, codes));
                if (table_class < 2 && id < 4) defined[table_class][id] = true;
                t += 17 + size_t(codes);
                left -= 17 + codes;
            }
        }
        if (m == 0xDA) {
            // Ns, then per component its id and DC/AC table ids, then Ss, Se, Ah/Al. Baseline scans
            // use both tables; progressive ones the DC table in a first DC scan (Ss = 0, Ah = 0) and
            // the AC table in AC scans (Ss > 0), none in a DC refinement.
            const size_t ns = at(pos + 4), after = pos + 5 + 2 * ns;
            const unsigned ss = at(after), ah = at(after + 2) >> 4;
            for (size_t c = 0; c < ns; ++c) {
                const unsigned dc = at(pos + 6 + 2 * c) >> 4, ac = at(pos + 6 + 2 * c) & 15;
                const bool uses_dc = !progressive || (ss == 0 && ah == 0), uses_ac = !progressive || ss > 0;
                if ((uses_dc && dc < 4 && !defined[0][dc]) || (uses_ac && ac < 4 && !defined[1][ac]))
                    fail(fmt::format("the scan at byte {} uses a Huffman table that no DHT defines", pos));
            }
        }
        pos += length >= 2 ? 2 + length : 2;
    }
}

uint32_t load_be32(const uint8_t* p) { return uint32_t(p[0]) << 24 | uint32_t(p[1]) << 16 | uint32_t(p[2]) << 8 | uint32_t(p[3]); }

// Two faults of stb_image 2.27 with PNG chunks, both found by fuzz_image:
//  - it allocates a chunk's declared length before reading it (an IDAT claiming 1.28 GB in a
//    100-byte file), so every chunk up to IEND must lie inside the file first: length, type,
//    then that many data bytes (the CRC may be cut off; stb skips it);
//  - an empty IDAT before any image data makes it copy zero bytes to a null buffer
//    (memcpy(NULL, ..., 0): undefined behaviour), so such files are refused as unsupported.
void check_png_chunks(const uint8_t* p, size_t n, const std::string& source) {
    bool image_data = false;
    for (size_t pos = 8; pos + 8 <= n;) {
        const uint32_t length = load_be32(p + pos);
        const std::string type(reinterpret_cast<const char*>(p + pos + 4), 4);
        if (length > n - pos - 8)
            throw Error(Status::format_error, fmt::format("{}: corrupt PNG: chunk '{}' at byte {} declares {} bytes, more than the {} left",
                                                          source, type, pos, length, n - pos - 8));
        if (type == "IDAT") {
            if (length == 0 && !image_data)
                throw Error(Status::unsupported,
                            fmt::format("{}: PNG whose first IDAT chunk (byte {}) is empty: the PNG decoder (stb_image 2.27) cannot "
                                        "read it safely; re-save the image",
                                        source, pos));
            image_data = true;
        }
        if (type == "IEND") return;
        pos += 12 + size_t(length);
    }
}

// Checks the bytes of an encoded image and tells which decoder takes them.
FileKind check_image_bytes(const uint8_t* data, size_t size, const std::string& source) {
    if (size == 0) throw Error(Status::format_error, fmt::format("{}: empty file, not an image", source));
    if (size > size_t(INT_MAX)) throw Error(Status::unsupported, fmt::format("{}: image file larger than 2 GiB", source));
    const FileKind kind = sniff(data, size);
    if (kind == FileKind::unknown)
        throw Error(Status::format_error, fmt::format("{}: not a PNG, JPEG or EXR image (unrecognized file signature)", source));
    if (kind == FileKind::jpeg) check_jpeg_huffman_tables(data, size, source);
    if (kind == FileKind::png) check_png_chunks(data, size, source);
    return kind;
}

struct StbFree {
    void operator()(void* p) const { stbi_image_free(p); }
};

std::string stb_reason() {
    const char* r = stbi_failure_reason();
    return r ? r : "unknown decoder error";
}

// A header may claim more pixels than the file's data can hold: stb then allocates for them and,
// for a JPEG, decodes the missing data as zeros (found by fuzz_image: 817 bytes claiming 65289 x
// 253 pixels took 5 s and 250 MB). Every 8x8 block of a JPEG codes its DC coefficient in at least
// one bit, so a JPEG holds at least w*h/512 bytes; deflate expands at most 1032:1 (a 258-byte
// match in 2 bits), so a PNG holds at least a 1032nd of its samples at their bit depth. Valid
// files always pass.
void check_pixels_fit_file(FileKind kind, const uint8_t* p, size_t size, int w, int h, const std::string& path) {
    double needed = 0;  // bytes the pixels need at the least
    if (kind == FileKind::jpeg) {
        needed = double(w) * h / 512;
    } else if (size >= 26) {
        const int depth = p[24], color = p[25];  // IHDR, the first chunk (stb requires it)
        const int samples = color == 0 || color == 3 ? 1 : color == 4 ? 2 : color == 2 ? 3 : color == 6 ? 4 : 0;
        needed = double(w) * h * samples * depth / 8 / 1032;
    }
    if (needed > double(size))
        throw Error(Status::format_error, fmt::format("{}: corrupt or truncated image: the header claims {}x{} pixels, more than "
                                                      "its {} bytes can hold", path, w, h, size));
}

// Decodes PNG/JPEG; `sixteen` tells whether the samples are 16-bit (only 16-bit PNGs).
template <class Fn>
void decode_stb(FileKind kind, const std::string& path, const uint8_t* buf, size_t size, Fn&& on_pixels) {
    int w = 0, h = 0, c = 0;
    const int len = int(size);  // check_image_bytes bounds it by INT_MAX
    if (!stbi_info_from_memory(buf, len, &w, &h, &c))
        throw Error(Status::format_error, fmt::format("{}: cannot decode image: {}", path, stb_reason()));
    if (w <= 0 || h <= 0 || c < 1 || c > 4)
        throw Error(Status::format_error, fmt::format("{}: invalid image header ({}x{}, {} channels)", path, w, h, c));
    // Checked before decoding so that a lying header cannot ask for gigabytes.
    if (w > 65535 || h > 65535 || int64_t(w) * h > (int64_t(1) << 28))
        throw Error(Status::unsupported, fmt::format("{}: image of {}x{} pixels is too large", path, w, h));
    check_pixels_fit_file(kind, buf, size, w, h, path);
    if (stbi_is_16_bit_from_memory(buf, len)) {
        std::unique_ptr<uint16_t, StbFree> px(stbi_load_16_from_memory(buf, len, &w, &h, &c, 0));
        if (!px) throw Error(Status::format_error, fmt::format("{}: cannot decode image: {}", path, stb_reason()));
        on_pixels(w, h, c, static_cast<const uint8_t*>(nullptr), px.get());
    } else {
        std::unique_ptr<uint8_t, StbFree> px(stbi_load_from_memory(buf, len, &w, &h, &c, 0));
        if (!px) throw Error(Status::format_error, fmt::format("{}: cannot decode image: {}", path, stb_reason()));
        on_pixels(w, h, c, px.get(), static_cast<const uint16_t*>(nullptr));
    }
}

// Orders EXR channels: R,G,B(,A) or Y(,A) first when present, cNNN by number, others by name.
std::vector<std::string> exr_channel_order(const Imf::ChannelList& list) {
    std::vector<std::string> names;
    for (auto it = list.begin(); it != list.end(); ++it) names.emplace_back(it.name());
    auto has = [&](const char* n) { return std::find(names.begin(), names.end(), n) != names.end(); };
    if (has("R") && has("G") && has("B")) {
        std::vector<std::string> out{"R", "G", "B"};
        if (has("A")) out.push_back("A");
        return out;
    }
    if (has("Y") && names.size() <= 2) {
        std::vector<std::string> out{"Y"};
        if (has("A")) out.push_back("A");
        return out;
    }
    auto numbered = [](const std::string& n, long& v) {
        if (n.size() < 2 || n[0] != 'c') return false;
        v = 0;
        for (size_t i = 1; i < n.size(); ++i) {
            if (n[i] < '0' || n[i] > '9' || i > 9) return false;
            v = v * 10 + (n[i] - '0');
        }
        return true;
    };
    std::stable_sort(names.begin(), names.end(), [&](const std::string& a, const std::string& b) {
        long va = 0, vb = 0;
        const bool na = numbered(a, va), nb = numbered(b, vb);
        if (na && nb) return va < vb;
        if (na != nb) return na;  // numbered channels first
        return a < b;
    });
    return names;
}

// An OpenEXR input stream over bytes already in memory, so the file is read once and a
// decoder can be fed a buffer (the fuzz targets do).
class MemoryIStream : public Imf::IStream {
public:
    MemoryIStream(const uint8_t* data, size_t size, const std::string& source)
        : Imf::IStream(source.c_str()), m_data(data), m_size(size) {}

    bool read(char c[], int n) override {
        if (n < 0 || m_pos > m_size || size_t(n) > m_size - m_pos)
            throw Iex::InputExc("unexpected end of file");  // the exception OpenEXR's own streams throw
        std::memcpy(c, m_data + m_pos, size_t(n));
        m_pos += size_t(n);
        return m_pos < m_size;
    }
    uint64_t tellg() override { return m_pos; }
    void seekg(uint64_t pos) override { m_pos = pos; }  // read() checks the position

private:
    const uint8_t* m_data;
    size_t m_size;
    uint64_t m_pos = 0;
};

uint32_t load_le32(const uint8_t* p) { return uint32_t(p[0]) | uint32_t(p[1]) << 8 | uint32_t(p[2]) << 16 | uint32_t(p[3]) << 24; }

// Bytes that OpenEXR 3.1 reads for an attribute of a fixed-size type, whatever size the file
// declares; 0 for the types it reads by the declared size (string, stringvector, floatvector,
// idmanifest, unknown types) or by their content (chlist, preview).
size_t exr_fixed_size(const std::string& type) {
    static const std::pair<const char*, size_t> kFixed[] = {
        {"box2i", 16}, {"box2f", 16}, {"chromaticities", 32}, {"compression", 1}, {"deepImageState", 1},
        {"double", 8}, {"envmap", 1},  {"float", 4},           {"int", 4},          {"keycode", 28},
        {"lineOrder", 1}, {"m33f", 36}, {"m33d", 72},          {"m44f", 64},        {"m44d", 128},
        {"rational", 8}, {"tiledesc", 9}, {"timecode", 8},     {"v2i", 8},          {"v2f", 8},
        {"v2d", 16},    {"v3i", 12},   {"v3f", 12},            {"v3d", 24}};
    for (const auto& [name, size] : kFixed)
        if (type == name) return size;
    return 0;
}

// What decode_exr needs to know before OpenEXR allocates for the first part.
struct ExrHeaderInfo {
    bool has_data_window = false;
    int64_t width = 0, height = 0;
    size_t channels = 0;
    uint64_t pixel_bytes = 0;                 // stored bytes of one pixel, all channels
    uint64_t tile_width = 0, tile_height = 0;  // 0 for scanline files
};

// OpenEXR 3.1 allocates an attribute's declared size before it reads the value (an unknown type
// becomes an opaque attribute of that many bytes), so a few hundred bytes could make it allocate
// gigabytes (found by fuzz_image: 1.9 GB, seconds per input under ASan). The headers are
// therefore walked first, following the file layout (magic, version, then per part attributes
// of name, type name, int32 size and value, each header ended by a NUL, a multi-part list by an
// empty header). Every declared size must fit in the bytes that remain, and must be the size
// OpenEXR will read: it reads fixed-size types and channel lists by their content, so a
// declared size that disagrees would make it read the following bytes differently from this walk.
ExrHeaderInfo check_exr_header(const uint8_t* p, size_t n, const std::string& source) {
    auto fail = [&](const std::string& what) {
        throw Error(Status::format_error, fmt::format("{}: corrupt EXR header: {}", source, what));
    };
    auto c_string = [&](size_t at, const char* what) {
        const auto* end = at < n ? static_cast<const uint8_t*>(std::memchr(p + at, 0, std::min<size_t>(n - at, 256))) : nullptr;
        if (!end) fail(fmt::format("{} at byte {} is not a NUL-terminated name of at most 255 characters", what, at));
        return std::string(reinterpret_cast<const char*>(p + at), size_t(end - (p + at)));
    };
    if (n < 8) fail("the file ends inside the version field");
    const bool multipart = (load_le32(p + 4) & 0x1000) != 0;
    ExrHeaderInfo info;
    size_t pos = 8;
    for (int part = 0;; ++part) {
        if (pos >= n) fail("the file ends inside the header");
        if (multipart && part > 0 && p[pos] == 0) return info;  // the empty header after the last part
        while (p[pos] != 0) {  // attributes
            const std::string name = c_string(pos, "an attribute name");
            const std::string type = c_string(pos + name.size() + 1, "an attribute type");
            const size_t size_at = pos + name.size() + type.size() + 2;
            if (n - size_at < 4) fail(fmt::format("the file ends inside the size of attribute '{}'", name));
            const int32_t declared = int32_t(load_le32(p + size_at));
            const size_t value_at = size_at + 4;
            if (declared < 0 || size_t(declared) > n - value_at)
                fail(fmt::format("attribute '{}' ({}) declares {} bytes, more than the {} left in the file", name, type,
                                 declared, n - value_at));
            const size_t size = size_t(declared);
            const uint8_t* v = p + value_at;
            size_t reads = size;  // what OpenEXR will consume
            if (const size_t fixed = exr_fixed_size(type)) {
                reads = fixed;
            } else if (type == "chlist") {  // (name NUL, int32 type, u8 linear, 3 reserved, int32 x and y sampling)..., NUL
                size_t q = 0, count = 0;
                while (q < size && v[q] != 0) {
                    const auto* end = static_cast<const uint8_t*>(std::memchr(v + q, 0, std::min<size_t>(size - q, 256)));
                    if (!end) fail(fmt::format("attribute '{}': a channel name is not NUL-terminated within 255 characters", name));
                    const size_t type_at = size_t(end - v) + 1;
                    const uint32_t pixel_type = type_at + 4 <= size ? load_le32(v + type_at) : 0;
                    if (part == 0) info.pixel_bytes += pixel_type == 1 ? 2 : 4;  // HALF, else UINT or FLOAT
                    q = type_at + 16;
                    ++count;
                }
                reads = q + 1;  // past the list's final NUL
                if (part == 0) info.channels = count;
            } else if (type == "preview") {  // uint32 width, uint32 height, width x height RGBA
                const uint64_t pixels = size >= 8 ? uint64_t(load_le32(v)) * load_le32(v + 4) : 0;
                reads = size >= 8 && pixels <= (size - 8) / 4 ? 8 + 4 * size_t(pixels) : size + 1;
            }
            if (reads != size) fail(fmt::format("attribute '{}' ({}) declares {} bytes, but its value takes a different size", name, type, size));
            if (part == 0 && name == "tiles" && type == "tiledesc") {
                info.tile_width = load_le32(v);
                info.tile_height = load_le32(v + 4);
            }
            if (part == 0 && name == "dataWindow" && type == "box2i") {
                info.has_data_window = true;
                info.width = int64_t(int32_t(load_le32(v + 8))) - int32_t(load_le32(v)) + 1;
                info.height = int64_t(int32_t(load_le32(v + 12))) - int32_t(load_le32(v + 4)) + 1;
            }
            pos = value_at + size;
            if (pos >= n) fail("the file ends inside the header");
        }
        ++pos;  // the NUL ending this header
        if (!multipart) return info;
    }
}

// Largest EXR decoded, width x height x channels: 1 GiB of floats.
constexpr int64_t kMaxExrValues = int64_t(1) << 28;
// At most how many times its compressed size an EXR's pixel data can expand: OpenEXR's strongest
// case is a flat channel that DWA compresses with RLE (at most 64:1) and then zlib (at most
// 1032:1), about 66000:1; twice that leaves room.
constexpr double kMaxExrExpansion = double(1 << 17);

ImageF decode_exr(const uint8_t* data, size_t size, const std::string& path) {
    // Sizes are checked on the walked header before OpenEXR allocates anything for them.
    const ExrHeaderInfo info = check_exr_header(data, size, path);
    if (info.has_data_window && (info.width <= 0 || info.height <= 0 || info.width > 65535 || info.height > 65535))
        throw Error(Status::format_error, fmt::format("{}: invalid EXR data window {}x{}", path, info.width, info.height));
    if (info.width * info.height * int64_t(info.channels) > kMaxExrValues)
        throw Error(Status::unsupported, fmt::format("{}: EXR image of {}x{} pixels and {} channels is too large", path,
                                                     info.width, info.height, info.channels));
    // OpenEXR allocates for the claimed image and tiles (line and tile buffers) before it reads
    // any pixel, so a short file claiming a large image or huge tiles is refused here (found by
    // fuzz_image: 423 bytes with 2 x 33947766 tiles made it allocate 543 MB).
    const double image_bytes = double(info.width) * double(info.height) * double(info.pixel_bytes);
    const double tile_bytes = double(info.tile_width) * double(info.tile_height) * double(info.pixel_bytes);
    if (std::max(image_bytes, tile_bytes) > kMaxExrExpansion * double(size))
        throw Error(Status::format_error,
                    fmt::format("{}: corrupt or truncated EXR: the header claims {}x{} pixels{} of {} bytes, more than its {} bytes "
                                "can hold", path, info.width, info.height,
                                info.tile_width ? fmt::format(" in {}x{} tiles", info.tile_width, info.tile_height) : "",
                                info.pixel_bytes, size));
    try {
        MemoryIStream stream(data, size, path);
        Imf::InputFile file(stream);
        const Imath::Box2i dw = file.header().dataWindow();
        const int64_t w = int64_t(dw.max.x) - dw.min.x + 1, h = int64_t(dw.max.y) - dw.min.y + 1;
        if (w <= 0 || h <= 0 || w > 65535 || h > 65535)
            throw Error(Status::format_error, fmt::format("{}: invalid EXR data window {}x{}", path, w, h));
        const auto names = exr_channel_order(file.header().channels());
        if (names.empty()) throw Error(Status::format_error, fmt::format("{}: EXR file has no channels", path));
        if (w * h * int64_t(names.size()) > kMaxExrValues)
            throw Error(Status::unsupported, fmt::format("{}: EXR image of {}x{} pixels and {} channels is too large", path, w, h,
                                                         names.size()));
        // Read in strips of about 16 MB, so that the image grows only as its pixels are decoded:
        // a small file whose header claims a large image fails at its first missing strip.
        ImageF img;
        img.width = int(w);
        img.height = int(h);
        img.channels = int(names.size());
        const size_t row = size_t(w) * names.size();
        const int64_t strip = int64_t(std::max<size_t>(1, (size_t(1) << 22) / row));
        const size_t xs = sizeof(float) * names.size(), ys = xs * size_t(w);
        for (int64_t y0 = dw.min.y; y0 <= dw.max.y; y0 += strip) {
            const int64_t y1 = std::min<int64_t>(y0 + strip - 1, dw.max.y);
            const size_t first = img.data.size();
            img.data.resize(first + size_t(y1 - y0 + 1) * row);
            const Imath::Box2i window(Imath::V2i(dw.min.x, int(y0)), Imath::V2i(dw.max.x, int(y1)));
            Imf::FrameBuffer fb;
            for (size_t c = 0; c < names.size(); ++c)
                fb.insert(names[c], Imf::Slice::Make(Imf::FLOAT, img.data.data() + first + c, window, xs, ys));
            file.setFrameBuffer(fb);
            file.readPixels(int(y0), int(y1));
        }
        return img;
    } catch (const Error&) {
        throw;
    } catch (const std::exception& e) {
        throw Error(Status::format_error, fmt::format("{}: cannot read EXR: {}", path, e.what()));
    }
}

void check_image(const std::string& path, int w, int h, int c, size_t size, const char* what) {
    if (w <= 0 || h <= 0 || c <= 0)
        throw Error(Status::invalid_argument, fmt::format("{}: cannot write an empty image ({}x{}x{})", path, w, h, c));
    if (size != size_t(w) * size_t(h) * size_t(c))
        throw Error(Status::invalid_argument,
                    fmt::format("{}: {} image data has {} values, expected {}x{}x{}", path, what, size, w, h, c));
}

}  // namespace

Image8 decode_image8(const uint8_t* data, size_t size, const std::string& source) {
    const FileKind kind = check_image_bytes(data, size, source);
    if (kind == FileKind::exr)
        throw Error(Status::unsupported, fmt::format("{}: EXR holds float data; read it with read_image_float", source));
    Image8 img;
    decode_stb(kind, source, data, size, [&](int w, int h, int c, const uint8_t* p8, const uint16_t* p16) {
        img = Image8(w, h, c);
        const size_t n = img.data.size();
        if (p8) {
            std::memcpy(img.data.data(), p8, n);
        } else {
            // Round to nearest rather than stb's truncating >> 8.
            for (size_t i = 0; i < n; ++i) img.data[i] = uint8_t((uint32_t(p16[i]) * 255u + 32767u) / 65535u);
        }
    });
    return img;
}

ImageF decode_image_float(const uint8_t* data, size_t size, const std::string& source) {
    const FileKind kind = check_image_bytes(data, size, source);
    if (kind == FileKind::exr) return decode_exr(data, size, source);
    ImageF img;
    decode_stb(kind, source, data, size, [&](int w, int h, int c, const uint8_t* p8, const uint16_t* p16) {
        img = ImageF(w, h, c);
        const size_t n = img.data.size();
        if (p8) {
            for (size_t i = 0; i < n; ++i) img.data[i] = float(p8[i]) / 255.0f;
        } else {
            for (size_t i = 0; i < n; ++i) img.data[i] = float(p16[i]);  // 16-bit keeps its integer value
        }
    });
    return img;
}

Image8 read_image8(const std::string& path) {
    const std::vector<uint8_t> bytes = read_file_bytes(path);
    return decode_image8(bytes.data(), bytes.size(), path);
}

ImageF read_image_float(const std::string& path) {
    const std::vector<uint8_t> bytes = read_file_bytes(path);
    return decode_image_float(bytes.data(), bytes.size(), path);
}

namespace {

void append_to_vector(void* ctx, void* data, int size) {
    auto* out = static_cast<std::vector<uint8_t>*>(ctx);
    const auto* p = static_cast<const uint8_t*>(data);
    out->insert(out->end(), p, p + size);
}

void check_8bit_encodable(const Image8& image, const std::string& what, const char* format) {
    check_image(what, image.width, image.height, image.channels, image.data.size(), format);
    if (image.channels > 4)
        throw Error(Status::invalid_argument, fmt::format("{}: {} needs 1 to 4 channels, got {}", what, format, image.channels));
    if (size_t(image.width) * image.channels > size_t(INT_MAX))
        throw Error(Status::invalid_argument, fmt::format("{}: image too wide for {}", what, format));
}

}  // namespace

std::vector<uint8_t> encode_png(const Image8& image, const std::string& what) {
    check_8bit_encodable(image, what, "PNG");
    std::vector<uint8_t> encoded;
    if (!stbi_write_png_to_func(append_to_vector, &encoded, image.width, image.height, image.channels, image.data.data(),
                                image.width * image.channels))
        throw Error(Status::io_error, fmt::format("{}: PNG encoding failed", what));
    return encoded;
}

std::vector<uint8_t> encode_jpeg(const Image8& image, int quality, const std::string& what) {
    check_8bit_encodable(image, what, "JPEG");
    if (image.channels != 1 && image.channels != 3)
        throw Error(Status::invalid_argument, fmt::format("{}: JPEG needs 1 or 3 channels, got {}", what, image.channels));
    if (quality < 1 || quality > 100)
        throw Error(Status::invalid_argument, fmt::format("{}: JPEG quality {} is outside 1..100", what, quality));
    std::vector<uint8_t> encoded;
    if (!stbi_write_jpg_to_func(append_to_vector, &encoded, image.width, image.height, image.channels, image.data.data(), quality))
        throw Error(Status::io_error, fmt::format("{}: JPEG encoding failed", what));
    return encoded;
}

void write_png(const std::string& path, const Image8& image) {
    const std::vector<uint8_t> encoded = encode_png(image, path);
    write_file_atomically(path, encoded.data(), encoded.size());
}

void write_exr(const std::string& path, const ImageF& image) {
    check_image(path, image.width, image.height, image.channels, image.data.size(), "EXR");
    std::vector<std::string> names;
    if (image.channels == 1) {
        names = {"Y"};
    } else if (image.channels == 3) {
        names = {"R", "G", "B"};
    } else {
        for (int c = 0; c < image.channels; ++c) names.push_back(fmt::format("c{:03d}", c));
    }
    write_file_atomically(path, [&](const std::string& temp) {
        try {
            Imf::Header header(image.width, image.height);
            header.compression() = Imf::ZIP_COMPRESSION;  // lossless: floats read back bit-exact
            for (const auto& n : names) header.channels().insert(n, Imf::Channel(Imf::FLOAT));
            Imf::FrameBuffer fb;
            const size_t xs = sizeof(float) * size_t(image.channels), ys = xs * size_t(image.width);
            for (int c = 0; c < image.channels; ++c)
                fb.insert(names[size_t(c)], Imf::Slice(Imf::FLOAT, const_cast<char*>(reinterpret_cast<const char*>(image.data.data() + c)),
                                                        xs, ys));
            Imf::OutputFile file(temp.c_str(), header);
            file.setFrameBuffer(fb);
            file.writePixels(image.height);
        } catch (const Error&) {
            throw;
        } catch (const std::exception& e) {
            throw Error(Status::io_error, fmt::format("{}: cannot write EXR: {}", path, e.what()));
        }
    });
}

Image8 to_image8(const ImageF& image) {
    Image8 out(image.width, image.height, image.channels);
    const size_t n = std::min(out.data.size(), image.data.size());
    parallel_for(n, [&](size_t i, int) {
        const float v = image.data[i];
        // NaN maps to 0; the comparison form keeps it out of the rounding.
        const float c = v > 0.0f ? (v < 1.0f ? v : 1.0f) : 0.0f;
        out.data[i] = uint8_t(std::lround(c * 255.0f));
    }, 65536);
    return out;
}

ImageF to_image_float(const Image8& image) {
    ImageF out(image.width, image.height, image.channels);
    const size_t n = std::min(out.data.size(), image.data.size());
    for (size_t i = 0; i < n; ++i) out.data[i] = float(image.data[i]) * (1.0f / 255.0f);
    return out;
}

namespace {

// One axis of the box filter, tabulated (render/area_resample.h has the exact integer overlaps:
// the weights of one output sum to `src`).
struct AxisTaps {
    std::vector<int> first;     // first source index per output
    std::vector<int> count;     // number of taps per output
    std::vector<int64_t> weight;  // flattened overlaps
    std::vector<size_t> offset;   // start of each output's taps in `weight`
};

AxisTaps axis_taps(int src, int dst) {
    AxisTaps t;
    t.first.resize(size_t(dst));
    t.count.resize(size_t(dst));
    t.offset.resize(size_t(dst));
    for (int o = 0; o < dst; ++o) {
        const int s0 = raster::area_first(o, src, dst), s1 = raster::area_last(o, src, dst);
        t.first[size_t(o)] = s0;
        t.count[size_t(o)] = s1 - s0 + 1;
        t.offset[size_t(o)] = t.weight.size();
        for (int s = s0; s <= s1; ++s) t.weight.push_back(raster::area_overlap(o, s, src, dst));
    }
    return t;
}

template <class T>
void check_resize(const ImageT<T>& image, int new_width, int new_height) {
    if (new_width <= 0 || new_height <= 0 || new_width > 65535 || new_height > 65535)
        throw Error(Status::invalid_argument, fmt::format("resize_area: invalid target size {}x{}", new_width, new_height));
    if (image.width <= 0 || image.height <= 0 || image.channels <= 0 ||
        image.data.size() != image.num_pixels() * size_t(image.channels))
        throw Error(Status::invalid_argument,
                    fmt::format("resize_area: invalid source image {}x{}x{}", image.width, image.height, image.channels));
}

}  // namespace

Image8 resize_area(const Image8& image, int new_width, int new_height) {
    check_resize(image, new_width, new_height);
    if (new_width == image.width && new_height == image.height) return image;
    const int W = image.width, H = image.height, C = image.channels;
    const AxisTaps tx = axis_taps(W, new_width), ty = axis_taps(H, new_height);
    // Horizontal pass keeps numerators (scaled by W); the vertical pass divides once by W*H,
    // so the result is the exactly rounded box average for any ratio.
    std::vector<int64_t> rows(size_t(H) * new_width * C);
    for (int y = 0; y < H; ++y)
        for (int x = 0; x < new_width; ++x)
            for (int c = 0; c < C; ++c) {
                int64_t s = 0;
                const size_t off = tx.offset[size_t(x)];
                for (int k = 0; k < tx.count[size_t(x)]; ++k)
                    s += tx.weight[off + size_t(k)] * image.at(tx.first[size_t(x)] + k, y, c);
                rows[(size_t(y) * new_width + x) * C + c] = s;
            }
    Image8 out(new_width, new_height, C);
    const int64_t den = int64_t(W) * H;
    for (int y = 0; y < new_height; ++y)
        for (int x = 0; x < new_width; ++x)
            for (int c = 0; c < C; ++c) {
                int64_t s = 0;
                const size_t off = ty.offset[size_t(y)];
                for (int k = 0; k < ty.count[size_t(y)]; ++k)
                    s += ty.weight[off + size_t(k)] * rows[(size_t(ty.first[size_t(y)] + k) * new_width + x) * C + c];
                out.at(x, y, c) = uint8_t(std::min<int64_t>(255, (s + den / 2) / den));
            }
    return out;
}

ImageF resize_area(const ImageF& image, int new_width, int new_height) {
    check_resize(image, new_width, new_height);
    if (new_width == image.width && new_height == image.height) return image;
    // The per-pixel box average the supersampled training uses on the CPU and the GPU.
    ImageF out(new_width, new_height, image.channels);
    parallel_for(size_t(new_height), [&](size_t y, int) {
        for (int x = 0; x < new_width; ++x)
            raster::area_average_pixel(image.data.data(), image.width, image.height, image.channels, new_width, new_height, x, int(y),
                                       &out.data[(y * size_t(new_width) + size_t(x)) * size_t(image.channels)]);
    });
    return out;
}

Image8 composite_rgba(const Image8& rgba, float background) {
    if ((rgba.channels != 4 && rgba.channels != 2) || rgba.data.size() != rgba.num_pixels() * size_t(rgba.channels))
        throw Error(Status::invalid_argument,
                    fmt::format("composite_rgba: expected an RGBA or gray+alpha image, got {} channels", rgba.channels));
    const float bg = std::clamp(std::isfinite(background) ? background : 0.0f, 0.0f, 1.0f) * 255.0f;
    Image8 out(rgba.width, rgba.height, 3);
    const size_t n = rgba.num_pixels();
    const int C = rgba.channels;
    for (size_t i = 0; i < n; ++i) {
        const uint8_t* p = &rgba.data[i * size_t(C)];
        const float a = float(p[C - 1]) * (1.0f / 255.0f);
        for (int c = 0; c < 3; ++c) {
            const float v = float(C == 4 ? p[c] : p[0]);
            out.data[i * 3 + size_t(c)] = uint8_t(std::clamp(std::lround(v * a + bg * (1.0f - a)), 0L, 255L));
        }
    }
    return out;
}

}  // namespace langsvr
