// SPDX-License-Identifier: Apache-2.0
/// @file train_fixtures.h
/// @brief Tiny synthetic datasets and training options shared by the training tests, and a
/// bit-exact comparison of scenes. Everything is sized so that a run of a few dozen iterations
/// takes well under a second on one core.
#pragma once

#include <doctest/doctest.h>

#include <cstdio>
#include <cstring>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "langsvr/synth/procedural_scene.h"
#include "langsvr/train/trainer.h"

namespace langsvr::test {

/// The procedural room at a small size: 10 views at 32x32, every 5th held out (8 train, 2 test).
inline synth::SynthOptions tiny_synth_options(uint64_t seed = 1, int width = 32, int height = 32) {
    synth::SynthOptions o;
    o.seed = seed;
    o.num_views = 10;
    o.width = width;
    o.height = height;
    o.test_every = 5;
    o.num_eval_views = 0;
    o.geometry_feature_dim = 0;
    o.supersample = 2;
    return o;
}

/// Built once per process (the tests only read it).
inline const Dataset& tiny_dataset() {
    static const Dataset d = synth::make_synth_scene(tiny_synth_options()).dataset;
    return d;
}

/// A short run with an adapt step every 5 iterations (adapt_every is in the 20k schedule and
/// scaled by iterations / 20000: for 40 iterations 2500 -> 5), SH growing from 0 to 1, an
/// 8^3 starting grid and learning rates large enough to make progress in a few dozen steps.
inline TrainOptions tiny_train_options(int iterations = 40, uint64_t seed = 7) {
    TrainOptions o;
    o.iterations = iterations;
    o.seed = seed;
    o.init_level = 3;
    o.adapt_every = 20000 * 5 / iterations;  // one adapt step every 5 iterations
    o.sh_degree_start = 0;
    o.sh_degree_max = 1;
    o.lr_density = 0.2;
    o.lr_sh0 = 0.08;
    o.lr_shs = 0.002;
    o.max_voxels = 20000;
    o.log_every = 1;
    return o;
}

/// The room at 48x48 with language features, built once per process (language tests).
inline const synth::SynthScene& tiny_language_scene() {
    static const synth::SynthScene s = synth::make_synth_scene(tiny_synth_options(1, 48, 48));
    return s;
}

/// tiny_train_options with an 8-d language latent and language learning rates for short runs.
inline TrainOptions tiny_language_options(int iterations) {
    TrainOptions o = tiny_train_options(iterations);
    o.feature_dim = 8;
    o.lr_feature = 0.05;
    o.lr_confidence = 0.05;
    return o;
}

/// A run straight through, and the same run stopped after `stop` steps, checkpointed to `path`
/// and resumed in a fresh trainer: {full, resumed}, both finished. The checkpoint is removed.
inline std::pair<std::unique_ptr<Trainer>, std::unique_ptr<Trainer>> full_and_resumed(const Dataset& data, const TrainOptions& o,
                                                                                      int stop, const std::string& path) {
    auto full = std::make_unique<Trainer>(data, o);
    full->run();
    Trainer first(data, o);
    for (int i = 0; i < stop; ++i) first.step();
    first.save_checkpoint(path);
    auto resumed = std::make_unique<Trainer>(data, o);
    resumed->load_checkpoint(path);
    resumed->run();
    std::remove(path.c_str());
    return {std::move(full), std::move(resumed)};
}

template <class T>
bool same_bits(const std::vector<T>& a, const std::vector<T>& b) {
    return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0);
}

/// Checks that two scenes agree bit for bit: structure, every field and the header values.
inline void check_same_scene(const VoxelScene& a, const VoxelScene& b) {
    CHECK(a.num_voxels() == b.num_voxels());
    CHECK(same_bits(a.grid.paths, b.grid.paths));
    CHECK(same_bits(a.grid.levels, b.grid.levels));
    CHECK(same_bits(a.grid.point_keys, b.grid.point_keys));
    CHECK(same_bits(a.fields.density, b.fields.density));
    CHECK(same_bits(a.fields.sh, b.fields.sh));
    CHECK(same_bits(a.fields.feature, b.fields.feature));
    CHECK(same_bits(a.fields.confidence, b.fields.confidence));
    CHECK(a.fields.feature_dim == b.fields.feature_dim);
    CHECK(a.active_sh_degree == b.active_sh_degree);
    CHECK(a.background == b.background);
    CHECK(a.unbounded == b.unbounded);
    CHECK(a.grid.extent == b.grid.extent);
    CHECK(a.grid.center.x == b.grid.center.x);
    CHECK(a.grid.center.y == b.grid.center.y);
    CHECK(a.grid.center.z == b.grid.center.z);
    CHECK(a.inside_extent == b.inside_extent);
}

/// Whether two scenes differ anywhere in their structure or fields.
inline bool scenes_differ(const VoxelScene& a, const VoxelScene& b) {
    return !same_bits(a.grid.paths, b.grid.paths) || !same_bits(a.fields.density, b.fields.density) ||
           !same_bits(a.fields.sh, b.fields.sh);
}

/// The trainer's state, bit for bit (elapsed time aside).
inline void check_same_state(const TrainState& a, const TrainState& b) {
    CHECK(a.iteration == b.iteration);
    CHECK(a.view_order == b.view_order);
    CHECK(a.rng_state == b.rng_state);
    CHECK(a.density.step == b.density.step);
    CHECK(same_bits(a.density.m, b.density.m));
    CHECK(same_bits(a.density.v, b.density.v));
    CHECK(a.sh0.step == b.sh0.step);
    CHECK(same_bits(a.sh0.m, b.sh0.m));
    CHECK(same_bits(a.sh0.v, b.sh0.v));
    CHECK(a.shs.step == b.shs.step);
    CHECK(same_bits(a.shs.m, b.shs.m));
    CHECK(same_bits(a.shs.v, b.shs.v));
    CHECK(same_bits(a.priority, b.priority));
}

}  // namespace langsvr::test
