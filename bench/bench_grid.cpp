// SPDX-License-Identifier: Apache-2.0
// bench_grid: times a training structure change on the host, restructure_voxels (prune and
// subdivide in one grid rebuild), on a dense grid with a share of voxels dropped and a share
// split; prints a table and writes JSON. For where the time goes inside, run it under
// `perf record` (docs/cuda.md cites such a profile).
#include <fmt/format.h>

#include <chrono>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <vector>

#include "bench_common.h"
#include "langsvr/grid/voxel_scene.h"
#include "langsvr/util/parallel.h"

using namespace langsvr;
using namespace langsvr::bench;

namespace {

constexpr const char* kUsage = R"(bench_grid: time a structure change (restructure_voxels) on the host

usage: bench_grid [options]

  --level L          dense grid of (2^L)^3 voxels (default 7: 2.1 M), 1..9
  --prune F          share of voxels dropped (default 0.1)
  --split F          share of voxels split into 8 (default 0.05)
  --repeats N        timed structure changes (default 3), each on a fresh copy of the grid
  --features K       feature channels per voxel (default 0; SH is always 48 floats)
  --seed S           seed of the masks and densities (default 1)
  --threads N        CPU threads (sets LANGSVR_NUM_THREADS)
  --json PATH        result file (default bench_grid.json), written atomically
)";

int run(int argc, char** argv) {
    const cli::Args args(argc, argv, 1,
                         {.values = {"level", "prune", "split", "repeats", "features", "seed", "threads", "json"}});
    if (args.help()) {
        std::fputs(kUsage, stdout);
        return 0;
    }
    const int level = int(args.get_int("level", 7, 1));
    if (level > 9) throw cli::UsageError("--level must be 1..9");
    const double prune = args.get_double("prune", 0.1), split = args.get_double("split", 0.05);
    if (!(prune >= 0 && prune < 1) || !(split >= 0 && split <= 1)) throw cli::UsageError("--prune must be in [0, 1), --split in [0, 1]");
    const int repeats = int(args.get_int("repeats", 3, 1));
    const int features = int(args.get_int("features", 0, 0));
    const uint64_t seed = uint64_t(args.get_int("seed", 1, 0));
    const std::string json_path = args.get("json", "bench_grid.json");
    require_output_folder(json_path);
    args.get_int("threads", 0, 1);  // validated; applied before parsing
    const int threads = num_threads();

    VoxelScene scene;
    scene.grid = Grid::dense({0, 0, 0}, 1.0, level);
    reset_fields(scene, features);
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<float> u(0.0f, 1.0f);
    for (float& d : scene.fields.density) d = u(rng);
    const size_t n = scene.num_voxels();
    std::vector<uint8_t> keep(n), splits(n);
    for (size_t v = 0; v < n; ++v) {
        keep[v] = u(rng) >= prune;
        splits[v] = u(rng) < split;
    }
    fmt::print("dense level-{} grid: {} voxels; {} structure changes (prune {:.0f}%, split {:.0f}%) ...\n", level, n, repeats,
               100 * prune, 100 * split);

    std::vector<double> ms;
    size_t after = 0;
    for (int r = 0; r < repeats; ++r) {
        VoxelScene copy = scene;
        const auto start = Clock::now();
        restructure_voxels(copy, &keep, &splits);
        ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - start).count());
        after = copy.num_voxels();
    }
    double mean = 0, best = 1e300;
    for (double m : ms) {
        mean += m / double(ms.size());
        best = std::min(best, m);
    }
    const double peak_mb = peak_rss_mb();

    nlohmann::json j = {{"program", "bench_grid"},         {"level", level},       {"voxels_before", n},
                        {"voxels_after", after},           {"prune", prune},       {"split", split},
                        {"features", features},            {"runs_ms", ms},        {"mean_ms", mean},
                        {"min_ms", best},                  {"peak_rss_mb", peak_mb >= 0 ? nlohmann::json(peak_mb) : nlohmann::json(nullptr)}};
    j.update(provenance(argc, argv, threads));
    finish_report({{"grid", fmt::format("dense level {}, {} voxels -> {}", level, n, after)},
                   {"restructure_voxels", fmt::format("{:.0f} ms mean, {:.0f} ms min over {}", mean, best, repeats)},
                   {"peak memory", peak_mb >= 0 ? fmt::format("{:.0f} MB", peak_mb) : "n/a"}},
                  j, json_path, threads);
    return 0;
}

}  // namespace

int main(int argc, char** argv) { return run_bench_main("bench_grid", kUsage, argc, argv, run); }
