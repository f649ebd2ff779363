// SPDX-License-Identifier: Apache-2.0
// bench_clip: times the native CLIP text encoder on one thread. A full-size ViT-B/16 text tower
// (width 512, 8 heads, 12 layers, context 77, output 512, vocabulary 49408) is built with random
// weights in memory — the speed does not depend on the values — and a short query is encoded
// many times; prints a table and writes JSON.
#include <fmt/format.h>

#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "bench_common.h"
#include "langsvr/language/clip_text_model.h"
#include "langsvr/language/clip_tokenizer.h"

using namespace langsvr;
using namespace langsvr::bench;

namespace {

constexpr const char* kUsage = R"(bench_clip: time the native CLIP text encoder (ViT-B/16 text tower, random weights) on one thread

usage: bench_clip [options]

  --iterations N     timed encodings per case (default 200), after 5 untimed ones
  --merges PATH      CLIP's merge list (bpe_simple_vocab_16e6.txt.gz): tokenize --query with it
                     and time tokenization too; without it the query is "a glass of water",
                     whose ids are built in
  --query TEXT       the short query (needs --merges unless it is "a glass of water")
  --seed S           seed of the random weights (default 1)
  --json PATH        result file (default bench_clip.json), written atomically
)";

// OpenCLIP's ids for "a glass of water" (tests/unit/clip checks the tokenizer on its words).
const std::vector<int32_t> kGlassOfWater = {49406, 320, 3313, 539, 1573, 49407};

struct Timing {
    double median_ms = 0, min_ms = 0, mean_ms = 0;
    nlohmann::json to_json() const { return {{"median_ms", median_ms}, {"min_ms", min_ms}, {"mean_ms", mean_ms}}; }
};

template <class F>
Timing time_it(int iterations, F&& f) {
    for (int i = 0; i < 5; ++i) f();  // warm-up: caches, allocator
    std::vector<double> ms;
    ms.reserve(size_t(iterations));
    for (int i = 0; i < iterations; ++i) {
        const auto start = Clock::now();
        f();
        ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - start).count());
    }
    Timing t;
    t.min_ms = *std::min_element(ms.begin(), ms.end());
    for (double v : ms) t.mean_ms += v / double(ms.size());
    std::nth_element(ms.begin(), ms.begin() + std::ptrdiff_t(ms.size() / 2), ms.end());
    t.median_ms = ms[ms.size() / 2];
    return t;
}

int run(int argc, char** argv) {
    const cli::Args args(argc, argv, 1, {.values = {"iterations", "merges", "query", "seed", "json"}});
    if (args.help()) {
        std::fputs(kUsage, stdout);
        return 0;
    }
    const int iterations = int(args.get_int("iterations", 200, 1));
    const std::string merges = args.get("merges");
    const std::string query = args.get("query", "a glass of water");
    const uint64_t seed = uint64_t(args.get_int("seed", 1, 0));
    const std::string json_path = args.get("json", "bench_clip.json");
    if (merges.empty() && query != "a glass of water") throw cli::UsageError("--query needs --merges (only \"a glass of water\" has built-in ids)");
    require_output_folder(json_path);
    Eigen::setNbThreads(1);  // one thread: the number to compare with the 30 ms target

    const ClipTextConfig config;  // ViT-B/16's text tower
    fmt::print("building a random ViT-B/16 text tower (width {}, {} heads, {} layers, vocabulary {}) ...\n", config.width, config.heads,
               config.layers, config.vocab_size);
    std::fflush(stdout);
    auto t0 = Clock::now();
    ClipTextModel model = ClipTextModel::with_random_weights(config, seed);
    const double build_s = std::chrono::duration<double>(Clock::now() - t0).count();

    std::vector<int32_t> ids = kGlassOfWater;
    nlohmann::json tokenize_json = nullptr;
    if (!merges.empty()) {
        t0 = Clock::now();
        model.set_tokenizer(ClipTokenizer::from_file(merges));
        const double load_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
        ids = model.tokenizer().tokenize(query);
        const Timing tt = time_it(iterations, [&] { (void)model.tokenizer().tokenize(query); });
        tokenize_json = tt.to_json();
        tokenize_json["merges_load_ms"] = load_ms;
    }
    // A full context (77 ids, end token last) for the worst case.
    std::vector<int32_t> full(size_t(config.context_length));
    for (size_t i = 0; i < full.size(); ++i) full[i] = int32_t(1000 + i);
    full.front() = ClipTokenizer::kStartToken;
    full.back() = ClipTokenizer::kEndToken;

    fmt::print("timing {} encodings of '{}' ({} tokens) and of a full {}-token context on one thread ...\n", iterations, query, ids.size(),
               full.size());
    std::fflush(stdout);
    const Timing short_t = time_it(iterations, [&] { (void)model.embed_tokens(ids); });
    const Timing full_t = time_it(std::max(1, iterations / 4), [&] { (void)model.embed_tokens(full); });
    Timing text_t;
    if (!merges.empty()) text_t = time_it(iterations, [&] { (void)model.encode_normalized(query); });

    const double peak_mb = peak_rss_mb();
    nlohmann::json j = {
        {"program", "bench_clip"},
        {"model", {{"width", config.width}, {"heads", config.heads}, {"layers", config.layers}, {"mlp_width", config.mlp_width},
                   {"context_length", config.context_length}, {"output_dim", config.output_dim}, {"vocab_size", config.vocab_size},
                   {"weights", "random, float32"}, {"seed", seed}}},
        {"build_seconds", build_s},
        {"iterations", iterations},
        {"query", query},
        {"query_tokens", ids.size()},
        {"short_query", short_t.to_json()},
        {"full_context", full_t.to_json()},
        {"tokenize", tokenize_json},
        {"text_to_unit_embedding", merges.empty() ? nlohmann::json(nullptr) : text_t.to_json()},
        {"eigen_simd", Eigen::SimdInstructionSetsInUse()},
        {"peak_rss_mb", peak_mb >= 0 ? nlohmann::json(peak_mb) : nlohmann::json(nullptr)},
    };
    j.update(provenance(argc, argv, 1));

    std::vector<std::pair<std::string, std::string>> rows = {
        {"model", fmt::format("ViT-B/16 text tower, random float32 weights ({} layers, width {})", config.layers, config.width)},
        {"query", fmt::format("'{}' ({} tokens{})", query, ids.size(), merges.empty() ? ", built-in ids" : "")},
        {"short query: median / min", fmt::format("{:.2f} ms / {:.2f} ms", short_t.median_ms, short_t.min_ms)},
        {"77 tokens: median / min", fmt::format("{:.2f} ms / {:.2f} ms", full_t.median_ms, full_t.min_ms)},
    };
    if (!merges.empty()) {
        rows.emplace_back("tokenize: median", fmt::format("{:.1f} us", 1000 * tokenize_json["median_ms"].get<double>()));
        rows.emplace_back("text -> unit embedding: median", fmt::format("{:.2f} ms", text_t.median_ms));
    }
    rows.emplace_back("iterations", fmt::format("{} (77 tokens: {})", iterations, std::max(1, iterations / 4)));
    rows.emplace_back("weights built in", fmt::format("{:.1f} s", build_s));
    rows.emplace_back("peak memory", peak_mb >= 0 ? fmt::format("{:.0f} MB", peak_mb) : "n/a");
    rows.emplace_back("threads", "1 (Eigen::setNbThreads(1))");
    rows.emplace_back("Eigen SIMD", Eigen::SimdInstructionSetsInUse());
    rows.emplace_back("machine", fmt::format("{} (nproc {})", cpu_model(), available_cpus()));
    rows.emplace_back("git commit", LANGSVR_GIT_COMMIT);
    rows.emplace_back("date (UTC)", j["date_utc"].get<std::string>());
    fmt::print("\n");
    print_table(rows);
    write_json_atomic(json_path, j);
    fmt::print("\nresults written to {}\n", json_path);
    return 0;
}

}  // namespace

int main(int argc, char** argv) { return run_bench_main("bench_clip", kUsage, argc, argv, run); }
