// SPDX-License-Identifier: Apache-2.0
// The .lsvr scene file (docs/lsvr-format.md, byte layout in langsvr/langsvr_format.h).
//
// Writing first builds a plan: the two JSON texts, pointers to the scene's arrays, every offset
// and checksum. The plan is then emitted into memory (encode_scene) or straight into the file
// (write_scene_file), so a large scene is never copied. Reading checks the header, the table and
// every section's bounds and checksum before it interprets anything, then checks each count
// against the grid before copying, so no length taken from the file is trusted unchecked.
#include "langsvr/io/lsvr_file.h"

#include <fmt/format.h>

#include <algorithm>
#include <bit>
#include <cerrno>
#include <cmath>
#include <cstddef>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <functional>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>

#include "langsvr/langsvr_format.h"
#include "langsvr/util/checksum.h"
#include "langsvr/util/files.h"

static_assert(std::endian::native == std::endian::little, "the .lsvr code copies little-endian values verbatim");
static_assert(sizeof(LangsvrFileHeader) == LANGSVR_FORMAT_HEADER_SIZE);
static_assert(offsetof(LangsvrFileHeader, version_major) == 8);
static_assert(offsetof(LangsvrFileHeader, version_minor) == 10);
static_assert(offsetof(LangsvrFileHeader, header_size) == 12);
static_assert(offsetof(LangsvrFileHeader, file_size) == 16);
static_assert(offsetof(LangsvrFileHeader, table_offset) == 24);
static_assert(offsetof(LangsvrFileHeader, section_count) == 32);
static_assert(offsetof(LangsvrFileHeader, table_crc32) == 36);
static_assert(offsetof(LangsvrFileHeader, header_crc32) == LANGSVR_FORMAT_HEADER_CRC_OFFSET);
static_assert(offsetof(LangsvrFileHeader, reserved) == 44);
static_assert(sizeof(LangsvrSectionEntry) == LANGSVR_FORMAT_ENTRY_SIZE);
static_assert(offsetof(LangsvrSectionEntry, dtype) == 16);
static_assert(offsetof(LangsvrSectionEntry, crc32) == 20);
static_assert(offsetof(LangsvrSectionEntry, offset) == 24);
static_assert(offsetof(LangsvrSectionEntry, size) == 32);
static_assert(offsetof(LangsvrSectionEntry, count) == 40);
static_assert(offsetof(LangsvrSectionEntry, reserved) == 48);

namespace langsvr {

using json = nlohmann::json;

namespace {

constexpr uint64_t kAlign = LANGSVR_FORMAT_ALIGNMENT;
constexpr uint64_t kHeaderSize = LANGSVR_FORMAT_HEADER_SIZE;
constexpr uint64_t kEntrySize = LANGSVR_FORMAT_ENTRY_SIZE;
constexpr int kMaxJsonDepth = 256;  // nlohmann's dump and copy recurse: bound the nesting
constexpr int64_t kMaxFeatureDim = 1 << 16;
constexpr int64_t kMaxCodecDim = 1 << 24;
constexpr size_t kMaxCodecLayers = 64;  // per autoencoder network

uint64_t align_up(uint64_t x) { return (x + kAlign - 1) / kAlign * kAlign; }

[[noreturn]] void fail(const std::string& source, const std::string& what) {
    throw Error(Status::format_error, source + ": " + what);
}

[[noreturn]] void refuse(const std::string& what) {
    throw Error(Status::invalid_argument, "cannot store scene as .lsvr: " + what);
}

/// Bytes per element: 1 for JSON, 0 for a code this version does not know.
uint64_t element_size(uint32_t dtype) {
    switch (dtype) {
    case LANGSVR_DTYPE_U8: return 1;
    case LANGSVR_DTYPE_U32: return 4;
    case LANGSVR_DTYPE_U64: return 8;
    case LANGSVR_DTYPE_F32: return 4;
    case LANGSVR_DTYPE_F64: return 8;
    case LANGSVR_DTYPE_JSON: return 1;
    default: return 0;
    }
}

/// a * b == count, without overflow.
bool count_is(uint64_t count, uint64_t a, uint64_t b) {
    if (a == 0 || b == 0) return count == 0;
    return count % b == 0 && count / b == a;
}

/// True if the JSON text nests no deeper than `limit` (strings skipped, escapes honoured).
bool json_depth_within(const uint8_t* p, size_t n, int limit) {
    int depth = 0;
    bool in_string = false;
    for (size_t i = 0; i < n; ++i) {
        const uint8_t c = p[i];
        if (in_string) {
            if (c == '\\')
                ++i;
            else if (c == '"')
                in_string = false;
        } else if (c == '"') {
            in_string = true;
        } else if (c == '[' || c == '{') {
            if (++depth > limit) return false;
        } else if (c == ']' || c == '}') {
            --depth;
        }
    }
    return true;
}

// ---- header and table ------------------------------------------------------------------------

/// Checks the first min(size, 64) bytes against the format and the file's real size.
LangsvrFileHeader check_header(const uint8_t* bytes, uint64_t file_size, const std::string& source) {
    constexpr size_t kMagicSize = LANGSVR_FORMAT_MAGIC_SIZE;
    const size_t have = size_t(std::min<uint64_t>(file_size, kHeaderSize));
    if (have > 0 && std::memcmp(bytes, LANGSVR_FORMAT_MAGIC, std::min(have, kMagicSize)) != 0) {
        if (have >= 4 && std::memcmp(bytes, "LSVR", 4) == 0)
            fail(source, "not a .lsvr file (magic bytes altered, e.g. by a text-mode transfer)");
        fail(source, "not a .lsvr file (bad magic bytes)");
    }
    if (have < kHeaderSize)
        fail(source,
             fmt::format("truncated: the file has {} bytes, less than the {}-byte header", file_size, kHeaderSize));
    LangsvrFileHeader h;
    std::memcpy(&h, bytes, sizeof h);
    // The major version decides the layout of everything after it, so it is checked first.
    if (h.version_major != LANGSVR_FORMAT_VERSION_MAJOR)
        throw Error(Status::version_mismatch,
                    fmt::format("{}: written by format version {}.{}, this library reads {}.x", source, h.version_major,
                                h.version_minor, LANGSVR_FORMAT_VERSION_MAJOR));
    LangsvrFileHeader zeroed = h;
    zeroed.header_crc32 = 0;
    if (crc32(&zeroed, sizeof zeroed) != h.header_crc32) fail(source, "file header is corrupt (checksum mismatch)");
    if (h.header_size != kHeaderSize) fail(source, fmt::format("header size {} is not {}", h.header_size, kHeaderSize));
    for (uint8_t b : h.reserved)
        if (b != 0) fail(source, "reserved header bytes are not zero");
    if (h.file_size > file_size)
        fail(source, fmt::format("truncated: the header says {} bytes, the file has {}", h.file_size, file_size));
    if (h.file_size < file_size)
        fail(source,
             fmt::format("the file has {} bytes but its header says {} (trailing data?)", file_size, h.file_size));
    if (h.table_offset % kAlign != 0 || h.table_offset < kHeaderSize || h.table_offset > file_size ||
        h.section_count > (file_size - h.table_offset) / kEntrySize)
        fail(source, fmt::format("section table ({} entries at offset {}) lies outside the file or is misaligned",
                                 h.section_count, h.table_offset));
    return h;
}

std::string tag_of(const LangsvrSectionEntry& e) {
    const void* nul = std::memchr(e.tag, 0, sizeof e.tag);
    const size_t n = nul ? size_t(static_cast<const char*>(nul) - e.tag) : sizeof e.tag;
    return std::string(e.tag, n);
}

/// ASCII 0x21..0x7e, then NUL padding to the end.
bool tag_is_valid(const LangsvrSectionEntry& e) {
    size_t n = 0;
    while (n < sizeof e.tag && e.tag[n] != 0) {
        const auto c = uint8_t(e.tag[n]);
        if (c < 0x21 || c > 0x7e) return false;
        ++n;
    }
    if (n == 0) return false;
    for (size_t i = n; i < sizeof e.tag; ++i)
        if (e.tag[i] != 0) return false;
    return true;
}

/// Checks the table's checksum and each entry against the (already checked) header.
std::vector<LsvrSectionInfo> check_table(const LangsvrFileHeader& h, const uint8_t* table, const std::string& source) {
    const uint64_t table_bytes = uint64_t(h.section_count) * kEntrySize;
    if (crc32(table, size_t(table_bytes)) != h.table_crc32)
        fail(source, "section table is corrupt (checksum mismatch)");
    std::vector<LsvrSectionInfo> out;
    out.reserve(h.section_count);
    for (uint32_t i = 0; i < h.section_count; ++i) {
        LangsvrSectionEntry e;
        std::memcpy(&e, table + i * kEntrySize, sizeof e);
        if (!tag_is_valid(e)) fail(source, fmt::format("section table entry {} has an invalid tag", i));
        LsvrSectionInfo s{tag_of(e), e.dtype, e.offset, e.size, e.count, e.crc32};
        const std::string name = fmt::format("section '{}'", s.tag);
        if (e.reserved != 0) fail(source, name + ": reserved field is not zero");
        if (s.offset % kAlign != 0 || s.offset < kHeaderSize)
            fail(source, fmt::format("{}: offset {} is not a multiple of {} after the header", name, s.offset, kAlign));
        if (s.size > h.file_size || s.offset > h.file_size - s.size)
            fail(source,
                 fmt::format("{} ({} bytes at offset {}) extends past the end of the file", name, s.size, s.offset));
        if (const uint64_t es = element_size(s.dtype); es != 0 && !count_is(s.size, s.count, es))
            fail(source, fmt::format("{}: {} bytes do not hold {} elements of {}", name, s.size, s.count,
                                     lsvr_dtype_name(s.dtype)));
        for (const LsvrSectionInfo& other : out)
            if (other.tag == s.tag) fail(source, name + " appears twice");
        out.push_back(std::move(s));
    }
    // No two byte ranges (sections and the table itself) may overlap; empty sections occupy nothing.
    struct Range {
        uint64_t begin, end;
        const std::string* tag;
    };
    static const std::string table_name = "(section table)";
    std::vector<Range> ranges;
    if (table_bytes) ranges.push_back({h.table_offset, h.table_offset + table_bytes, &table_name});
    for (const LsvrSectionInfo& s : out)
        if (s.size) ranges.push_back({s.offset, s.offset + s.size, &s.tag});
    std::sort(ranges.begin(), ranges.end(), [](const Range& a, const Range& b) { return a.begin < b.begin; });
    for (size_t i = 1; i < ranges.size(); ++i)
        if (ranges[i].begin < ranges[i - 1].end)
            fail(source, fmt::format("sections '{}' and '{}' overlap", *ranges[i - 1].tag, *ranges[i].tag));
    return out;
}

// ---- typed JSON access -----------------------------------------------------------------------

/// Fields of one JSON object; errors name the file, the section and the dotted field path.
class JsonObject {
public:
    JsonObject(const json& j, std::string section, std::string prefix, const std::string& source)
        : m_json(j), m_section(std::move(section)), m_prefix(std::move(prefix)), m_source(source) {
        if (!j.is_object()) {
            if (m_prefix.empty()) fail(m_source, m_section + " must be a JSON object");
            fail(m_source, fmt::format("{}: field '{}' must be a JSON object", m_section,
                                       m_prefix.substr(0, m_prefix.size() - 1)));
        }
    }

    bool has(const char* key) const { return m_json.contains(key); }

    const json& at(const char* key) const {
        const auto it = m_json.find(key);
        if (it == m_json.end()) fail(m_source, fmt::format("{}: field '{}{}' is missing", m_section, m_prefix, key));
        return *it;
    }
    JsonObject object(const char* key) const { return JsonObject(at(key), m_section, m_prefix + key + ".", m_source); }

    double number(const char* key) const { return as_number(at(key), key); }
    double finite(const char* key) const {
        const double v = number(key);
        if (!std::isfinite(v)) bad(key, "must be finite");
        return v;
    }
    double positive(const char* key) const {
        const double v = finite(key);
        if (!(v > 0)) bad(key, "must be positive");
        return v;
    }
    int64_t integer(const char* key, int64_t lo, int64_t hi) const { return as_integer(at(key), key, lo, hi); }
    uint64_t unsigned_integer(const char* key) const {
        const json& v = at(key);
        if (v.is_number_unsigned()) return v.get<uint64_t>();
        if (v.is_number_integer() && v.get<int64_t>() >= 0) return uint64_t(v.get<int64_t>());
        bad(key, "must be a non-negative integer");
    }
    bool boolean(const char* key) const {
        const json& v = at(key);
        if (!v.is_boolean()) bad(key, "must be true or false");
        return v.get<bool>();
    }
    std::string string(const char* key) const {
        const json& v = at(key);
        if (!v.is_string()) bad(key, "must be a string");
        return v.get<std::string>();
    }
    /// An array of exactly `n` finite numbers.
    void finite_array(const char* key, double* out, size_t n) const {
        const json& v = at(key);
        if (!v.is_array() || v.size() != n) bad(key, fmt::format("must be an array of {} numbers", n));
        for (size_t i = 0; i < n; ++i) {
            out[i] = as_number(v[i], key);
            if (!std::isfinite(out[i])) bad(key, "must hold finite numbers");
        }
    }
    Vec3d vec3(const char* key) const {
        double v[3];
        finite_array(key, v, 3);
        return {v[0], v[1], v[2]};
    }
    /// An array of integers in [lo, hi].
    std::vector<int> int_array(const char* key, int64_t lo, int64_t hi) const {
        const json& v = at(key);
        if (!v.is_array()) bad(key, "must be an array");
        std::vector<int> out;
        for (const json& e : v) out.push_back(int(as_integer(e, key, lo, hi)));
        return out;
    }

private:
    [[noreturn]] void bad(const std::string& key, const std::string& what) const {
        fail(m_source, fmt::format("{}: field '{}{}' {}", m_section, m_prefix, key, what));
    }
    double as_number(const json& v, const char* key) const {
        if (!v.is_number()) bad(key, "must be a number");
        return v.get<double>();
    }
    int64_t as_integer(const json& v, const char* key, int64_t lo, int64_t hi) const {
        if (v.is_number_unsigned()) {
            const uint64_t x = v.get<uint64_t>();
            if (hi >= 0 && x <= uint64_t(hi) && (lo <= 0 || x >= uint64_t(lo))) return int64_t(x);
        } else if (v.is_number_integer()) {
            const int64_t x = v.get<int64_t>();
            if (x >= lo && x <= hi) return x;
        }
        bad(key, fmt::format("must be an integer in {}..{}", lo, hi));
    }

    const json& m_json;
    std::string m_section;
    std::string m_prefix;
    const std::string& m_source;
};

json parse_json_section(const uint8_t* data, const LsvrSectionInfo& s, const std::string& source) {
    const uint8_t* p = data + s.offset;
    if (!json_depth_within(p, size_t(s.size), kMaxJsonDepth))
        fail(source, fmt::format("section '{}': JSON nested deeper than {} levels", s.tag, kMaxJsonDepth));
    try {
        return json::parse(p, p + s.size);
    } catch (const json::exception& e) {
        fail(source, fmt::format("section '{}': invalid JSON: {}", s.tag, e.what()));
    }
}

// ---- writing ---------------------------------------------------------------------------------

struct PlannedSection {
    std::string tag;
    uint32_t dtype = 0;
    const void* external = nullptr;  // a scene array, or null for `owned` (the JSON texts)
    std::string owned;
    uint64_t size = 0, count = 0, offset = 0;
    uint32_t crc = 0;
    const uint8_t* bytes() const {
        return static_cast<const uint8_t*>(external ? external : static_cast<const void*>(owned.data()));
    }
};

struct Plan {
    std::vector<PlannedSection> sections;
    LangsvrFileHeader header{};
    std::vector<uint8_t> table;
};

void check_storable(const Scene& scene) {
    const VoxelScene& v = scene.voxels;
    const auto finite3 = [](Vec3d p) { return std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z); };
    if (!finite3(v.grid.center) || !std::isfinite(v.grid.extent) || !(v.grid.extent > 0))
        refuse("the grid's centre and extent must be finite, with a positive extent");
    if (!finite3(v.inside_center) || !std::isfinite(v.inside_extent) || !(v.inside_extent > 0))
        refuse("the inside cube's centre and extent must be finite, with a positive extent");
    if (!std::isfinite(v.background)) refuse("the background value is not finite");
    if (v.active_sh_degree < 0 || v.active_sh_degree > kMaxShDegree)
        refuse(fmt::format("active SH degree {} out of range 0..{}", v.active_sh_degree, kMaxShDegree));
    if (v.fields.feature_dim < 0 || v.fields.feature_dim > kMaxFeatureDim)
        refuse(fmt::format("feature dimension {} out of range 0..{}", v.fields.feature_dim, kMaxFeatureDim));
    for (size_t i = 0; i < v.grid.num_voxels(); ++i)
        if (v.grid.paths[i] >> (3 * kMaxLevel)) refuse(fmt::format("voxel {} has bits above the 48-bit path", i));
    if (scene.language) {
        const FeatureCodec& c = scene.language->codec;
        if (c.input_dim > kMaxCodecDim || c.latent_dim > kMaxCodecDim) refuse("the codec's dimensions are too large");
        for (const Mlp* net : {&c.encoder, &c.decoder}) {
            if (net->layers.size() > kMaxCodecLayers)
                refuse(fmt::format("the codec's networks have more than {} layers", kMaxCodecLayers));
            for (const DenseLayer& layer : net->layers)
                if (layer.in > kMaxCodecDim || layer.out > kMaxCodecDim) refuse("the codec's layers are too wide");
        }
        if (scene.language->text_encoder.dim < 0) refuse("the text encoder's dimension is negative");
    }
    for (size_t i = 0; i < scene.cameras.size(); ++i)
        validate_camera(scene.cameras[i].camera,
                        fmt::format("cannot store scene as .lsvr: camera {} ('{}')", i, scene.cameras[i].name));
}

json meta_json(const Scene& scene) {
    const VoxelScene& v = scene.voxels;
    const auto arr3 = [](Vec3d p) { return json::array({p.x, p.y, p.z}); };
    json meta = json::object();
    meta["format"] = {{"name", "lsvr"}, {"version", {LANGSVR_FORMAT_VERSION_MAJOR, LANGSVR_FORMAT_VERSION_MINOR}}};
    meta["grid"] = {
        {"center", arr3(v.grid.center)},
        {"extent", v.grid.extent},
        {"inside_center", arr3(v.inside_center)},
        {"inside_extent", v.inside_extent},
        {"unbounded", v.unbounded},
        {"background", double(v.background)},
        {"active_sh_degree", v.active_sh_degree},
        {"feature_dim", v.fields.feature_dim},
        {"num_voxels", uint64_t(v.grid.num_voxels())},
        {"num_points", uint64_t(v.grid.num_points())},
    };
    if (scene.language) {
        const SceneLanguage& l = *scene.language;
        json codec = {{"kind", l.codec.kind}, {"input_dim", l.codec.input_dim}, {"latent_dim", l.codec.latent_dim}};
        if (l.codec.kind == "autoencoder") {
            codec["activation"] = "relu";
            codec["encoder_widths"] = l.codec.encoder.widths();
            codec["decoder_widths"] = l.codec.decoder.widths();
        }
        meta["language"] = {
            {"codec", std::move(codec)},
            {"levels", l.levels},
            {"text_encoder",
             {{"kind", l.text_encoder.kind},
              {"model", l.text_encoder.model},
              {"dim", l.text_encoder.dim},
              {"salt", l.text_encoder.salt}}},
        };
        if (!l.modulation.empty())
            meta["language"]["modulation"] = {{"k", l.modulation.k}, {"slots", l.modulation.slots}, {"hidden", l.modulation.hidden}};
    }
    meta["metadata"] = scene.metadata;
    return meta;
}

json cameras_json(const Scene& scene) {
    json out = json::array();
    for (const SceneCamera& sc : scene.cameras) {
        const Camera& c = sc.camera;
        out.push_back({{"name", sc.name},
                       {"split", sc.split},
                       {"width", c.width},
                       {"height", c.height},
                       {"fx", c.fx},
                       {"fy", c.fy},
                       {"cx", c.cx},
                       {"cy", c.cy},
                       {"rotation", c.rotation},
                       {"position", {c.position.x, c.position.y, c.position.z}}});
    }
    return out;
}

/// Dumps JSON as compact UTF-8 and checks that it reads back as the same value (NaN, infinity and
/// invalid UTF-8 in the metadata would otherwise be changed silently).
std::string dump_checked(const json& j, const char* what) {
    std::string text;
    try {
        text = j.dump();
    } catch (const json::exception& e) {
        refuse(fmt::format("{}: {}", what, e.what()));
    }
    const auto* p = reinterpret_cast<const uint8_t*>(text.data());
    if (!json_depth_within(p, text.size(), kMaxJsonDepth))
        refuse(fmt::format("{} nests deeper than {} levels", what, kMaxJsonDepth));
    if (json::parse(text) != j) refuse(fmt::format("{} holds values JSON cannot represent (NaN or infinity)", what));
    return text;
}

Plan make_plan(const Scene& scene) {
    scene.check_invariants();
    check_storable(scene);
    const VoxelScene& v = scene.voxels;
    const Fields& f = v.fields;
    Plan plan;
    auto add_json = [&](const char* tag, std::string text) {
        PlannedSection s;
        s.tag = tag;
        s.dtype = LANGSVR_DTYPE_JSON;
        s.size = s.count = text.size();
        s.owned = std::move(text);
        plan.sections.push_back(std::move(s));
    };
    auto add_array = [&](const char* tag, uint32_t dtype, const auto& vec) {
        PlannedSection s;
        s.tag = tag;
        s.dtype = dtype;
        s.external = vec.data();
        s.count = vec.size();
        s.size = vec.size() * sizeof(vec[0]);
        plan.sections.push_back(std::move(s));
    };
    add_json(LANGSVR_TAG_META, dump_checked(meta_json(scene), "the metadata"));
    add_array(LANGSVR_TAG_GRID_PATHS, LANGSVR_DTYPE_U64, v.grid.paths);
    add_array(LANGSVR_TAG_GRID_LEVELS, LANGSVR_DTYPE_U8, v.grid.levels);
    add_array(LANGSVR_TAG_DENSITY, LANGSVR_DTYPE_F32, f.density);
    add_array(LANGSVR_TAG_SH, LANGSVR_DTYPE_F32, f.sh);
    add_array(LANGSVR_TAG_FEATURE, LANGSVR_DTYPE_F32, f.feature);
    add_array(LANGSVR_TAG_CONFIDENCE, LANGSVR_DTYPE_F32, f.confidence);
    // The autoencoder's layers are copied into one flat array per network (they are small).
    auto add_floats = [&](const char* tag, const std::vector<float>& values) {
        PlannedSection s;
        s.tag = tag;
        s.dtype = LANGSVR_DTYPE_F32;
        s.owned.assign(reinterpret_cast<const char*>(values.data()), values.size() * sizeof(float));
        s.count = values.size();
        s.size = s.owned.size();
        plan.sections.push_back(std::move(s));
    };
    if (scene.language) {
        const FeatureCodec& codec = scene.language->codec;
        if (codec.kind == "autoencoder") {
            add_floats(LANGSVR_TAG_CODEC_ENCODER, codec.encoder.flat_parameters());
            add_floats(LANGSVR_TAG_CODEC_DECODER, codec.decoder.flat_parameters());
        } else {
            add_array(LANGSVR_TAG_CODEC_MEAN, LANGSVR_DTYPE_F32, codec.mean);
            add_array(LANGSVR_TAG_CODEC_BASIS, LANGSVR_DTYPE_F32, codec.basis);
        }
        if (!scene.language->negatives.empty()) add_array(LANGSVR_TAG_NEGATIVES, LANGSVR_DTYPE_F32, scene.language->negatives);
        if (!scene.language->modulation.empty()) {
            // Its eight parameter groups one after another, in FeatureModulation::groups() order.
            std::vector<float> all;
            for (const std::vector<float>* g : scene.language->modulation.groups()) all.insert(all.end(), g->begin(), g->end());
            add_floats(LANGSVR_TAG_MODULATION, all);
        }
    }
    if (!scene.cameras.empty()) add_json(LANGSVR_TAG_CAMERAS, dump_checked(cameras_json(scene), "the cameras"));

    // Sections follow the header in order, each at the next multiple of 64; the table comes last,
    // so a streaming writer needs no sizes in advance.
    uint64_t pos = kHeaderSize;
    plan.table.assign(plan.sections.size() * kEntrySize, 0);
    for (size_t i = 0; i < plan.sections.size(); ++i) {
        PlannedSection& s = plan.sections[i];
        s.offset = align_up(pos);
        pos = s.offset + s.size;
        s.crc = crc32(s.bytes(), size_t(s.size));
        LangsvrSectionEntry e;
        std::memset(&e, 0, sizeof e);
        std::memcpy(e.tag, s.tag.data(), std::min(s.tag.size(), sizeof e.tag));
        e.dtype = s.dtype;
        e.crc32 = s.crc;
        e.offset = s.offset;
        e.size = s.size;
        e.count = s.count;
        std::memcpy(plan.table.data() + i * kEntrySize, &e, sizeof e);
    }
    LangsvrFileHeader& h = plan.header;
    std::memset(&h, 0, sizeof h);
    std::memcpy(h.magic, LANGSVR_FORMAT_MAGIC, LANGSVR_FORMAT_MAGIC_SIZE);
    h.version_major = LANGSVR_FORMAT_VERSION_MAJOR;
    h.version_minor = LANGSVR_FORMAT_VERSION_MINOR;
    h.header_size = uint32_t(kHeaderSize);
    h.table_offset = align_up(pos);
    h.file_size = h.table_offset + plan.table.size();
    h.section_count = uint32_t(plan.sections.size());
    h.table_crc32 = crc32(plan.table.data(), plan.table.size());
    h.header_crc32 = crc32(&h, sizeof h);  // header_crc32 is still zero here
    return plan;
}

/// Emits the planned file through `sink(data, size)`, zero filling up to every offset.
void emit(const Plan& plan, const std::function<void(const void*, size_t)>& sink) {
    static const uint8_t zeros[kAlign] = {};
    uint64_t pos = 0;
    auto pad_to = [&](uint64_t offset) {
        if (offset > pos) sink(zeros, size_t(offset - pos));
        pos = offset;
    };
    sink(&plan.header, sizeof plan.header);
    pos = sizeof plan.header;
    for (const PlannedSection& s : plan.sections) {
        pad_to(s.offset);
        if (s.size) sink(s.bytes(), size_t(s.size));
        pos += s.size;
    }
    pad_to(plan.header.table_offset);
    if (!plan.table.empty()) sink(plan.table.data(), plan.table.size());
}

// ---- file access -----------------------------------------------------------------------------

struct File {
    std::FILE* f = nullptr;
    ~File() {
        if (f) std::fclose(f);
    }
};

uint64_t regular_file_size(const std::string& path) {
    std::error_code ec;
    if (!std::filesystem::is_regular_file(path, ec))
        throw Error(Status::io_error, fmt::format("{}: file not found or not a regular file", path));
    const uintmax_t size = std::filesystem::file_size(path, ec);
    if (ec) throw Error(Status::io_error, fmt::format("{}: cannot read its size: {}", path, ec.message()));
    return uint64_t(size);
}

void open_for_reading(File& file, const std::string& path) {
    file.f = std::fopen(path.c_str(), "rb");
    if (!file.f) throw Error(Status::io_error, fmt::format("{}: cannot open: {}", path, std::strerror(errno)));
}

void read_at(File& file, uint64_t offset, void* out, size_t n, const std::string& path) {
    if (n == 0) return;
    if (fseeko(file.f, off_t(offset), SEEK_SET) != 0 || std::fread(out, 1, n, file.f) != n)
        throw Error(Status::io_error, fmt::format("{}: read failed at byte {}", path, offset));
}

}  // namespace

std::string lsvr_dtype_name(uint32_t dtype) {
    switch (dtype) {
    case LANGSVR_DTYPE_U8: return "u8";
    case LANGSVR_DTYPE_U32: return "u32";
    case LANGSVR_DTYPE_U64: return "u64";
    case LANGSVR_DTYPE_F32: return "f32";
    case LANGSVR_DTYPE_F64: return "f64";
    case LANGSVR_DTYPE_JSON: return "json";
    default: return fmt::format("dtype {}", dtype);
    }
}

std::vector<uint8_t> encode_scene(const Scene& scene) {
    const Plan plan = make_plan(scene);
    std::vector<uint8_t> out(size_t(plan.header.file_size));
    size_t pos = 0;
    emit(plan, [&](const void* data, size_t n) {
        if (n > out.size() - pos) throw Error(Status::internal, "encode_scene: the plan outgrew its file size");
        std::memcpy(out.data() + pos, data, n);
        pos += n;
    });
    if (pos != out.size()) throw Error(Status::internal, "encode_scene: the plan fell short of its file size");
    return out;
}

void write_scene_file(const std::string& path, const Scene& scene) {
    const Plan plan = make_plan(scene);  // an unstorable scene fails before the file system is touched
    write_file_atomically(path, [&](const std::string& temp) {
        File file;
        file.f = std::fopen(temp.c_str(), "wb");
        if (!file.f)
            throw Error(Status::io_error, fmt::format("{}: cannot open for writing: {}", path, std::strerror(errno)));
        emit(plan, [&](const void* data, size_t n) {
            if (std::fwrite(data, 1, n, file.f) != n)
                throw Error(Status::io_error, fmt::format("{}: write failed: {}", path, std::strerror(errno)));
        });
        const int flushed = std::fflush(file.f);
        const int closed = std::fclose(file.f);
        file.f = nullptr;
        if (flushed != 0 || closed != 0)
            throw Error(Status::io_error, fmt::format("{}: write failed (disk full?)", path));
    });
}

Scene decode_scene(const uint8_t* data, size_t size, const std::string& source) {
    static const uint8_t empty = 0;
    if (!data) data = &empty;  // size is then 0 too; keeps memcmp and pointer arithmetic defined
    const LangsvrFileHeader h = check_header(data, size, source);
    const std::vector<LsvrSectionInfo> sections = check_table(h, data + h.table_offset, source);
    // Every checksum is verified, unknown sections' too: corruption anywhere is reported.
    for (const LsvrSectionInfo& s : sections)
        if (crc32(data + s.offset, size_t(s.size)) != s.crc32)
            fail(source, fmt::format("section '{}' is corrupt (checksum mismatch)", s.tag));

    auto find = [&](const char* tag, uint32_t dtype, bool required) -> const LsvrSectionInfo* {
        for (const LsvrSectionInfo& s : sections) {
            if (s.tag != tag) continue;
            if (s.dtype != dtype)
                fail(source, fmt::format("section '{}' has dtype {}, expected {}", tag, lsvr_dtype_name(s.dtype),
                                         lsvr_dtype_name(dtype)));
            return &s;
        }
        if (required) fail(source, fmt::format("required section '{}' is missing", tag));
        return nullptr;
    };
    auto expect_count = [&](const LsvrSectionInfo& s, uint64_t a, uint64_t b, const std::string& shape) {
        if (!count_is(s.count, a, b))
            fail(source, fmt::format("section '{}' holds {} values, expected {}", s.tag, s.count, shape));
    };
    auto copy = [&](const LsvrSectionInfo* s, auto& out) {
        out.resize(s ? size_t(s->count) : 0);
        if (s && s->size) std::memcpy(out.data(), data + s->offset, size_t(s->size));
    };

    Scene scene;
    VoxelScene& v = scene.voxels;
    try {
        // ---- meta
        const json meta_doc = parse_json_section(data, *find(LANGSVR_TAG_META, LANGSVR_DTYPE_JSON, true), source);
        const JsonObject meta(meta_doc, "meta", "", source);
        const JsonObject format = meta.object("format");
        if (format.string("name") != "lsvr") fail(source, "meta: field 'format.name' is not \"lsvr\"");
        const std::vector<int> version = format.int_array("version", 0, 65535);
        if (version.size() != 2 || version[0] != h.version_major)
            fail(source, fmt::format("meta: field 'format.version' disagrees with the header's version {}.{}",
                                     h.version_major, h.version_minor));

        const JsonObject g = meta.object("grid");
        v.grid.center = g.vec3("center");
        v.grid.extent = g.positive("extent");
        v.inside_center = g.vec3("inside_center");
        v.inside_extent = g.positive("inside_extent");
        v.unbounded = g.boolean("unbounded");
        const double background = g.finite("background");
        if (!(std::abs(background) <= double(std::numeric_limits<float>::max())))
            fail(source, "meta: field 'grid.background' is outside the float range");
        v.background = float(background);
        v.active_sh_degree = int(g.integer("active_sh_degree", 0, kMaxShDegree));
        v.fields.feature_dim = int(g.integer("feature_dim", 0, kMaxFeatureDim));
        const uint64_t n = g.unsigned_integer("num_voxels");
        const uint64_t m = g.unsigned_integer("num_points");

        // ---- grid: counts first, so nothing is allocated from an unchecked number
        const LsvrSectionInfo* paths_s = find(LANGSVR_TAG_GRID_PATHS, LANGSVR_DTYPE_U64, true);
        const LsvrSectionInfo* levels_s = find(LANGSVR_TAG_GRID_LEVELS, LANGSVR_DTYPE_U8, true);
        const LsvrSectionInfo* density_s = find(LANGSVR_TAG_DENSITY, LANGSVR_DTYPE_F32, true);
        const LsvrSectionInfo* sh_s = find(LANGSVR_TAG_SH, LANGSVR_DTYPE_F32, true);
        const uint64_t fd = uint64_t(v.fields.feature_dim);
        const LsvrSectionInfo* feature_s = find(LANGSVR_TAG_FEATURE, LANGSVR_DTYPE_F32, n != 0 && fd != 0);
        const LsvrSectionInfo* confidence_s = find(LANGSVR_TAG_CONFIDENCE, LANGSVR_DTYPE_F32, true);
        expect_count(*paths_s, n, 1, fmt::format("{} (num_voxels)", n));
        expect_count(*levels_s, n, 1, fmt::format("{} (num_voxels)", n));
        expect_count(*density_s, m, 1, fmt::format("{} (num_points)", m));
        expect_count(*sh_s, n, uint64_t(kShCoefficients) * 3, fmt::format("{} x {} x 3", n, kShCoefficients));
        if (feature_s) expect_count(*feature_s, n, fd, fmt::format("{} x {} (feature_dim)", n, fd));
        expect_count(*confidence_s, n, 1, fmt::format("{} (num_voxels)", n));

        std::vector<uint64_t> paths;
        std::vector<uint8_t> levels;
        copy(paths_s, paths);
        copy(levels_s, levels);
        for (size_t i = 0; i < paths.size(); ++i) {
            const int level = levels[i];
            if (level < 1 || level > kMaxLevel)
                fail(source,
                     fmt::format("section 'grid.levels': voxel {} has level {}, outside 1..{}", i, level, kMaxLevel));
            const int shift = 3 * (kMaxLevel - level);
            if (paths[i] >> (3 * kMaxLevel))
                fail(source, fmt::format("section 'grid.paths': voxel {} has bits set above the 48-bit path", i));
            if (shift > 0 && (paths[i] & ((uint64_t(1) << shift) - 1)) != 0)
                fail(source, fmt::format("section 'grid.paths': voxel {} has bits set below its level {}", i, level));
            if (i > 0) {
                if (paths[i] <= paths[i - 1])
                    fail(source,
                         fmt::format("section 'grid.paths': voxel {} is out of order (paths must increase)", i));
                const uint64_t end = paths[i - 1] + (uint64_t(1) << (3 * (kMaxLevel - levels[i - 1])));
                if (paths[i] < end)
                    fail(source, fmt::format("section 'grid.paths': voxels {} and {} overlap", i - 1, i));
            }
        }
        std::vector<uint32_t> order;
        v.grid.assign(std::move(paths), std::move(levels), &order);
        for (size_t i = 0; i < order.size(); ++i)
            if (order[i] != i) fail(source, "voxels are not stored in sorted order");
        if (v.grid.num_points() != m)
            fail(source, fmt::format("meta: field 'grid.num_points' is {}, but the voxels have {} corner points", m,
                                     v.grid.num_points()));
        copy(density_s, v.fields.density);
        copy(sh_s, v.fields.sh);
        copy(feature_s, v.fields.feature);
        copy(confidence_s, v.fields.confidence);

        // ---- language
        if (meta.has("language")) {
            const JsonObject lang = meta.object("language");
            SceneLanguage l;
            const JsonObject codec = lang.object("codec");
            l.codec.kind = codec.string("kind");
            l.codec.input_dim = int(codec.integer("input_dim", 0, kMaxCodecDim));
            l.codec.latent_dim = int(codec.integer("latent_dim", 0, kMaxCodecDim));
            l.levels = lang.int_array("levels", 1, 3);
            const JsonObject te = lang.object("text_encoder");
            l.text_encoder.kind = te.string("kind");
            l.text_encoder.model = te.string("model");
            l.text_encoder.dim = int(te.integer("dim", 0, std::numeric_limits<int>::max()));
            l.text_encoder.salt = te.unsigned_integer("salt");
            const auto in = uint64_t(l.codec.input_dim), lat = uint64_t(l.codec.latent_dim);
            if (l.codec.kind == "autoencoder") {
                if (codec.has("activation") && codec.string("activation") != "relu")
                    fail(source, fmt::format("meta: field 'language.codec.activation' is '{}', this library knows 'relu'",
                                             codec.string("activation")));
                // One network: widths from meta (first and last must be the codec's), then its
                // section's count checked against them before anything is copied.
                auto network = [&](const char* field, const char* tag, int first, int last) {
                    const std::vector<int> widths = codec.int_array(field, 1, kMaxCodecDim);
                    if (widths.size() < 2 || widths.size() > kMaxCodecLayers + 1)
                        fail(source, fmt::format("meta: field 'language.codec.{}' must list 2..{} widths, it has {}",
                                                 field, kMaxCodecLayers + 1, widths.size()));
                    if (widths.front() != first || widths.back() != last)
                        fail(source, fmt::format("meta: field 'language.codec.{}' runs {} -> {}, expected {} -> {}",
                                                 field, widths.front(), widths.back(), first, last));
                    uint64_t params = 0;  // widths <= 2^24, at most 65 of them: no overflow
                    for (size_t i = 0; i + 1 < widths.size(); ++i)
                        params += uint64_t(widths[i]) * uint64_t(widths[i + 1]) + uint64_t(widths[i + 1]);
                    std::string shape;
                    for (int w : widths) shape += (shape.empty() ? "" : "-") + std::to_string(w);
                    const LsvrSectionInfo* s = find(tag, LANGSVR_DTYPE_F32, true);
                    expect_count(*s, params, 1, fmt::format("{} (weights and biases of the layers {} in {})", params,
                                                            shape, field));
                    std::vector<float> values;
                    copy(s, values);
                    return Mlp::from_flat(widths, values.data());
                };
                l.codec.encoder = network("encoder_widths", LANGSVR_TAG_CODEC_ENCODER, int(in), int(lat));
                l.codec.decoder = network("decoder_widths", LANGSVR_TAG_CODEC_DECODER, int(lat), int(in));
            } else {
                const LsvrSectionInfo* mean_s = find(LANGSVR_TAG_CODEC_MEAN, LANGSVR_DTYPE_F32, true);
                const LsvrSectionInfo* basis_s = find(LANGSVR_TAG_CODEC_BASIS, LANGSVR_DTYPE_F32, true);
                expect_count(*mean_s, in, 1, fmt::format("{} (codec input_dim)", in));
                expect_count(*basis_s, lat, in, fmt::format("{} x {} (codec latent_dim x input_dim)", lat, in));
                copy(mean_s, l.codec.mean);
                copy(basis_s, l.codec.basis);
            }
            if (const LsvrSectionInfo* neg_s = find(LANGSVR_TAG_NEGATIVES, LANGSVR_DTYPE_F32, false)) {
                expect_count(*neg_s, 4, in, fmt::format("4 x {} (canonical negatives x codec input_dim)", in));
                copy(neg_s, l.negatives);
            }
            if (lang.has("modulation")) {
                const JsonObject m = lang.object("modulation");
                const int k = int(m.integer("k", 1, kModulationMaxDim)), slots = int(m.integer("slots", 1, kModulationMaxDim));
                const int hidden = int(m.integer("hidden", 1, kModulationMaxHidden));
                if (k != l.codec.latent_dim)
                    fail(source, fmt::format("meta: field 'language.modulation.k' is {}, the codec's latent_dim {}", k, l.codec.latent_dim));
                l.modulation.init(k, slots, hidden, 0);  // sizes; the values come from the section
                size_t total = 0;
                for (const std::vector<float>* g : l.modulation.groups()) total += g->size();
                const LsvrSectionInfo* s = find(LANGSVR_TAG_MODULATION, LANGSVR_DTYPE_F32, true);
                expect_count(*s, total, 1, fmt::format("{} (the feature modulation's parameters for k = {}, {} slots, hidden {})", total,
                                                       k, slots, hidden));
                std::vector<float> values;
                copy(s, values);
                size_t at = 0;
                for (std::vector<float>* g : l.modulation.groups()) {
                    std::copy(values.begin() + std::ptrdiff_t(at), values.begin() + std::ptrdiff_t(at + g->size()), g->begin());
                    at += g->size();
                }
                try {
                    l.modulation.check();
                } catch (const Error& e) {
                    fail(source, fmt::format("section '{}': {}", LANGSVR_TAG_MODULATION, e.what()));
                }
            }
            scene.language = std::move(l);
        }

        // ---- cameras
        if (const LsvrSectionInfo* cams_s = find(LANGSVR_TAG_CAMERAS, LANGSVR_DTYPE_JSON, false)) {
            const json cams = parse_json_section(data, *cams_s, source);
            if (!cams.is_array()) fail(source, "section 'cameras' must hold a JSON array");
            for (size_t i = 0; i < cams.size(); ++i) {
                const JsonObject c(cams[i], fmt::format("section 'cameras': camera {}", i), "", source);
                SceneCamera sc;
                sc.name = c.string("name");
                sc.split = c.string("split");
                Camera& cam = sc.camera;
                cam.width = int(c.integer("width", 1, 65535));
                cam.height = int(c.integer("height", 1, 65535));
                cam.fx = c.finite("fx");
                cam.fy = c.finite("fy");
                cam.cx = c.finite("cx");
                cam.cy = c.finite("cy");
                c.finite_array("rotation", cam.rotation.data(), 9);
                cam.position = c.vec3("position");
                try {
                    validate_camera(cam, fmt::format("{}: section 'cameras': camera {} ('{}')", source, i, sc.name));
                } catch (const Error& e) {
                    throw Error(Status::format_error, e.what());
                }
                scene.cameras.push_back(std::move(sc));
            }
        }

        if (meta.has("metadata")) scene.metadata = meta.at("metadata");
    } catch (const json::exception& e) {
        // The accessors check every type; this only guards against a path they missed.
        fail(source, fmt::format("meta: {}", e.what()));
    }

    try {
        scene.check_invariants();
    } catch (const Error& e) {
        fail(source, e.what());
    }
    return scene;
}

Scene read_scene_file(const std::string& path) {
    // One fread of the known size: faster than a stream iterator on multi-gigabyte scenes.
    const uint64_t size = regular_file_size(path);
    if (size > std::numeric_limits<size_t>::max() / 2)
        throw Error(Status::io_error, fmt::format("{}: file too large to read ({} bytes)", path, size));
    std::vector<uint8_t> bytes(static_cast<size_t>(size));
    File file;
    open_for_reading(file, path);
    read_at(file, 0, bytes.data(), bytes.size(), path);
    return decode_scene(bytes.data(), bytes.size(), path);
}

std::vector<LsvrSectionInfo> list_sections(const std::string& path) {
    const uint64_t size = regular_file_size(path);
    File file;
    open_for_reading(file, path);
    uint8_t head[kHeaderSize] = {};
    read_at(file, 0, head, size_t(std::min<uint64_t>(size, kHeaderSize)), path);
    const LangsvrFileHeader h = check_header(head, size, path);
    std::vector<uint8_t> table(size_t(uint64_t(h.section_count) * kEntrySize));  // bounded by the file size
    read_at(file, h.table_offset, table.data(), table.size(), path);
    return check_table(h, table.data(), path);
}

}  // namespace langsvr
