// SPDX-License-Identifier: Apache-2.0
// Training checkpoints: exact resume, corruption handling, dataset/option mismatch, scene-only
// reading and crash-safe writing.
#include <doctest/doctest.h>

#include <algorithm>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <string>
#include <sys/resource.h>
#include <vector>

#include "langsvr/util/files.h"
#include "test_support.h"
#include "train_fixtures.h"

namespace fs = std::filesystem;
using namespace langsvr;
using namespace langsvr::test;

namespace {

void write_bytes(const std::string& path, const uint8_t* data, size_t size) {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data), std::streamsize(size));
    REQUIRE(out.good());
}

std::vector<std::string> listing(const fs::path& dir) {
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
    std::sort(names.begin(), names.end());
    return names;
}

/// Loads `path` into `t`; returns "" on success, else the error message (which must name the path).
std::string try_load(Trainer& t, const std::string& path) {
    try {
        t.load_checkpoint(path);
        return "";
    } catch (const Error& e) {
        const std::string msg = e.what();
        INFO("message: " << msg);
        CHECK(msg.find(path) != std::string::npos);
        CHECK((e.status() == Status::format_error || e.status() == Status::invalid_argument ||
               e.status() == Status::io_error));
        return msg.empty() ? "?" : msg;
    }
}

}  // namespace

TEST_CASE("train 40 == train 20, checkpoint, fresh trainer, resume, train 20 (bit for bit)") {
    const Dataset& data = tiny_dataset();
    TrainOptions o = tiny_train_options(40, 5);
    // Supersampled iterations draw their factor from (seed, iteration): a resumed run draws the same.
    SUBCASE("plain") {}
    SUBCASE("supersampled") { o.supersample_max = 1.5; }
    Trainer full(data, o);
    full.run();
    REQUIRE(full.state().iteration == 40);

    // 20 is an adapt step (the saved Adam moments are freshly reset); 17 is mid-epoch and
    // mid-way between adapt steps (the saved moments and view order are live).
    for (int split : {20, 17}) {
        CAPTURE(split);
        TempDir dir;
        const std::string path = dir.file("resume.ckpt");
        {
            Trainer first(data, o);
            for (int i = 0; i < split; ++i) REQUIRE(first.step());
            first.save_checkpoint(path);
        }
        Trainer second(data, o);
        CHECK(second.state().iteration == 0);
        second.load_checkpoint(path);
        CHECK(second.state().iteration == split);
        while (second.step()) {
        }
        CHECK(second.state().iteration == 40);
        check_same_scene(full.scene(), second.scene());
        check_same_state(full.state(), second.state());
        CHECK(listing(dir.path()) == std::vector<std::string>{"resume.ckpt"});
    }
}

TEST_CASE("periodic checkpoints from the options are written and resumable") {
    const Dataset& data = tiny_dataset();
    TempDir dir;
    TrainOptions o = tiny_train_options(20, 5);
    o.checkpoint_path = dir.file("periodic.ckpt");
    o.checkpoint_every = 8;
    Trainer t(data, o);
    int saved = 0;
    t.run([&](const TrainProgress& p) {
        if (p.event.find("checkpoint saved") != std::string::npos) {
            ++saved;
            CHECK((p.iteration % 8 == 0 || p.iteration == 20));
        }
        return true;
    });
    CHECK(saved == 3);  // 8, 16 and the end
    CHECK(listing(dir.path()) == std::vector<std::string>{"periodic.ckpt"});
    Trainer r(data, o);
    r.load_checkpoint(o.checkpoint_path);
    CHECK(r.state().iteration == 20);
    CHECK_FALSE(r.step());  // finished runs stay finished
    check_same_scene(t.scene(), r.scene());
}

TEST_CASE("read_checkpoint_scene returns the trainer's scene") {
    const Dataset& data = tiny_dataset();
    TempDir dir;
    Trainer t(data, tiny_train_options(20, 2));
    t.run();
    const std::string path = dir.file("scene.ckpt");
    t.save_checkpoint(path);
    const VoxelScene s = read_checkpoint_scene(path);
    check_same_scene(t.scene(), s);
    CHECK(same_bits(s.grid.corners, t.scene().grid.corners));
    CHECK(s.inside_center.x == t.scene().inside_center.x);
    CHECK(s.inside_center.y == t.scene().inside_center.y);
    CHECK(s.inside_center.z == t.scene().inside_center.z);
    CHECK_NOTHROW(s.check_invariants());
    // It renders exactly like the trainer's scene.
    const ImageF a = render_rgb(t.scene(), data.test[0].camera, t.render_settings());
    const ImageF b = render_rgb(s, data.test[0].camera, t.render_settings());
    CHECK(same_bits(a.data, b.data));
}

TEST_CASE("truncated and corrupted checkpoints are rejected with an error naming the file, never a crash") {
    const Dataset& data = tiny_dataset();
    TempDir dir;
    TrainOptions o = tiny_train_options(40, 4);
    o.init_level = 2;  // a small file: many truncations stay cheap
    Trainer source(data, o);
    for (int i = 0; i < 12; ++i) REQUIRE(source.step());  // some Adam state, SH degree grown
    const std::string good = dir.file("good.ckpt");
    source.save_checkpoint(good);
    const std::vector<uint8_t> bytes = read_file_bytes(good);
    REQUIRE(bytes.size() > 200);

    Trainer target(data, o);
    const VoxelScene before = target.scene();
    const std::string bad = dir.file("bad.ckpt");

    SUBCASE("truncated at every 97th offset and in the last 16 bytes: always rejected") {
        std::vector<size_t> cuts;
        for (size_t n = 0; n < bytes.size(); n += 97) cuts.push_back(n);
        for (size_t n = bytes.size() - 16; n < bytes.size(); ++n) cuts.push_back(n);
        int rejected = 0;
        for (size_t n : cuts) {
            CAPTURE(n);
            write_bytes(bad, bytes.data(), n);
            const std::string msg = try_load(target, bad);
            CHECK_FALSE(msg.empty());  // a truncated file can never pass the trailer check
            rejected += !msg.empty();
            // A failed load leaves the trainer untouched.
            CHECK(target.state().iteration == 0);
            CHECK(target.scene().num_voxels() == before.num_voxels());
            // The scene reader either rejects it (naming the file) or reads a valid scene.
            try {
                const VoxelScene s = read_checkpoint_scene(bad);
                CHECK_NOTHROW(s.check_invariants());
            } catch (const Error& e) {
                CHECK(std::string(e.what()).find(bad) != std::string::npos);
            }
        }
        CHECK(rejected == int(cuts.size()));
        check_same_scene(before, target.scene());
    }

    SUBCASE("single flipped bytes: rejected naming the file, or loaded as a usable state") {
        // The layout (checkpoint.cpp): 20 header bytes, 77 bytes of scene header, then the
        // length-prefixed voxel paths (8 bytes each) and levels (1 byte each). Corrupting the
        // structure is what could crash a reader, so that part gets many more flips.
        const size_t n = source.scene().num_voxels();
        const size_t paths_at = 97 + 8, levels_at = paths_at + 8 * n + 8, structure_end = levels_at + n + 8;
        REQUIRE(structure_end < bytes.size());
        std::vector<size_t> offsets;
        for (size_t i = 0; i < structure_end; ++i)
            if (i < paths_at || i >= levels_at - 8 || (i - paths_at) % 3 == 0) offsets.push_back(i);
        for (size_t i = structure_end; i < bytes.size(); i += 251) offsets.push_back(i);
        for (size_t i = bytes.size() - 24; i < bytes.size(); ++i) offsets.push_back(i);  // elapsed time, trailer
        int rejected = 0, loaded = 0;
        Trainer t(data, o);  // reused: a successful load replaces its whole scene and state
        for (size_t k = 0; k < offsets.size(); ++k) {
            const size_t at = offsets[k];
            CAPTURE(at);
            std::vector<uint8_t> flipped = bytes;
            flipped[at] ^= (k % 2) ? uint8_t(0x80) : uint8_t(0x01);
            write_bytes(bad, flipped.data(), flipped.size());
            const std::string msg = try_load(t, bad);
            if (!msg.empty()) {
                ++rejected;
                continue;
            }
            ++loaded;
            // Accepted: the state must be consistent enough to train on and to render.
            CHECK_NOTHROW(t.scene().check_invariants());
            CHECK(t.state().priority.size() == t.scene().num_voxels());
            CHECK(t.state().iteration <= o.iterations);
            try {
                t.step();
                (void)render_rgb(t.scene(), data.test[0].camera, t.render_settings());
            } catch (const Error& e) {
                // Refusing to go on is acceptable; crashing is not.
                MESSAGE("step after a corrupt load at byte " << at << ": " << e.what());
            }
        }
        MESSAGE(offsets.size() << " flips: " << rejected << " rejected, " << loaded << " loaded");
        CHECK(rejected > 0);
        // The magic, version and trailer are always checked.
        for (size_t i : {size_t(0), size_t(7), size_t(8), size_t(11), bytes.size() - 1, bytes.size() - 8}) {
            CAPTURE(i);
            std::vector<uint8_t> flipped = bytes;
            flipped[i] ^= 0x20;
            write_bytes(bad, flipped.data(), flipped.size());
            CHECK_FALSE(try_load(target, bad).empty());
        }
        check_same_scene(before, target.scene());
    }

    SUBCASE("not a checkpoint at all") {
        write_file(bad, "this is not a checkpoint, just some text long enough to read a header");
        LANGSVR_CHECK_ERROR_CONTAINS(target.load_checkpoint(bad), "not a langsvr training checkpoint");
        LANGSVR_CHECK_ERROR_CONTAINS(read_checkpoint_scene(bad), bad);
        LANGSVR_CHECK_ERROR_CONTAINS(target.load_checkpoint(dir.file("missing.ckpt")), dir.file("missing.ckpt"));
        LANGSVR_CHECK_ERROR_CONTAINS(read_checkpoint_scene(dir.file("missing.ckpt")), dir.file("missing.ckpt"));
        LANGSVR_CHECK_ERROR_CONTAINS(target.load_checkpoint(dir.path().string()), dir.path().string());
    }
}

TEST_CASE("a checkpoint written for other data or other training options is rejected") {
    const Dataset& data = tiny_dataset();
    TempDir dir;
    const TrainOptions o = tiny_train_options(40, 5);
    Trainer t(data, o);
    for (int i = 0; i < 6; ++i) REQUIRE(t.step());
    const std::string path = dir.file("scene.ckpt");
    t.save_checkpoint(path);

    SUBCASE("another training seed") {
        Trainer other(data, tiny_train_options(40, 6));
        LANGSVR_CHECK_ERROR_CONTAINS(other.load_checkpoint(path), path);
        CHECK(other.state().iteration == 0);
    }
    SUBCASE("another run length") {
        Trainer other(data, tiny_train_options(30, 5));
        LANGSVR_CHECK_ERROR_CONTAINS(other.load_checkpoint(path), "another dataset or other training options");
    }
    SUBCASE("another image size") {
        static const Dataset bigger = synth::make_synth_scene(tiny_synth_options(1, 40, 32)).dataset;
        Trainer other(bigger, o);
        LANGSVR_CHECK_ERROR_CONTAINS(other.load_checkpoint(path), path);
        CHECK(other.state().iteration == 0);
    }
    SUBCASE("fewer training views") {
        Dataset fewer = data;
        fewer.train.pop_back();
        Trainer other(fewer, o);
        LANGSVR_CHECK_ERROR_CONTAINS(other.load_checkpoint(path), path);
    }
}

// The procedural room with another seed has the same view names and sizes: only the poses and
// pixels in the fingerprint tell the two apart.
TEST_CASE("a checkpoint written for a different scene with the same view names and sizes is rejected") {
    const Dataset& data = tiny_dataset();
    static const Dataset other_scene = synth::make_synth_scene(tiny_synth_options(2)).dataset;
    REQUIRE(other_scene.train.size() == data.train.size());
    REQUIRE(other_scene.train[0].image.data != data.train[0].image.data);
    TempDir dir;
    const TrainOptions o = tiny_train_options(40, 5);
    Trainer t(data, o);
    t.step();
    t.save_checkpoint(dir.file("scene.ckpt"));
    Trainer other(other_scene, o);
    LANGSVR_CHECK_ERROR_CONTAINS(other.load_checkpoint(dir.file("scene.ckpt")), dir.file("scene.ckpt"));
}

TEST_CASE("save_checkpoint replaces files atomically and leaves no temporary files") {
    const Dataset& data = tiny_dataset();
    TempDir dir;
    Trainer t(data, tiny_train_options(40, 5));
    for (int i = 0; i < 4; ++i) REQUIRE(t.step());
    const std::string path = dir.file("scene.ckpt");
    t.save_checkpoint(path);
    CHECK(listing(dir.path()) == std::vector<std::string>{"scene.ckpt"});
    const std::vector<uint8_t> old_bytes = read_file_bytes(path);

    SUBCASE("overwriting an existing checkpoint") {
        for (int i = 0; i < 8; ++i) REQUIRE(t.step());
        t.save_checkpoint(path);
        CHECK(listing(dir.path()) == std::vector<std::string>{"scene.ckpt"});
        Trainer r(data, tiny_train_options(40, 5));
        r.load_checkpoint(path);
        CHECK(r.state().iteration == 12);
        check_same_scene(t.scene(), r.scene());
    }

    SUBCASE("a target that is a directory: Error naming it, nothing left behind") {
        const std::string target = dir.file("taken");
        fs::create_directory(target);
        LANGSVR_CHECK_ERROR_CONTAINS(t.save_checkpoint(target), target);
        CHECK(fs::is_directory(target));
        CHECK(fs::is_empty(target));
        CHECK(listing(dir.path()) == (std::vector<std::string>{"scene.ckpt", "taken"}));
    }

    SUBCASE("a write that fails half-way keeps the old file intact") {
        // Provoke a short write with a file-size limit (EFBIG instead of SIGXFSZ).
        for (int i = 0; i < 8; ++i) REQUIRE(t.step());
        rlimit saved{};
        REQUIRE(getrlimit(RLIMIT_FSIZE, &saved) == 0);
        auto old_handler = std::signal(SIGXFSZ, SIG_IGN);
        rlimit small = saved;
        small.rlim_cur = rlim_t(old_bytes.size() / 2);
        REQUIRE(setrlimit(RLIMIT_FSIZE, &small) == 0);
        bool threw = false;
        std::string message;
        try {
            t.save_checkpoint(path);
        } catch (const Error& e) {
            threw = true;
            message = e.what();
        }
        REQUIRE(setrlimit(RLIMIT_FSIZE, &saved) == 0);
        std::signal(SIGXFSZ, old_handler);
        CHECK(threw);
        INFO("message: " << message);
        CHECK(message.find(path) != std::string::npos);
        CHECK(read_file_bytes(path) == old_bytes);
        CHECK(listing(dir.path()) == std::vector<std::string>{"scene.ckpt"});
        // And the old checkpoint still loads.
        Trainer r(data, tiny_train_options(40, 5));
        r.load_checkpoint(path);
        CHECK(r.state().iteration == 4);
    }
}
