// SPDX-License-Identifier: Apache-2.0
// Shared pieces of the bench/ programs: machine and build facts, render
// timing, the Markdown table and atomic JSON output. Header-only; each program includes it once.
#pragma once

#include <fmt/format.h>
#include <sched.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "cli_args.h"
#include "langsvr/common.h"
#include "langsvr/grid/voxel_scene.h"
#include "langsvr/render/rasterizer.h"
#include "langsvr/render/scene_render.h"
#include "langsvr/train/data_source.h"
#include "langsvr/train/train_options_io.h"
#include "langsvr/train/trainer.h"

#ifndef LANGSVR_GIT_COMMIT
#define LANGSVR_GIT_COMMIT "unknown"
#endif

namespace langsvr::bench {

using Clock = std::chrono::steady_clock;

/// The command line, arguments with spaces or quotes single-quoted as a shell would need.
inline std::string command_line(int argc, char** argv) {
    std::string out;
    for (int i = 0; i < argc; ++i) {
        std::string a = argv[i];
        if (a.empty() || a.find_first_of(" \t\"'$\\") != std::string::npos) {
            std::string q = "'";
            for (char c : a) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
            a = q + "'";
        }
        out += (i ? " " : "") + a;
    }
    return out;
}

/// Current time in UTC, ISO 8601 ("2024-05-01T12:34:56Z").
inline std::string utc_now_iso() {
    const std::time_t t = std::time(nullptr);
    std::tm tm{};
    gmtime_r(&t, &tm);
    char buf[32];
    std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
    return buf;
}

/// "model name" from /proc/cpuinfo, "unknown" where it cannot be read.
inline std::string cpu_model() {
    std::ifstream in("/proc/cpuinfo");
    std::string line;
    while (std::getline(in, line)) {
        if (line.rfind("model name", 0) != 0) continue;
        const size_t colon = line.find(':');
        if (colon == std::string::npos) continue;
        std::string v = line.substr(colon + 1);
        const size_t b = v.find_first_not_of(" \t");
        return b == std::string::npos ? "unknown" : v.substr(b);
    }
    return "unknown";
}

/// Processors this process may run on (what `nproc` prints).
inline int available_cpus() {
    cpu_set_t set;
    CPU_ZERO(&set);
    if (sched_getaffinity(0, sizeof set, &set) == 0) return CPU_COUNT(&set);
    const long n = sysconf(_SC_NPROCESSORS_ONLN);
    return n > 0 ? int(n) : 1;
}

/// Peak resident set size (VmHWM of /proc/self/status) in MB; negative where unavailable.
inline double peak_rss_mb() {
    std::ifstream in("/proc/self/status");
    std::string line;
    while (std::getline(in, line))
        if (line.rfind("VmHWM:", 0) == 0) return std::strtod(line.c_str() + 6, nullptr) / 1024.0;  // kB
    return -1.0;
}

/// The facts every benchmark result carries so that numbers can be compared over time.
inline nlohmann::json provenance(int argc, char** argv, int threads) {
    return {{"machine", {{"cpu", cpu_model()}, {"nproc", available_cpus()}}},
            {"threads", threads},
            {"git_commit", LANGSVR_GIT_COMMIT},
            {"command", command_line(argc, argv)},
            {"date_utc", utc_now_iso()}};
}

/// Fails early (before a long run) if the folder that is to hold `path` does not exist.
inline void require_output_folder(const std::string& path) {
    const std::filesystem::path parent = std::filesystem::path(path).parent_path();
    if (!parent.empty() && !std::filesystem::is_directory(parent))
        throw Error(Status::io_error, fmt::format("{}: folder {} does not exist", path, parent.string()));
}

/// Writes `j` to PATH.tmp, then renames it over PATH.
inline void write_json_atomic(const std::string& path, const nlohmann::json& j) {
    const std::string tmp = path + ".tmp";
    {
        std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
        if (!out) throw Error(Status::io_error, fmt::format("{}: cannot open for writing", tmp));
        out << j.dump(2) << '\n';
        out.flush();
        if (!out) throw Error(Status::io_error, fmt::format("{}: write failed", tmp));
    }
    if (std::rename(tmp.c_str(), path.c_str()) != 0) {
        std::remove(tmp.c_str());
        throw Error(Status::io_error, fmt::format("{}: cannot rename from {}", path, tmp));
    }
}

/// A two-column Markdown table.
inline void print_table(const std::vector<std::pair<std::string, std::string>>& rows, const std::string& header = "metric") {
    size_t w0 = header.size(), w1 = 5;
    for (const auto& [k, v] : rows) {
        w0 = std::max(w0, k.size());
        w1 = std::max(w1, v.size());
    }
    fmt::print("| {:<{}} | {:<{}} |\n", header, w0, "value", w1);
    fmt::print("|{:-<{}}|{:-<{}}|\n", "", w0 + 2, "", w1 + 2);
    for (const auto& [k, v] : rows) fmt::print("| {:<{}} | {:<{}} |\n", k, w0, v, w1);
    std::fflush(stdout);
}

/// The end of every bench run: the provenance rows (threads, machine, commit, date) after `rows`,
/// the table printed, and the JSON written atomically to `json_path`.
inline void finish_report(std::vector<std::pair<std::string, std::string>> rows, const nlohmann::json& j, const std::string& json_path,
                          int threads) {
    rows.emplace_back("threads", fmt::format("{}", threads));
    rows.emplace_back("machine", fmt::format("{} (nproc {})", cpu_model(), available_cpus()));
    rows.emplace_back("git commit", LANGSVR_GIT_COMMIT);
    rows.emplace_back("date (UTC)", j["date_utc"].get<std::string>());
    fmt::print("\n");
    print_table(rows);
    write_json_atomic(json_path, j);
    fmt::print("\nresults written to {}\n", json_path);
}

/// Runs a bench's body with the shared error handling: exit code 2 for bad arguments, 1 for
/// other errors, each with a message naming the program.
template <class Body>
int run_bench_main(const char* program, const char* usage, int argc, char** argv, Body&& body) {
    cli::apply_threads_option(argc, argv);
    try {
        return body(argc, argv);
    } catch (const cli::UsageError& e) {
        fmt::print(stderr, "{}: {}\n\n{}", program, e.what(), usage);
        return 2;
    } catch (const Error& e) {
        fmt::print(stderr, "{}: error: {}\n", program, e.what());
        return e.status() == Status::invalid_argument ? 2 : 1;
    } catch (const std::exception& e) {
        fmt::print(stderr, "{}: error: {}\n", program, e.what());
        return 1;
    }
}

struct RenderTiming {
    int frames = 0;
    double ms_per_frame = 0;  ///< mean over the timed frames
    double ms_min = 0;        ///< fastest frame
    double fps = 0;           ///< 1000 / ms_per_frame
    nlohmann::json to_json() const { return {{"frames", frames}, {"ms_per_frame", ms_per_frame}, {"ms_min", ms_min}, {"fps", fps}}; }
};

/// Times `frames` calls of frame(i), i = 0 .. frames-1, on the host clock: mean, fastest, FPS.
template <class Frame>
RenderTiming time_frames(int frames, Frame&& frame) {
    RenderTiming t;
    t.frames = std::max(1, frames);
    double total = 0, best = 1e300;
    for (int i = 0; i < t.frames; ++i) {
        const auto start = Clock::now();
        frame(i);
        const double ms = std::chrono::duration<double, std::milli>(Clock::now() - start).count();
        total += ms;
        best = std::min(best, ms);
    }
    t.ms_per_frame = total / t.frames;
    t.ms_min = best;
    t.fps = t.ms_per_frame > 0 ? 1000.0 / t.ms_per_frame : 0;
    return t;
}

/// Times `frames` renders of `channels` over `cameras` (cycled) after one untimed warm-up render
/// of the first camera. With `backward`, each frame is render_forward (hits kept, as training
/// does) followed by render_backward with dL/drgb = 1 into density and SH gradient buffers.
inline RenderTiming time_render(const VoxelScene& scene, const std::vector<Camera>& cameras, const raster::RenderSettings& settings,
                                uint32_t channels, bool backward, int frames) {
    if (cameras.empty()) throw Error(Status::invalid_argument, "no views to render");
    const raster::SceneParams<float> params = params_of(scene);
    size_t max_pixels = 0;
    for (const Camera& c : cameras) max_pixels = std::max(max_pixels, size_t(c.width) * c.height);
    std::vector<float> ones(backward ? max_pixels * 3 : 0, 1.0f);
    std::vector<float> g_density(backward ? scene.fields.density.size() : 0), g_sh(backward ? scene.fields.sh.size() : 0);
    raster::OutputGradients<float> dL;
    dL.rgb = ones.data();
    raster::ParamGradients<float> grads;
    grads.density = g_density.data();
    grads.sh = g_sh.data();

    auto one = [&](const Camera& cam) {
        raster::RenderResult<float> r;
        r.keep_hits = backward;
        raster::render_forward(scene.grid, params, cam, settings, channels, r);
        if (backward) raster::render_backward(scene.grid, params, cam, settings, r, dL, grads);
    };
    one(cameras[0]);  // warm-up: page in the scene, grow the allocator
    return time_frames(frames, [&](int i) { one(cameras[size_t(i) % cameras.size()]); });
}

/// One named training configuration of a comparison bench: --set assignments on top of the preset.
struct RunConfig {
    std::string name;
    std::vector<std::string> settings;
};

/// The configurations a comma-separated --runs list names, in its order; cli::UsageError for an
/// unknown name.
inline std::vector<RunConfig> select_runs(const std::string& list, const std::vector<RunConfig>& known) {
    std::vector<RunConfig> runs;
    for (size_t pos = 0; pos <= list.size();) {
        const size_t comma = std::min(list.find(',', pos), list.size());
        const std::string name = list.substr(pos, comma - pos);
        auto it = std::find_if(known.begin(), known.end(), [&](const RunConfig& c) { return c.name == name; });
        if (it == known.end()) throw cli::UsageError(fmt::format("--runs: unknown run '{}'", name));
        runs.push_back(*it);
        pos = comma + 1;
    }
    return runs;
}

/// The names of `runs`, comma-separated (the default --runs list).
inline std::string run_names(const std::vector<RunConfig>& runs) {
    std::string out;
    for (const RunConfig& r : runs) out += (out.empty() ? "" : ",") + r.name;
    return out;
}

/// The training options of one run: the dataset's preset, then the bench-wide --set assignments,
/// then the run's own. Prints the run's header line.
inline TrainOptions run_options(const RunConfig& config, const Dataset& data, int iterations, uint64_t seed,
                                const std::vector<std::string>& common_settings) {
    TrainOptions o = default_train_options(data, iterations);
    o.seed = seed;
    o.log_every = std::max(1, iterations / 10);
    for (const std::string& s : common_settings) set_train_option(o, s);
    for (const std::string& s : config.settings) set_train_option(o, s);
    fmt::print("== {}: {} iterations{}\n", config.name, iterations,
               config.settings.empty() ? "" : fmt::format(" with {}", fmt::join(config.settings, " ")));
    std::fflush(stdout);
    return o;
}

/// Runs `trainer` to the end, printing a progress line every log_every iterations.
inline void train_with_progress(Trainer& trainer, int log_every) {
    TrainProgress p;
    while (trainer.step(&p))
        if (p.iteration % log_every == 0 || p.iteration == p.total) {
            fmt::print("  iter {:5d}/{}  loss {:.5f}  psnr {:5.2f}  voxels {:7d}  eta {:5.0f}s\n", p.iteration, p.total, p.loss,
                       p.psnr, p.voxels, p.eta_seconds);
            std::fflush(stdout);
        }
}

/// A Markdown table with one column per run: `rows` holds (label, one cell per run).
inline void print_run_table(const std::vector<std::string>& runs,
                            const std::vector<std::pair<std::string, std::vector<std::string>>>& rows) {
    std::string header = "| metric |", rule = "|---|";
    for (const std::string& r : runs) {
        header += fmt::format(" {} |", r);
        rule += "---|";
    }
    fmt::print("\n{}\n{}\n", header, rule);
    for (const auto& [label, cells] : rows) {
        std::string line = fmt::format("| {} |", label);
        for (const std::string& c : cells) line += fmt::format(" {} |", c);
        fmt::print("{}\n", line);
    }
    std::fflush(stdout);
}

}  // namespace langsvr::bench
