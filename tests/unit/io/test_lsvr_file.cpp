// SPDX-License-Identifier: Apache-2.0
// The .lsvr scene file: bit-exact round trips, the byte layout against an independent writer
// built from langsvr_format.h alone, and refusal of truncated, corrupt or malformed files.
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstddef>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "langsvr/io/lsvr_file.h"
#include "langsvr/langsvr_format.h"
#include "langsvr/util/checksum.h"
#include "langsvr/util/files.h"
#include "test_support.h"

namespace langsvr::test {
namespace {

using json = nlohmann::json;
namespace fs = std::filesystem;

// ---- scenes --------------------------------------------------------------------------------

/// Any finite float, from raw bits: denormals, -0, huge values and all.
float random_float(std::mt19937_64& rng) {
    for (;;) {
        const float f = std::bit_cast<float>(uint32_t(rng()));
        if (std::isfinite(f)) return f;
    }
}

double random_double(std::mt19937_64& rng) {
    for (;;) {
        const double d = std::bit_cast<double>(uint64_t(rng()));
        if (std::isfinite(d)) return d;
    }
}

/// Uniform in [lo, hi) from 53 raw bits (std distributions are implementation-defined).
double uniform(std::mt19937_64& rng, double lo, double hi) { return lo + (hi - lo) * double(rng() >> 11) * 0x1p-53; }

void fill(std::vector<float>& v, std::mt19937_64& rng) {
    for (float& x : v) x = random_float(rng);
}

/// A dense level-2 grid with random subdivisions and holes, random fields from raw bits,
/// optionally a language model, cameras and metadata of every JSON kind.
Scene random_scene(uint64_t seed, bool with_language, int num_cameras) {
    std::mt19937_64 rng(seed);
    Scene s;
    VoxelScene& v = s.voxels;
    v.grid = Grid::dense({uniform(rng, -2, 2), uniform(rng, -2, 2), uniform(rng, -2, 2)}, uniform(rng, 0.5, 8), 2);
    const int latent = 3;
    const std::vector<int> levels = {1, 3};
    const int feature_dim = with_language ? latent * int(levels.size()) : int(rng() % 3) * 2;
    reset_fields(v, feature_dim);
    std::vector<uint8_t> mask(v.num_voxels());
    for (auto& m : mask) m = rng() % 5 == 0;
    subdivide_voxels(v, mask);
    std::vector<uint8_t> keep(v.num_voxels());
    for (auto& k : keep) k = rng() % 10 != 0;
    prune_voxels(v, keep);
    fill(v.fields.density, rng);
    fill(v.fields.sh, rng);
    fill(v.fields.feature, rng);
    fill(v.fields.confidence, rng);
    v.active_sh_degree = int(rng() % 4);
    v.unbounded = rng() & 1;
    v.inside_center = {random_double(rng) * 0x1p-1000, uniform(rng, -1, 1), -0.0};
    v.inside_extent = uniform(rng, 0.1, 3);
    v.background = (rng() & 1) ? -1.0f : float(uniform(rng, 0, 1));
    if (with_language) {
        SceneLanguage l;
        l.codec.kind = "pca";
        l.codec.input_dim = 8;
        l.codec.latent_dim = latent;
        l.codec.mean.resize(8);
        l.codec.basis.resize(size_t(latent) * 8);
        fill(l.codec.mean, rng);
        fill(l.codec.basis, rng);
        l.levels = levels;
        l.text_encoder = {"lexicon", "procedural-room/v1", 512, rng()};
        s.language = std::move(l);
    }
    const char* splits[] = {"train", "test", "eval"};
    for (int i = 0; i < num_cameras; ++i) {
        const Vec3d eye{uniform(rng, -3, 3), uniform(rng, -3, 3), uniform(rng, 1, 3)};
        Camera c = Camera::look_at(eye, {0, 0, 0}, {0, 0, 1}, 64 + i, 48, uniform(rng, 0.3, 1.5));
        c.fx = std::abs(random_double(rng)) + 1e-300;
        c.fy = uniform(rng, 10, 1000);
        c.cx = random_double(rng);
        c.cy = 1.0 / 3.0;
        c.position = {random_double(rng), 0.1, -0.0};
        s.cameras.push_back({fmt::format("view_{:03d} ✓", i), splits[i % 3], c});
    }
    s.metadata = {{"source", fmt::format("synthetic seed {}", seed)},
                  {"created_utc", "2024-05-01T12:00:00Z"},
                  {"training_options",
                   {{"iterations", 1000},
                    {"lr", uniform(rng, 0, 1)},
                    {"neg_zero", -0.0},
                    {"denormal", 5e-324},
                    {"huge", std::numeric_limits<uint64_t>::max()},
                    {"negative", -42},
                    {"list", {1, 2.5, "x", nullptr, true}}}},
                  {"unicode", "vóxel ✓ 体素"}};
    return s;
}

/// A small deterministic scene (no libm, no random distributions) behind the fixture file.
Scene tiny_scene() {
    Scene s;
    VoxelScene& v = s.voxels;
    v.grid = Grid::dense({0.25, -0.5, 1.0}, 2.0, 1);
    reset_fields(v, 4);
    std::vector<uint8_t> mask(v.num_voxels(), 0);
    mask[7] = 1;
    subdivide_voxels(v, mask);
    for (size_t i = 0; i < v.fields.density.size(); ++i) v.fields.density[i] = float(i) * 0.25f - 3.0f;
    for (size_t i = 0; i < v.fields.sh.size(); ++i) v.fields.sh[i] = float(int(i % 97) - 48) / 64.0f;
    for (size_t i = 0; i < v.fields.feature.size(); ++i) v.fields.feature[i] = float(int(i % 13) - 6) / 8.0f;
    for (size_t i = 0; i < v.fields.confidence.size(); ++i) v.fields.confidence[i] = float(i) / 16.0f;
    v.active_sh_degree = 2;
    v.inside_center = {0.25, -0.5, 1.0};
    v.inside_extent = 1.5;
    v.background = 1.0f;
    SceneLanguage l;
    l.codec.kind = "pca";
    l.codec.input_dim = 4;
    l.codec.latent_dim = 2;
    l.codec.mean = {0.1f, 0.2f, 0.3f, 0.4f};
    l.codec.basis = {1, 0, 0, 0, 0, 0.6f, 0.8f, 0};
    l.levels = {1, 2};
    l.text_encoder = {"lexicon", "", 512, 12345};
    s.language = std::move(l);
    Camera a;
    a.width = 32;
    a.height = 24;
    a.fx = a.fy = 40.0;
    a.cx = 16.0;
    a.cy = 12.0;
    a.position = {0.25, -0.5, -3.0};
    Camera b = a;
    b.rotation = {0, 0, 1, 1, 0, 0, 0, 1, 0};
    b.position = {-3.0, -0.5, 1.0};
    s.cameras = {{"front", "train", a}, {"side", "test", b}};
    s.metadata = {{"source", "tests/unit/io/test_lsvr_file.cpp tiny_scene()"}, {"library_version", "0.1.0"}};
    return s;
}

template <class T>
void check_same_bytes(const std::vector<T>& a, const std::vector<T>& b, const char* what) {
    INFO(what);
    REQUIRE(a.size() == b.size());
    if (!a.empty()) CHECK(std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0);
}

bool same_bits(double a, double b) { return std::bit_cast<uint64_t>(a) == std::bit_cast<uint64_t>(b); }
bool same_bits(Vec3d a, Vec3d b) { return same_bits(a.x, b.x) && same_bits(a.y, b.y) && same_bits(a.z, b.z); }

void check_same_scene(const Scene& a, const Scene& b) {
    const VoxelScene &va = a.voxels, &vb = b.voxels;
    CHECK(same_bits(va.grid.center, vb.grid.center));
    CHECK(same_bits(va.grid.extent, vb.grid.extent));
    check_same_bytes(va.grid.paths, vb.grid.paths, "paths");
    check_same_bytes(va.grid.levels, vb.grid.levels, "levels");
    check_same_bytes(va.grid.corners, vb.grid.corners, "corners");
    check_same_bytes(va.grid.point_keys, vb.grid.point_keys, "point_keys");
    CHECK(va.fields.feature_dim == vb.fields.feature_dim);
    check_same_bytes(va.fields.density, vb.fields.density, "density");
    check_same_bytes(va.fields.sh, vb.fields.sh, "sh");
    check_same_bytes(va.fields.feature, vb.fields.feature, "feature");
    check_same_bytes(va.fields.confidence, vb.fields.confidence, "confidence");
    CHECK(va.active_sh_degree == vb.active_sh_degree);
    CHECK(va.unbounded == vb.unbounded);
    CHECK(same_bits(va.inside_center, vb.inside_center));
    CHECK(same_bits(va.inside_extent, vb.inside_extent));
    CHECK(std::bit_cast<uint32_t>(va.background) == std::bit_cast<uint32_t>(vb.background));
    REQUIRE(a.language.has_value() == b.language.has_value());
    if (a.language) {
        const SceneLanguage &la = *a.language, &lb = *b.language;
        CHECK(la.codec.kind == lb.codec.kind);
        CHECK(la.codec.input_dim == lb.codec.input_dim);
        CHECK(la.codec.latent_dim == lb.codec.latent_dim);
        check_same_bytes(la.codec.mean, lb.codec.mean, "codec.mean");
        check_same_bytes(la.codec.basis, lb.codec.basis, "codec.basis");
        CHECK(la.codec.encoder.widths() == lb.codec.encoder.widths());
        CHECK(la.codec.decoder.widths() == lb.codec.decoder.widths());
        check_same_bytes(la.codec.encoder.flat_parameters(), lb.codec.encoder.flat_parameters(), "codec.encoder");
        check_same_bytes(la.codec.decoder.flat_parameters(), lb.codec.decoder.flat_parameters(), "codec.decoder");
        CHECK(la.levels == lb.levels);
        CHECK(la.text_encoder.kind == lb.text_encoder.kind);
        CHECK(la.text_encoder.model == lb.text_encoder.model);
        CHECK(la.text_encoder.dim == lb.text_encoder.dim);
        CHECK(la.text_encoder.salt == lb.text_encoder.salt);
    }
    REQUIRE(a.cameras.size() == b.cameras.size());
    for (size_t i = 0; i < a.cameras.size(); ++i) {
        const Camera &ca = a.cameras[i].camera, &cb = b.cameras[i].camera;
        CHECK(a.cameras[i].name == b.cameras[i].name);
        CHECK(a.cameras[i].split == b.cameras[i].split);
        CHECK(ca.width == cb.width);
        CHECK(ca.height == cb.height);
        CHECK(same_bits(ca.fx, cb.fx));
        CHECK(same_bits(ca.fy, cb.fy));
        CHECK(same_bits(ca.cx, cb.cx));
        CHECK(same_bits(ca.cy, cb.cy));
        for (int k = 0; k < 9; ++k) CHECK(same_bits(ca.rotation[k], cb.rotation[k]));
        CHECK(same_bits(ca.position, cb.position));
    }
    CHECK(a.metadata == b.metadata);
}

// ---- an independent writer of the layout, from langsvr_format.h alone ------------------------

struct Part {
    std::string tag;
    uint32_t dtype = 0;
    uint64_t count = 0;
    std::vector<uint8_t> bytes;
};

struct FileParts {
    uint16_t major = LANGSVR_FORMAT_VERSION_MAJOR, minor = LANGSVR_FORMAT_VERSION_MINOR;
    std::vector<Part> parts;

    Part* find(const std::string& tag) {
        for (Part& p : parts)
            if (p.tag == tag) return &p;
        return nullptr;
    }
    void remove(const std::string& tag) {
        parts.erase(std::remove_if(parts.begin(), parts.end(), [&](const Part& p) { return p.tag == tag; }),
                    parts.end());
    }
    json meta() { return json::parse(find("meta")->bytes); }
    void set_json(const std::string& tag, const json& j) { set_text(tag, j.dump()); }
    void set_text(const std::string& tag, const std::string& text) {
        Part* p = find(tag);
        p->bytes.assign(text.begin(), text.end());
        p->count = p->bytes.size();
    }
};

void append(std::vector<uint8_t>& out, const void* data, size_t n) {
    const size_t at = out.size();
    out.resize(at + n);
    if (n) std::memcpy(out.data() + at, data, n);
}

LangsvrFileHeader header_of(const std::vector<uint8_t>& f) {
    LangsvrFileHeader h;
    REQUIRE(f.size() >= sizeof h);
    std::memcpy(&h, f.data(), sizeof h);
    return h;
}

LangsvrSectionEntry entry_of(const std::vector<uint8_t>& f, size_t i) {
    LangsvrSectionEntry e;
    std::memcpy(&e, f.data() + header_of(f).table_offset + i * sizeof e, sizeof e);
    return e;
}

void set_entry(std::vector<uint8_t>& f, size_t i, const LangsvrSectionEntry& e) {
    std::memcpy(f.data() + header_of(f).table_offset + i * sizeof e, &e, sizeof e);
}

/// Recomputes the table and header checksums after a test patched them (not the sections').
void refresh_checksums(std::vector<uint8_t>& f) {
    LangsvrFileHeader h = header_of(f);
    const uint64_t table_bytes = uint64_t(h.section_count) * sizeof(LangsvrSectionEntry);
    if (h.table_offset <= f.size() && table_bytes <= f.size() - h.table_offset)  // a patched count may not fit
        h.table_crc32 = crc32(f.data() + h.table_offset, size_t(table_bytes));
    h.header_crc32 = 0;
    h.header_crc32 = crc32(&h, sizeof h);
    std::memcpy(f.data(), &h, sizeof h);
}

FileParts split_file(const std::vector<uint8_t>& f) {
    const LangsvrFileHeader h = header_of(f);
    FileParts fp;
    fp.major = h.version_major;
    fp.minor = h.version_minor;
    for (uint32_t i = 0; i < h.section_count; ++i) {
        const LangsvrSectionEntry e = entry_of(f, i);
        Part p;
        p.tag = std::string(e.tag, strnlen(e.tag, sizeof e.tag));
        p.dtype = e.dtype;
        p.count = e.count;
        p.bytes.assign(f.begin() + ptrdiff_t(e.offset), f.begin() + ptrdiff_t(e.offset + e.size));
        fp.parts.push_back(std::move(p));
    }
    return fp;
}

/// Writes the parts as the specification describes: sections in order at multiples of 64, zero
/// fill, the table last.
std::vector<uint8_t> assemble(const FileParts& fp) {
    std::vector<uint8_t> out(LANGSVR_FORMAT_HEADER_SIZE, 0);
    std::vector<LangsvrSectionEntry> entries;
    auto pad = [&] { out.resize((out.size() + 63) / 64 * 64, 0); };
    for (const Part& p : fp.parts) {
        pad();
        LangsvrSectionEntry e;
        std::memset(&e, 0, sizeof e);
        std::memcpy(e.tag, p.tag.data(), std::min(p.tag.size(), sizeof e.tag));
        e.dtype = p.dtype;
        e.crc32 = crc32(p.bytes.data(), p.bytes.size());
        e.offset = out.size();
        e.size = p.bytes.size();
        e.count = p.count;
        append(out, p.bytes.data(), p.bytes.size());
        entries.push_back(e);
    }
    pad();
    LangsvrFileHeader h;
    std::memset(&h, 0, sizeof h);
    std::memcpy(h.magic, LANGSVR_FORMAT_MAGIC, LANGSVR_FORMAT_MAGIC_SIZE);
    h.version_major = fp.major;
    h.version_minor = fp.minor;
    h.header_size = LANGSVR_FORMAT_HEADER_SIZE;
    h.table_offset = out.size();
    h.section_count = uint32_t(entries.size());
    append(out, entries.data(), entries.size() * sizeof(LangsvrSectionEntry));
    h.table_crc32 = crc32(out.data() + h.table_offset, entries.size() * sizeof(LangsvrSectionEntry));
    h.file_size = out.size();
    h.header_crc32 = crc32(&h, sizeof h);
    std::memcpy(out.data(), &h, sizeof h);
    return out;
}

// ---- error checks --------------------------------------------------------------------------

const std::string kSource = "some/folder/scene.lsvr";

Scene decode(const std::vector<uint8_t>& f, size_t size = size_t(-1)) {
    return decode_scene(f.data(), std::min(size, f.size()), kSource);
}

/// Checks that decoding throws `status` with a message that starts with the source and contains `fragment`.
void check_refused(const std::vector<uint8_t>& f, const std::string& fragment, Status status = Status::format_error) {
    INFO("expected: " << fragment);
    try {
        (void)decode(f);
        FAIL("decoding succeeded");
    } catch (const Error& e) {
        INFO("message: " << std::string(e.what()));
        CHECK(e.status() == status);
        CHECK(std::string(e.what()).rfind(kSource + ": ", 0) == 0);
        CHECK(std::string(e.what()).find(fragment) != std::string::npos);
    }
}

std::vector<uint8_t> read_bytes(const std::string& path) { return read_file_bytes(path); }

uint32_t reference_crc32(const uint8_t* p, size_t n) {
    uint32_t c = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; ++i) {
        c ^= p[i];
        for (int k = 0; k < 8; ++k) c = (c & 1) ? (c >> 1) ^ 0xEDB88320u : c >> 1;
    }
    return ~c;
}

// Named *.golden because .gitignore excludes *.lsvr.
const std::string kFixture = std::string(LANGSVR_TEST_DATA_DIR) + "/lsvr/tiny-v1.0.lsvr.golden";

}  // namespace

// ---- tests ---------------------------------------------------------------------------------

TEST_CASE("lsvr crc32: test vector, incremental form, any alignment") {
    CHECK(crc32("123456789", 9) == 0xCBF43926u);
    CHECK(crc32(nullptr, 0) == 0u);
    CHECK(crc32("a", 1) == 0xE8B7BE43u);
    std::mt19937_64 rng(7);
    std::vector<uint8_t> buf(1000);
    for (auto& b : buf) b = uint8_t(rng());
    const uint32_t whole = crc32(buf.data(), buf.size());
    CHECK(whole == reference_crc32(buf.data(), buf.size()));
    for (size_t split = 0; split <= buf.size(); ++split) {
        Crc32 c;
        c.update(buf.data(), split);
        c.update(buf.data() + split, buf.size() - split);
        REQUIRE(c.value() == whole);
        REQUIRE(crc32_update(crc32(buf.data(), split), buf.data() + split, buf.size() - split) == whole);
    }
    for (size_t start = 0; start < 16; ++start)
        for (size_t n = 0; n < 40; ++n) REQUIRE(crc32(buf.data() + start, n) == reference_crc32(buf.data() + start, n));
}

TEST_CASE("lsvr format header: the C structs have the documented layout") {
    CHECK(sizeof(LangsvrFileHeader) == 64);
    CHECK(sizeof(LangsvrSectionEntry) == 56);
    CHECK(offsetof(LangsvrFileHeader, version_major) == 8);
    CHECK(offsetof(LangsvrFileHeader, version_minor) == 10);
    CHECK(offsetof(LangsvrFileHeader, header_size) == 12);
    CHECK(offsetof(LangsvrFileHeader, file_size) == 16);
    CHECK(offsetof(LangsvrFileHeader, table_offset) == 24);
    CHECK(offsetof(LangsvrFileHeader, section_count) == 32);
    CHECK(offsetof(LangsvrFileHeader, table_crc32) == 36);
    CHECK(offsetof(LangsvrFileHeader, header_crc32) == 40);
    CHECK(offsetof(LangsvrFileHeader, reserved) == 44);
    CHECK(offsetof(LangsvrSectionEntry, dtype) == 16);
    CHECK(offsetof(LangsvrSectionEntry, crc32) == 20);
    CHECK(offsetof(LangsvrSectionEntry, offset) == 24);
    CHECK(offsetof(LangsvrSectionEntry, size) == 32);
    CHECK(offsetof(LangsvrSectionEntry, count) == 40);
    CHECK(offsetof(LangsvrSectionEntry, reserved) == 48);
    const uint8_t magic[8] = {'L', 'S', 'V', 'R', 0x0d, 0x0a, 0x1a, 0x0a};
    CHECK(std::memcmp(LANGSVR_FORMAT_MAGIC, magic, 8) == 0);
}

TEST_CASE("lsvr round trip: random scenes are stored bit for bit") {
    TempDir dir;
    for (uint64_t seed = 1; seed <= 6; ++seed) {
        const bool language = seed % 2 == 0;
        const int cameras = seed % 3 == 0 ? 0 : int(seed);
        CAPTURE(seed);
        const Scene scene = random_scene(seed, language, cameras);
        const std::vector<uint8_t> bytes = encode_scene(scene);
        const Scene back = decode(bytes);
        check_same_scene(scene, back);
        // Re-encoding what was read reproduces the file byte for byte.
        const std::vector<uint8_t> again = encode_scene(back);
        CHECK(again == bytes);
        // Through the file system: the same bytes.
        const std::string path = dir.file(fmt::format("scene{}.lsvr", seed));
        write_scene_file(path, scene);
        CHECK(read_bytes(path) == bytes);
        check_same_scene(scene, read_scene_file(path));
    }
}

TEST_CASE("lsvr round trip: empty and feature-less scenes") {
    Scene empty;
    empty.voxels.fields.feature_dim = 0;
    const Scene back = decode(encode_scene(empty));
    check_same_scene(empty, back);
    CHECK(back.voxels.num_voxels() == 0);

    Scene plain = random_scene(11, false, 0);
    plain.metadata = json::object();
    check_same_scene(plain, decode(encode_scene(plain)));
}

TEST_CASE("lsvr layout: header fields, 64-byte alignment, table last, list_sections") {
    const Scene scene = random_scene(3, true, 2);
    const std::vector<uint8_t> f = encode_scene(scene);
    const LangsvrFileHeader h = header_of(f);
    CHECK(std::memcmp(h.magic, LANGSVR_FORMAT_MAGIC, 8) == 0);
    CHECK(h.version_major == 1);
    CHECK(h.version_minor == 0);
    CHECK(h.header_size == 64);
    CHECK(h.file_size == f.size());
    CHECK(h.table_offset % 64 == 0);
    CHECK(h.table_offset + h.section_count * 56ull == f.size());
    for (uint8_t b : h.reserved) CHECK(b == 0);

    TempDir dir;
    const std::string path = dir.file("scene.lsvr");
    write_scene_file(path, scene);
    const std::vector<LsvrSectionInfo> sections = list_sections(path);
    const std::vector<std::string> expected_tags = {"meta",    "grid.paths", "grid.levels", "density",     "sh",
                                                    "feature", "confidence", "codec.mean",  "codec.basis", "cameras"};
    REQUIRE(sections.size() == expected_tags.size());
    const size_t n = scene.voxels.num_voxels(), m = scene.voxels.grid.num_points();
    const size_t fd = size_t(scene.voxels.fields.feature_dim);
    const std::vector<std::pair<uint32_t, uint64_t>> expected = {{LANGSVR_DTYPE_JSON, sections[0].size},
                                                                 {LANGSVR_DTYPE_U64, n},
                                                                 {LANGSVR_DTYPE_U8, n},
                                                                 {LANGSVR_DTYPE_F32, m},
                                                                 {LANGSVR_DTYPE_F32, n * 48},
                                                                 {LANGSVR_DTYPE_F32, n * fd},
                                                                 {LANGSVR_DTYPE_F32, n},
                                                                 {LANGSVR_DTYPE_F32, 8},
                                                                 {LANGSVR_DTYPE_F32, 3 * 8},
                                                                 {LANGSVR_DTYPE_JSON, sections[9].size}};
    uint64_t end = 64;
    for (size_t i = 0; i < sections.size(); ++i) {
        const LsvrSectionInfo& s = sections[i];
        CAPTURE(s.tag);
        CHECK(s.tag == expected_tags[i]);
        CHECK(s.dtype == expected[i].first);
        CHECK(s.count == expected[i].second);
        CHECK(s.offset % 64 == 0);
        CHECK(s.offset == (end + 63) / 64 * 64);  // packed in order, zero fill only to the next multiple of 64
        for (uint64_t p = end; p < s.offset; ++p) REQUIRE(f[p] == 0);
        CHECK(s.crc32 == crc32(f.data() + s.offset, s.size));
        end = s.offset + s.size;
    }
    CHECK(h.table_offset == (end + 63) / 64 * 64);
    CHECK(lsvr_dtype_name(LANGSVR_DTYPE_F32) == "f32");
    CHECK(lsvr_dtype_name(77) == "dtype 77");

    // The meta section follows the documented schema.
    const json meta = json::parse(f.begin() + ptrdiff_t(sections[0].offset),
                                  f.begin() + ptrdiff_t(sections[0].offset + sections[0].size));
    CHECK(meta["format"] == json({{"name", "lsvr"}, {"version", {1, 0}}}));
    CHECK(meta["grid"]["num_voxels"] == n);
    CHECK(meta["grid"]["num_points"] == m);
    CHECK(meta["grid"]["feature_dim"] == fd);
    CHECK(meta["language"]["codec"]["kind"] == "pca");
    CHECK(meta["language"]["levels"] == json({1, 3}));
    CHECK(meta["metadata"] == scene.metadata);

    // A writer that knows only langsvr_format.h and the specification produces the same bytes.
    CHECK(assemble(split_file(f)) == f);
}

TEST_CASE("lsvr cameras: doubles survive the JSON text bit for bit") {
    std::mt19937_64 rng(99);
    for (int i = 0; i < 20000; ++i) {
        const double d = random_double(rng);
        const double back = json::parse(json(d).dump()).get<double>();
        REQUIRE(std::bit_cast<uint64_t>(back) == std::bit_cast<uint64_t>(d));
    }
    for (double d :
         {0.1, 1.0 / 3.0, -0.0, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, 1e23, 9007199254740993.0})
        CHECK(std::bit_cast<uint64_t>(json::parse(json(d).dump()).get<double>()) == std::bit_cast<uint64_t>(d));
    const Scene scene = random_scene(21, false, 12);
    check_same_scene(scene, decode(encode_scene(scene)));
}

TEST_CASE("lsvr versions: unknown sections are skipped, a newer minor is read, another major is refused") {
    const Scene scene = random_scene(5, true, 2);
    const std::vector<uint8_t> f = encode_scene(scene);

    SUBCASE("unknown sections of any dtype are skipped") {
        FileParts fp = split_file(f);
        fp.parts.insert(fp.parts.begin() + 2, Part{"zz.future", LANGSVR_DTYPE_U8, 5, {1, 2, 3, 4, 5}});
        fp.parts.push_back(Part{"model.weights", LANGSVR_DTYPE_F32, 2, std::vector<uint8_t>(8, 0x3f)});
        fp.parts.push_back(Part{"x.f16", 77, 3, std::vector<uint8_t>(6, 1)});
        fp.parts.push_back(Part{"x.empty", LANGSVR_DTYPE_U32, 0, {}});
        check_same_scene(scene, decode(assemble(fp)));
    }
    SUBCASE("a newer minor version, with new JSON fields, is read") {
        FileParts fp = split_file(f);
        fp.minor = 7;
        json meta = fp.meta();
        meta["format"]["version"] = {1, 7};
        meta["grid"]["future_field"] = "ignored";
        meta["renderer"] = {{"density_scale", 100}};
        fp.set_json("meta", meta);
        check_same_scene(scene, decode(assemble(fp)));
    }
    SUBCASE("another major version is a version mismatch") {
        for (uint16_t major : {uint16_t(2), uint16_t(0), uint16_t(65535)}) {
            FileParts fp = split_file(f);
            fp.major = major;
            fp.minor = 3;
            check_refused(assemble(fp), fmt::format("written by format version {}.3, this library reads 1.x", major),
                          Status::version_mismatch);
        }
    }
    SUBCASE("the JSON version must agree with the header's major") {
        FileParts fp = split_file(f);
        json meta = fp.meta();
        meta["format"]["version"] = {2, 0};
        fp.set_json("meta", meta);
        check_refused(assemble(fp), "format.version");
    }
}

TEST_CASE("lsvr truncation: every prefix is refused, naming the file") {
    const std::vector<uint8_t> f = encode_scene(tiny_scene());
    REQUIRE(f.size() > 4096);
    std::vector<size_t> lengths;
    for (size_t n = 0; n < 4096; ++n) lengths.push_back(n);
    for (size_t n = 4096; n < f.size(); n += 7) lengths.push_back(n);
    lengths.push_back(f.size() - 1);
    for (size_t n : lengths) {
        CAPTURE(n);
        bool threw = false;
        try {
            (void)decode(f, n);
        } catch (const Error& e) {
            threw = true;
            REQUIRE(e.status() == Status::format_error);
            REQUIRE(std::string(e.what()).rfind(kSource + ": ", 0) == 0);
            if (n >= 64) REQUIRE(std::string(e.what()).find("truncated") != std::string::npos);
        }
        REQUIRE(threw);
    }
    // Also when the header has been made to agree with the shorter size: the table or a section
    // then lies outside the file.
    for (size_t n = 64; n < f.size(); n += 3) {
        CAPTURE(n);
        std::vector<uint8_t> cut(f.begin(), f.begin() + ptrdiff_t(n));
        LangsvrFileHeader h = header_of(cut);
        h.file_size = n;
        h.header_crc32 = 0;
        h.header_crc32 = crc32(&h, sizeof h);
        std::memcpy(cut.data(), &h, sizeof h);
        CHECK_THROWS_AS((void)decode(cut), Error);
    }
    // Trailing bytes are refused too.
    std::vector<uint8_t> longer = f;
    longer.push_back(0);
    check_refused(longer, "trailing data");
    // And from disk: the messages carry the path.
    TempDir dir;
    for (size_t n : {size_t(0), size_t(5), size_t(63), size_t(64), size_t(500), f.size() / 2, f.size() - 1}) {
        const std::string path = dir.file(fmt::format("cut{}.lsvr", n));
        write_file(path, std::string(f.begin(), f.begin() + ptrdiff_t(n)));
        LANGSVR_CHECK_ERROR_CONTAINS(read_scene_file(path), path);
        LANGSVR_CHECK_ERROR_CONTAINS(list_sections(path), path);
    }
    LANGSVR_CHECK_ERROR_CONTAINS(read_scene_file(dir.file("absent.lsvr")), "absent.lsvr");
}

TEST_CASE("lsvr corruption: a flipped byte in any section, the header or the table is refused") {
    const Scene scene = tiny_scene();
    const std::vector<uint8_t> f = encode_scene(scene);
    const FileParts fp = split_file(f);
    const LangsvrFileHeader h = header_of(f);
    for (uint32_t i = 0; i < h.section_count; ++i) {
        const LangsvrSectionEntry e = entry_of(f, i);
        const std::string tag(e.tag, strnlen(e.tag, sizeof e.tag));
        CAPTURE(tag);
        REQUIRE(e.size > 0);
        for (uint64_t at : {e.offset, e.offset + e.size / 2, e.offset + e.size - 1}) {
            std::vector<uint8_t> bad = f;
            bad[at] ^= 0x10;
            check_refused(bad, fmt::format("section '{}' is corrupt (checksum mismatch)", tag));
        }
    }
    for (size_t at = 0; at < 64; ++at) {
        CAPTURE(at);
        std::vector<uint8_t> bad = f;
        bad[at] ^= 0x01;
        if (at < 8)
            check_refused(bad, "not a .lsvr file");
        else if (at < 10)
            check_refused(bad, "written by format version", Status::version_mismatch);
        else
            check_refused(bad, "file header is corrupt (checksum mismatch)");
    }
    for (size_t at = h.table_offset; at < f.size(); ++at) {
        std::vector<uint8_t> bad = f;
        bad[at] ^= 0x80;
        check_refused(bad, "section table is corrupt (checksum mismatch)");
    }
    // Random damage anywhere: an Error, or success when only zero fill between sections was hit.
    std::mt19937_64 rng(3);
    for (int trial = 0; trial < 3000; ++trial) {
        std::vector<uint8_t> bad = f;
        const size_t at = size_t(rng() % f.size());
        bad[at] ^= uint8_t(1 + rng() % 255);
        try {
            check_same_scene(scene, decode(bad));
        } catch (const Error& e) {
            CHECK(std::string(e.what()).rfind(kSource + ": ", 0) == 0);
        }
    }
    // Text-mode mangling of the magic (CR LF -> LF).
    std::vector<uint8_t> mangled = f;
    mangled.erase(mangled.begin() + 4);
    check_refused(mangled, "not a .lsvr file");
    check_refused(std::vector<uint8_t>{'P', 'K', 3, 4, 0, 0, 0, 0, 0, 0}, "not a .lsvr file");
}

TEST_CASE("lsvr malformed: structural and semantic problems are refused and named") {
    const Scene scene = random_scene(8, true, 2);
    const std::vector<uint8_t> f = encode_scene(scene);
    const size_t n = scene.voxels.num_voxels();
    auto with = [&](const std::function<void(FileParts&)>& edit) {
        FileParts fp = split_file(f);
        edit(fp);
        return assemble(fp);
    };
    auto with_meta = [&](const std::function<void(json&)>& edit) {
        return with([&](FileParts& fp) {
            json meta = fp.meta();
            edit(meta);
            fp.set_json("meta", meta);
        });
    };
    auto with_table = [&](size_t index, const std::function<void(LangsvrSectionEntry&)>& edit) {
        std::vector<uint8_t> bad = f;
        LangsvrSectionEntry e = entry_of(bad, index);
        edit(e);
        set_entry(bad, index, e);
        refresh_checksums(bad);
        return bad;
    };

    SUBCASE("sections") {
        for (const char* tag : {"meta", "grid.paths", "grid.levels", "density", "sh", "confidence", "codec.mean",
                                "codec.basis", "feature"})
            check_refused(with([&](FileParts& fp) { fp.remove(tag); }),
                          fmt::format("required section '{}' is missing", tag));
        check_refused(with([](FileParts& fp) { fp.find("density")->dtype = LANGSVR_DTYPE_U32; }),
                      "section 'density' has dtype u32, expected f32");
        check_refused(with([](FileParts& fp) {
                          Part* p = fp.find("sh");
                          p->bytes.resize(p->bytes.size() - 4);
                          p->count -= 1;
                      }),
                      fmt::format("section 'sh' holds {} values, expected {} x 16 x 3", n * 48 - 1, n));
        check_refused(with([](FileParts& fp) { fp.find("sh")->count += 1; }), "section 'sh': ");
        check_refused(with([](FileParts& fp) { fp.find("confidence")->count = uint64_t(1) << 62; }), "do not hold");
        check_refused(with([](FileParts& fp) { fp.parts.push_back(fp.parts[1]); }),
                      "section 'grid.paths' appears twice");
        check_refused(with([](FileParts& fp) {
                          fp.parts.push_back(Part{"bad tag", LANGSVR_DTYPE_U8, 0, {}});
                      }),
                      "invalid tag");
        check_refused(with([](FileParts& fp) {
                          fp.parts.push_back(Part{"", LANGSVR_DTYPE_U8, 0, {}});
                      }),
                      "invalid tag");
        check_refused(with_table(3, [](LangsvrSectionEntry& e) { e.offset += 8; }), "is not a multiple of 64");
        check_refused(with_table(3, [](LangsvrSectionEntry& e) { e.offset = 0; }), "is not a multiple of 64");
        check_refused(with_table(4, [&](LangsvrSectionEntry& e) { e.offset = entry_of(f, 3).offset; }), "overlap");
        check_refused(with_table(2, [&](LangsvrSectionEntry& e) { e.offset = header_of(f).table_offset; }), "overlap");
        check_refused(with_table(4, [](LangsvrSectionEntry& e) { e.size = ~uint64_t(0) - 7; }), "extends past the end");
        check_refused(with_table(4, [](LangsvrSectionEntry& e) { e.offset = ~uint64_t(0) - 63; }),
                      "extends past the end");
        check_refused(with_table(4, [](LangsvrSectionEntry& e) { e.reserved = 1; }), "reserved field is not zero");
        check_refused(with_table(0, [](LangsvrSectionEntry& e) { e.tag[15] = 'x'; }), "invalid tag");
        std::vector<uint8_t> bad = f;
        LangsvrFileHeader h = header_of(bad);
        h.reserved[3] = 1;
        std::memcpy(bad.data(), &h, sizeof h);
        refresh_checksums(bad);
        check_refused(bad, "reserved header bytes are not zero");
        h = header_of(f);
        h.section_count = 1u << 30;
        bad = f;
        std::memcpy(bad.data(), &h, sizeof h);
        refresh_checksums(bad);
        check_refused(bad, "section table");
        h = header_of(f);
        h.header_size = 128;
        bad = f;
        std::memcpy(bad.data(), &h, sizeof h);
        refresh_checksums(bad);
        check_refused(bad, "header size 128");
    }
    SUBCASE("meta JSON") {
        check_refused(with([](FileParts& fp) { fp.set_text("meta", "{\"format\": "); }),
                      "section 'meta': invalid JSON");
        check_refused(with([](FileParts& fp) { fp.set_text("meta", "[1, 2]"); }), "meta must be a JSON object");
        check_refused(with([](FileParts& fp) { fp.set_text("meta", "{\"a\": \"\xff\"}"); }), "invalid JSON");
        check_refused(
            with([](FileParts& fp) { fp.set_text("meta", std::string(100000, '[') + std::string(100000, ']')); }),
            "nested deeper than");
        check_refused(with_meta([](json& m) { m["grid"].erase("extent"); }), "field 'grid.extent' is missing");
        check_refused(with_meta([](json& m) { m.erase("grid"); }), "field 'grid' is missing");
        check_refused(with_meta([](json& m) { m["grid"]["extent"] = "2"; }), "field 'grid.extent' must be a number");
        check_refused(with_meta([](json& m) { m["grid"]["extent"] = -1.0; }), "field 'grid.extent' must be positive");
        check_refused(with_meta([](json& m) {
                          m["grid"]["center"] = {1, 2};
                      }),
                      "field 'grid.center' must be an array of 3");
        check_refused(with_meta([](json& m) { m["grid"]["unbounded"] = 1; }),
                      "field 'grid.unbounded' must be true or false");
        check_refused(with_meta([](json& m) { m["grid"]["active_sh_degree"] = 4; }),
                      "field 'grid.active_sh_degree' must be an integer in 0..3");
        check_refused(with_meta([](json& m) { m["grid"]["active_sh_degree"] = 2.5; }), "grid.active_sh_degree");
        check_refused(with_meta([](json& m) { m["grid"]["feature_dim"] = -1; }), "grid.feature_dim");
        check_refused(with_meta([](json& m) { m["grid"]["background"] = 1e300; }), "outside the float range");
        check_refused(with_meta([](json& m) { m["grid"]["num_voxels"] = m["grid"]["num_voxels"].get<uint64_t>() + 1; }),
                      "section 'grid.paths' holds");
        check_refused(with_meta([](json& m) { m["grid"]["num_points"] = m["grid"]["num_points"].get<uint64_t>() + 1; }),
                      "section 'density' holds");
        check_refused(with_meta([](json& m) { m["grid"]["feature_dim"] = 7; }), "section 'feature' holds");
        check_refused(with_meta([](json& m) { m["format"]["name"] = "other"; }), "format.name");
        check_refused(with_meta([](json& m) { m["language"]["levels"] = {1, 4}; }), "language.levels");
        check_refused(with_meta([](json& m) { m["language"]["codec"]["input_dim"] = 9; }),
                      "section 'codec.mean' holds 8 values");
        check_refused(with_meta([](json& m) { m["language"]["codec"]["kind"] = "mystery"; }), "unknown kind 'mystery'");
        // A PCA file relabelled: the autoencoder's widths are missing.
        check_refused(with_meta([](json& m) { m["language"]["codec"]["kind"] = "autoencoder"; }),
                      "field 'language.codec.encoder_widths' is missing");
        check_refused(with_meta([](json& m) { m["language"]["levels"] = {1}; }), "feature_dim");
        check_refused(with_meta([](json& m) { m["language"]["text_encoder"].erase("salt"); }),
                      "language.text_encoder.salt");
        // JSON has no infinity: a number too large for a double is refused by the parser.
        check_refused(with([](FileParts& fp) {
                          std::string text(fp.find("meta")->bytes.begin(), fp.find("meta")->bytes.end());
                          const size_t at = text.find("\"extent\":") + 9;
                          text.replace(at, text.find(',', at) - at, "1e999");
                          fp.set_text("meta", text);
                      }),
                      "section 'meta': invalid JSON: [json.exception.out_of_range.406] number overflow");
    }
    SUBCASE("grid") {
        // tiny_scene: voxels 0..6 are level-1 octants, 7..14 the children of octant 7.
        const Scene tiny = tiny_scene();
        const std::vector<uint8_t> t = encode_scene(tiny);
        auto edit_tiny = [&](const std::function<void(std::vector<uint64_t>&, std::vector<uint8_t>&)>& edit) {
            FileParts fp = split_file(t);
            std::vector<uint64_t> paths = tiny.voxels.grid.paths;
            std::vector<uint8_t> levels = tiny.voxels.grid.levels;
            edit(paths, levels);
            std::memcpy(fp.find("grid.paths")->bytes.data(), paths.data(), paths.size() * 8);
            std::memcpy(fp.find("grid.levels")->bytes.data(), levels.data(), levels.size());
            return assemble(fp);
        };
        using P = std::vector<uint64_t>&;
        using L = std::vector<uint8_t>&;
        check_refused(edit_tiny([](P, L l) { l[0] = 0; }), "voxel 0 has level 0, outside 1..16");
        check_refused(edit_tiny([](P, L l) { l[1] = 17; }), "voxel 1 has level 17, outside 1..16");
        check_refused(edit_tiny([](P, L l) { l[7] = 1; }), "voxels 7 and 8 overlap");
        check_refused(edit_tiny([](P, L l) { l[14] = 1; }), "voxel 14 has bits set below its level 1");
        check_refused(edit_tiny([](P p, L) { p[0] |= 1; }), "voxel 0 has bits set below its level 1");
        check_refused(edit_tiny([](P p, L) { p[0] |= uint64_t(1) << 50; }), "bits set above the 48-bit path");
        check_refused(edit_tiny([](P p, L) { p[1] = p[0]; }), "voxel 1 is out of order");
        check_refused(edit_tiny([](P p, L) { std::swap(p[3], p[4]); }), "voxel 4 is out of order");
        // A level-16 voxel instead of a level-1 octant: a valid grid, but not the one the
        // density and meta describe.
        check_refused(edit_tiny([](P, L l) { l[0] = 16; }), "grid.num_points");
    }
    SUBCASE("cameras") {
        check_refused(with([](FileParts& fp) { fp.set_text("cameras", "{}"); }),
                      "section 'cameras' must hold a JSON array");
        check_refused(with([](FileParts& fp) { fp.set_text("cameras", "[1]"); }), "camera 0 must be a JSON object");
        auto with_camera = [&](const std::function<void(json&)>& edit) {
            return with([&](FileParts& fp) {
                json cams = json::parse(fp.find("cameras")->bytes);
                edit(cams[1]);
                fp.set_json("cameras", cams);
            });
        };
        check_refused(with_camera([](json& c) { c["rotation"][0] = 2.0; }), "camera 1");
        check_refused(with_camera([](json& c) { c["rotation"].erase(0); }), "field 'rotation' must be an array of 9");
        check_refused(with_camera([](json& c) { c["width"] = 0; }), "field 'width' must be an integer in 1..65535");
        check_refused(with_camera([](json& c) { c["fx"] = -1.0; }), "focal length");
        check_refused(with_camera([](json& c) { c.erase("name"); }), "camera 1: field 'name' is missing");
        check_refused(with([](FileParts& fp) { fp.find("cameras")->dtype = LANGSVR_DTYPE_U8; }),
                      "has dtype u8, expected json");
    }
}

TEST_CASE("lsvr fuzz: damage behind valid checksums gives success or an Error, never a crash") {
    // CRCs stop random damage early; re-assembling and refreshing them sends it through the parsers.
    const std::vector<uint8_t> f = encode_scene(random_scene(12, true, 2));
    const FileParts original = split_file(f);
    std::mt19937_64 rng(12);
    int refused = 0;
    for (int trial = 0; trial < 1500; ++trial) {
        FileParts fp = original;
        Part& p = fp.parts[rng() % fp.parts.size()];
        switch (rng() % 4) {
        case 0:  // a few random bytes
            for (int k = 0; k < 3 && !p.bytes.empty(); ++k) p.bytes[rng() % p.bytes.size()] = uint8_t(rng());
            break;
        case 1:  // a shorter section, with or without a matching count
        {
            const uint64_t es = p.dtype == LANGSVR_DTYPE_U64 ? 8 : p.dtype == LANGSVR_DTYPE_F32 ? 4 : 1;
            p.bytes.resize(rng() % (p.bytes.size() + 1) / es * es);
            if (rng() & 1) p.count = p.bytes.size() / es;
            break;
        }
        case 2: p.count = rng() % 2 ? rng() : p.count + 1; break;
        default: p.dtype = uint32_t(rng() % 8); break;
        }
        std::vector<uint8_t> bad = assemble(fp);
        if (rng() % 3 == 0) {  // and a random table field, with the checksums refreshed
            const size_t i = rng() % fp.parts.size();
            LangsvrSectionEntry e = entry_of(bad, i);
            uint64_t* fields[] = {&e.offset, &e.size, &e.count};
            *fields[rng() % 3] ^= uint64_t(1) << (rng() % 64);
            set_entry(bad, i, e);
            refresh_checksums(bad);
        }
        try {
            (void)decode(bad);
        } catch (const Error& e) {
            ++refused;
            REQUIRE(std::string(e.what()).rfind(kSource + ": ", 0) == 0);
        }
    }
    CHECK(refused > 1000);
}

TEST_CASE("lsvr files: atomic writes, no temporary files, failures keep the old file") {
    TempDir dir;
    const Scene good = tiny_scene();
    const std::string path = dir.file("scene.lsvr");
    write_scene_file(path, good);
    write_scene_file(path, random_scene(4, false, 1));  // overwrite
    write_scene_file(path, good);
    auto listing = [&] {
        std::vector<std::string> names;
        for (const auto& e : fs::directory_iterator(dir.path())) names.push_back(e.path().filename().string());
        std::sort(names.begin(), names.end());
        return names;
    };
    CHECK(listing() == std::vector<std::string>{"scene.lsvr"});
    const std::vector<uint8_t> before = read_bytes(path);

    // Into a missing folder: io_error naming the path, nothing created.
    const std::string missing = dir.file("no/such/folder/scene.lsvr");
    try {
        write_scene_file(missing, good);
        FAIL("write into a missing folder succeeded");
    } catch (const Error& e) {
        CHECK(e.status() == Status::io_error);
        CHECK(std::string(e.what()).find(missing) != std::string::npos);
    }
    // Over an existing file whose temporary name is too long to create (NAME_MAX): the write
    // fails after the file exists, and the file is kept.
    const std::string long_path = dir.file(std::string(245, 'n') + ".lsvr");
    write_file(long_path, std::string(before.begin(), before.end()));  // 250 characters: fine, unlike its temp name
    const std::vector<uint8_t> long_before = read_bytes(long_path);
    CHECK_THROWS_AS(write_scene_file(long_path, random_scene(9, true, 1)), Error);
    CHECK(read_bytes(long_path) == long_before);
    // An unstorable scene fails before the file system is touched.
    Scene broken = good;
    broken.voxels.fields.sh.pop_back();
    CHECK_THROWS_AS(write_scene_file(path, broken), Error);
    CHECK(read_bytes(path) == before);
    CHECK(listing() == std::vector<std::string>{std::string(245, 'n') + ".lsvr", "scene.lsvr"});
    LANGSVR_CHECK_ERROR_CONTAINS(list_sections(dir.file("nothing.lsvr")), "nothing.lsvr");
}

TEST_CASE("lsvr writer: scenes that cannot be stored faithfully are refused") {
    auto check_refuses = [](const Scene& s, Status status, const std::string& fragment) {
        try {
            (void)encode_scene(s);
            FAIL("encoding succeeded");
        } catch (const Error& e) {
            INFO("message: " << std::string(e.what()));
            CHECK(e.status() == status);
            CHECK(std::string(e.what()).find(fragment) != std::string::npos);
        }
    };
    const Scene good = tiny_scene();
    Scene s = good;
    s.voxels.grid.extent = std::numeric_limits<double>::quiet_NaN();
    check_refuses(s, Status::invalid_argument, "extent");
    s = good;
    s.voxels.background = std::numeric_limits<float>::infinity();
    check_refuses(s, Status::invalid_argument, "background");
    s = good;
    s.metadata["loss"] = std::numeric_limits<double>::quiet_NaN();
    check_refuses(s, Status::invalid_argument, "NaN or infinity");
    s = good;
    s.metadata["bytes"] = std::string("\xff\xfe");
    check_refuses(s, Status::invalid_argument, "metadata");
    s = good;
    s.cameras[0].camera.rotation[0] = 3;
    check_refuses(s, Status::invalid_argument, "camera 0 ('front')");
    s = good;
    s.voxels.active_sh_degree = 5;
    check_refuses(s, Status::invalid_argument, "SH degree");
    s = good;
    s.voxels.fields.confidence.push_back(0);
    check_refuses(s, Status::internal, "field sizes");
    s = good;
    s.language->levels.push_back(3);
    check_refuses(s, Status::internal, "feature_dim");
}

TEST_CASE("lsvr scene invariants: fields, codec and levels must agree") {
    Scene s = tiny_scene();
    CHECK_NOTHROW(s.check_invariants());
    auto check_internal = [](const Scene& bad, const std::string& fragment) {
        try {
            bad.check_invariants();
            FAIL("no error");
        } catch (const Error& e) {
            INFO("message: " << std::string(e.what()));
            CHECK(e.status() == Status::internal);
            CHECK(std::string(e.what()).find(fragment) != std::string::npos);
        }
    };
    Scene bad = s;
    bad.language->levels.clear();
    check_internal(bad, "no feature levels");
    bad = s;
    bad.language->levels = {1, 4};
    check_internal(bad, "level 4");
    bad = s;
    bad.language->codec.mean.pop_back();
    check_internal(bad, "codec");
    bad = s;
    bad.voxels.fields.feature_dim = 2;
    bad.voxels.fields.feature.resize(bad.voxels.num_voxels() * 2);
    check_internal(bad, "feature_dim 2");
    bad = s;
    bad.voxels.fields.density.pop_back();
    check_internal(bad, "field sizes");
    bad = s;
    bad.language.reset();
    CHECK_NOTHROW(bad.check_invariants());
}

/// tiny_scene() with an autoencoder codec 4 -> 5 -> 3 -> 2 -> 3 -> 5 -> 4 (biases too), from raw bits.
Scene tiny_autoencoder_scene() {
    Scene s = tiny_scene();
    std::mt19937_64 rng(77);
    auto net = [&](const std::vector<int>& widths) {
        size_t n = 0;
        for (size_t l = 0; l + 1 < widths.size(); ++l) n += size_t(widths[l]) * widths[l + 1] + widths[l + 1];
        std::vector<float> p(n);
        for (float& v : p) v = float(uniform(rng, -1, 1));
        return Mlp::from_flat(widths, p.data());
    };
    s.language->codec = autoencoder_codec(net({4, 5, 3, 2}), net({2, 3, 5, 4}));
    return s;
}

TEST_CASE("lsvr autoencoder codec: bit-exact round trip; damaged or inconsistent decoder sections are refused") {
    const Scene scene = tiny_autoencoder_scene();
    const std::vector<uint8_t> f = encode_scene(scene);
    const Scene back = decode(f);
    check_same_scene(scene, back);
    CHECK(back.language->codec.kind == "autoencoder");
    CHECK(back.language->codec.mean.empty());
    CHECK(encode_scene(back) == f);
    // The decoded scene decodes latents exactly as the original.
    const std::vector<float> z = {0.3f, -0.7f};
    std::vector<float> x0(4), x1(4);
    scene.language->codec.decode(z.data(), x0.data());
    back.language->codec.decode(z.data(), x1.data());
    CHECK(x0 == x1);

    TempDir dir;
    const std::string path = dir.file("ae.lsvr");
    write_scene_file(path, scene);
    check_same_scene(scene, read_scene_file(path));
    std::vector<std::string> tags;
    for (const LsvrSectionInfo& sec : list_sections(path)) tags.push_back(sec.tag);
    CHECK(tags == std::vector<std::string>{"meta", "grid.paths", "grid.levels", "density", "sh", "feature", "confidence",
                                           "codec.encoder", "codec.decoder", "cameras"});
    const FileParts parts = split_file(f);
    const json meta = FileParts(parts).meta();
    CHECK(meta["language"]["codec"] == json({{"kind", "autoencoder"},
                                             {"input_dim", 4},
                                             {"latent_dim", 2},
                                             {"activation", "relu"},
                                             {"encoder_widths", {4, 5, 3, 2}},
                                             {"decoder_widths", {2, 3, 5, 4}}}));
    CHECK(FileParts(parts).find("codec.decoder")->count == 2u * 3 + 3 + 3 * 5 + 5 + 5 * 4 + 4);  // 53
    CHECK(FileParts(parts).find("codec.encoder")->count == 4u * 5 + 5 + 5 * 3 + 3 + 3 * 2 + 2);  // 51

    auto with = [&](const std::function<void(FileParts&)>& edit) {
        FileParts fp = parts;
        edit(fp);
        return assemble(fp);
    };
    auto with_codec = [&](const std::function<void(json&)>& edit) {
        return with([&](FileParts& fp) {
            json m = fp.meta();
            edit(m["language"]["codec"]);
            fp.set_json("meta", m);
        });
    };
    // A flipped byte in the decoder weights.
    for (uint32_t i = 0; i < header_of(f).section_count; ++i) {
        const LangsvrSectionEntry e = entry_of(f, i);
        if (std::string(e.tag) != "codec.decoder") continue;
        std::vector<uint8_t> bad = f;
        bad[e.offset + e.size / 2] ^= 0x04;
        check_refused(bad, "section 'codec.decoder' is corrupt (checksum mismatch)");
    }
    check_refused(with([](FileParts& fp) { fp.remove("codec.decoder"); }), "required section 'codec.decoder' is missing");
    check_refused(with([](FileParts& fp) { fp.remove("codec.encoder"); }), "required section 'codec.encoder' is missing");
    check_refused(with([](FileParts& fp) { fp.find("codec.decoder")->dtype = LANGSVR_DTYPE_U32; }),
                  "section 'codec.decoder' has dtype u32, expected f32");
    check_refused(with([](FileParts& fp) {
                      Part* p = fp.find("codec.decoder");
                      p->bytes.resize(p->bytes.size() - 4);
                      p->count -= 1;
                  }),
                  "section 'codec.decoder' holds 52 values, expected 53 (weights and biases of the layers 2-3-5-4 in decoder_widths)");
    check_refused(with_codec([](json& c) { c["decoder_widths"] = {2, 3, 6, 4}; }), "section 'codec.decoder' holds 53 values, expected 61");
    check_refused(with_codec([](json& c) { c["decoder_widths"] = {3, 5, 4}; }),
                  "field 'language.codec.decoder_widths' runs 3 -> 4, expected 2 -> 4");
    check_refused(with_codec([](json& c) { c["decoder_widths"] = {2}; }), "must list 2..65 widths, it has 1");
    check_refused(with_codec([](json& c) { c["decoder_widths"] = {2, 0, 4}; }), "language.codec.decoder_widths");
    check_refused(with_codec([](json& c) { c["decoder_widths"] = "2-3-5-4"; }), "language.codec.decoder_widths");
    check_refused(with_codec([](json& c) { c.erase("encoder_widths"); }), "field 'language.codec.encoder_widths' is missing");
    check_refused(with_codec([](json& c) { c["activation"] = "tanh"; }), "'language.codec.activation' is 'tanh'");
    check_refused(with_codec([](json& c) { c["latent_dim"] = 3; }), "runs 4 -> 2, expected 4 -> 3");
    // A non-finite weight behind a valid checksum: the codec check names it.
    check_refused(with([](FileParts& fp) {
                      const float nan = std::numeric_limits<float>::quiet_NaN();
                      std::memcpy(fp.find("codec.decoder")->bytes.data() + 4 * 4, &nan, 4);  // a weight of layer 0
                  }),
                  "decoder: layer 0 has a weight that is not finite");
    // An autoencoder file does not need the PCA sections, nor a PCA file the autoencoder's.
    check_refused(with_codec([](json& c) { c["kind"] = "pca"; }), "required section 'codec.mean' is missing");
}

TEST_CASE("lsvr fixture: the committed 1.0 file still decodes and re-encodes byte for byte") {
    const Scene scene = tiny_scene();
    const std::vector<uint8_t> bytes = encode_scene(scene);
    if (std::getenv("LANGSVR_REGENERATE_LSVR_FIXTURE")) {
        write_file_atomically(kFixture, bytes.data(), bytes.size());
        MESSAGE("rewrote " << kFixture);
    }
    REQUIRE(fs::exists(kFixture));
    const std::vector<uint8_t> fixture = read_bytes(kFixture);
    CHECK(fixture.size() < 10 * 1024);
    CHECK(fixture == bytes);
    const Scene back = read_scene_file(kFixture);
    check_same_scene(scene, back);
    CHECK(back.voxels.num_voxels() == 15);
    CHECK(back.voxels.grid.levels.back() == 2);
    CHECK(back.cameras.at(1).name == "side");
    CHECK(back.language->text_encoder.salt == 12345u);
}

}  // namespace langsvr::test
