// SPDX-License-Identifier: Apache-2.0
// Training checkpoints: the scene plus everything the schedule needs to resume exactly.
// Layout: magic "LSVRCKPT", uint32 version, uint64 dataset fingerprint, then length-prefixed
// arrays (see save_checkpoint), then a CRC-free trailer magic "LSVREND!" so a truncated file is
// detected even when a length happens to fit.
#include <fmt/format.h>

#include <cstring>

#include "langsvr/train/trainer.h"
#include "langsvr/util/binary_io.h"
#include "langsvr/util/files.h"

namespace langsvr {

namespace {

constexpr char kMagic[9] = "LSVRCKPT";
constexpr char kTrailer[9] = "LSVREND!";
constexpr uint32_t kVersion = 3;  // 2: Adam states of the feature and confidence fields; 3: feature modulation

/// Identifies the dataset and the options that shape the run, so a checkpoint is never
/// resumed against other data.
uint64_t fingerprint(const Dataset& d, const TrainOptions& o) {
    uint64_t h = 1469598103934665603ull;
    auto mix = [&](uint64_t v) {
        h ^= v;
        h *= 1099511628211ull;
    };
    auto mix_double = [&](double v) {
        uint64_t bits;
        std::memcpy(&bits, &v, sizeof bits);
        mix(bits);
    };
    mix(d.train.size());
    for (const View& v : d.train) {
        mix(uint64_t(v.camera.width) << 32 | uint64_t(v.camera.height));
        for (char c : v.name) mix(uint64_t(uint8_t(c)));
        for (double r : v.camera.rotation) mix_double(r);
        mix_double(v.camera.position.x);
        mix_double(v.camera.position.y);
        mix_double(v.camera.position.z);
        mix_double(v.camera.fx);
        // A sample of the pixels (every 61st byte) tells different photos apart cheaply.
        for (size_t i = 0; i < v.image.data.size(); i += 61) mix(v.image.data[i]);
    }
    mix(uint64_t(o.iterations));
    mix(o.seed);
    mix(uint64_t(o.init_level));
    mix(uint64_t(o.feature_dim));
    for (char c : o.language_levels) mix(uint64_t(uint8_t(c)));
    return h;
}

void put_adam(BinaryWriter& w, const optim::AdamState& s) {
    w.put<int64_t>(s.step);
    w.put_vector(s.m);
    w.put_vector(s.v);
}

optim::AdamState get_adam(BinaryReader& r) {
    optim::AdamState s;
    s.step = r.get<int64_t>("adam step");
    s.m = r.get_vector<float>("adam m");
    s.v = r.get_vector<float>("adam v");
    if (s.m.size() != s.v.size()) throw Error(Status::format_error, r.source() + ": adam moments differ in size");
    return s;
}

/// Reads the scene part of a checkpoint (after the header).
VoxelScene read_scene(BinaryReader& r) {
    const std::string& path = r.source();
    VoxelScene s;
    s.grid.center.x = r.get<double>("center");
    s.grid.center.y = r.get<double>("center");
    s.grid.center.z = r.get<double>("center");
    s.grid.extent = r.get<double>("extent");
    s.inside_center.x = r.get<double>("inside center");
    s.inside_center.y = r.get<double>("inside center");
    s.inside_center.z = r.get<double>("inside center");
    s.inside_extent = r.get<double>("inside extent");
    s.unbounded = r.get<uint8_t>("unbounded") != 0;
    s.background = r.get<float>("background");
    s.active_sh_degree = r.get<int32_t>("sh degree");
    s.fields.feature_dim = r.get<int32_t>("feature dim");
    auto paths = r.get_vector<uint64_t>("paths");
    auto levels = r.get_vector<uint8_t>("levels");
    if (paths.size() != levels.size() || paths.empty()) throw Error(Status::format_error, path + ": voxel tables are inconsistent");
    for (uint8_t l : levels)
        if (l < 1 || l > kMaxLevel) throw Error(Status::format_error, path + ": invalid voxel level");
    std::vector<uint32_t> order;
    s.grid.assign(paths, levels, &order);
    for (size_t i = 0; i < order.size(); ++i)
        if (order[i] != i) throw Error(Status::format_error, path + ": voxels are not stored in sorted order");
    s.fields.density = r.get_vector<float>("density");
    s.fields.sh = r.get_vector<float>("sh");
    s.fields.feature = r.get_vector<float>("feature");
    s.fields.confidence = r.get_vector<float>("confidence");
    if (s.active_sh_degree < 0 || s.active_sh_degree > kMaxShDegree || s.fields.feature_dim < 0)
        throw Error(Status::format_error, path + ": invalid header values");
    try {
        s.check_invariants();
    } catch (const Error& e) {
        throw Error(Status::format_error, path + ": " + e.what());
    }
    return s;
}

/// Checks magic and version; returns the dataset fingerprint stored in the header.
uint64_t read_header(BinaryReader& r) {
    const std::string& path = r.source();
    char magic[8];
    for (char& c : magic) c = r.get<char>("magic");
    if (std::memcmp(magic, kMagic, 8) != 0) throw Error(Status::format_error, path + ": not a langsvr training checkpoint");
    const uint32_t version = r.get<uint32_t>("version");
    if (version != kVersion)
        throw Error(Status::format_error, fmt::format("{}: checkpoint version {} is not supported (expected {})", path, version, kVersion));
    return r.get<uint64_t>("fingerprint");
}

}  // namespace

void Trainer::save_checkpoint(const std::string& path) const {
    sync_host(true);  // the CUDA backend's parameters, moments and priority
    BinaryWriter w;
    for (int i = 0; i < 8; ++i) w.put<char>(kMagic[i]);
    w.put<uint32_t>(kVersion);
    w.put<uint64_t>(fingerprint(m_dataset, m_options));
    const VoxelScene& s = m_scene;
    w.put<double>(s.grid.center.x);
    w.put<double>(s.grid.center.y);
    w.put<double>(s.grid.center.z);
    w.put<double>(s.grid.extent);
    w.put<double>(s.inside_center.x);
    w.put<double>(s.inside_center.y);
    w.put<double>(s.inside_center.z);
    w.put<double>(s.inside_extent);
    w.put<uint8_t>(s.unbounded);
    w.put<float>(s.background);
    w.put<int32_t>(s.active_sh_degree);
    w.put<int32_t>(s.fields.feature_dim);
    w.put_vector(s.grid.paths);
    w.put_vector(s.grid.levels);
    w.put_vector(s.fields.density);
    w.put_vector(s.fields.sh);
    w.put_vector(s.fields.feature);
    w.put_vector(s.fields.confidence);
    w.put<int32_t>(m_state.iteration);
    w.put_vector(m_state.view_order);
    w.put<uint64_t>(m_state.rng_state);
    put_adam(w, m_state.density);
    put_adam(w, m_state.sh0);
    put_adam(w, m_state.shs);
    put_adam(w, m_state.feature);
    put_adam(w, m_state.confidence);
    // The feature modulation's parameters and Adam states (the codec is refitted on load: it is
    // a deterministic function of the dataset and options).
    const bool modulated = m_language && !m_language->modulation.empty();
    w.put<uint8_t>(modulated ? 1 : 0);
    if (modulated) {
        for (const std::vector<float>* g : m_language->modulation.groups()) w.put_vector(*g);
        for (const optim::AdamState& a : m_state.modulation) put_adam(w, a);
    }
    w.put_vector(m_state.priority);
    w.put<double>(m_state.elapsed_seconds);
    for (int i = 0; i < 8; ++i) w.put<char>(kTrailer[i]);
    write_file_atomically(path, w.bytes().data(), w.bytes().size());
}

void Trainer::load_checkpoint(const std::string& path) {
    const std::vector<uint8_t> bytes = read_file_bytes(path);
    BinaryReader r(bytes.data(), bytes.size(), path);
    if (read_header(r) != fingerprint(m_dataset, m_options))
        throw Error(Status::invalid_argument, path + ": checkpoint was written for another dataset or other training options");
    VoxelScene s = read_scene(r);
    TrainState st;
    st.iteration = r.get<int32_t>("iteration");
    st.view_order = r.get_vector<uint32_t>("view order");
    st.rng_state = r.get<uint64_t>("rng");
    st.density = get_adam(r);
    st.sh0 = get_adam(r);
    st.shs = get_adam(r);
    st.feature = get_adam(r);
    st.confidence = get_adam(r);
    const bool modulated = r.get<uint8_t>("modulation flag") != 0;
    const bool expect_modulation = m_language && !m_language->modulation.empty();
    if (modulated != expect_modulation)
        throw Error(Status::format_error, path + ": checkpoint and training options disagree about the feature modulation");
    FeatureModulation modulation;
    if (modulated) {
        modulation = m_language->modulation;
        for (std::vector<float>* g : modulation.groups()) {
            std::vector<float> v = r.get_vector<float>("modulation parameters");
            if (v.size() != g->size()) throw Error(Status::format_error, path + ": feature modulation parameters have the wrong size");
            *g = std::move(v);
        }
        for (int i = 0; i < FeatureModulation::kNumGroups; ++i) st.modulation.push_back(get_adam(r));
    }
    st.priority = r.get_vector<double>("priority");
    st.elapsed_seconds = r.get<double>("elapsed");
    char trailer[8];
    for (char& c : trailer) c = r.get<char>("trailer");
    if (std::memcmp(trailer, kTrailer, 8) != 0 || r.remaining() != 0)
        throw Error(Status::format_error, path + ": checkpoint trailer missing (truncated or corrupt file)");
    if (st.iteration < 0 || st.iteration > m_options.iterations || st.priority.size() != s.num_voxels())
        throw Error(Status::format_error, path + ": training state does not match the scene");
    for (uint32_t v : st.view_order)
        if (v >= m_dataset.train.size()) throw Error(Status::format_error, path + ": view order out of range");
    m_scene = std::move(s);
    m_state = std::move(st);
    if (modulated) m_language->modulation = std::move(modulation);
    // The CUDA backend uploads the restored scene and moments before the next iteration.
    m_host_stale = false;
    m_device_stale = m_gpu_layout_changed = m_gpu != nullptr;
}

}  // namespace langsvr

namespace langsvr {

VoxelScene read_checkpoint_scene(const std::string& path) {
    const std::vector<uint8_t> bytes = read_file_bytes(path);
    BinaryReader r(bytes.data(), bytes.size(), path);
    read_header(r);
    VoxelScene scene = read_scene(r);
    if (bytes.size() < 8 || std::memcmp(bytes.data() + bytes.size() - 8, kTrailer, 8) != 0)
        throw Error(Status::format_error, path + ": checkpoint trailer missing (truncated or corrupt file)");
    return scene;
}

}  // namespace langsvr
