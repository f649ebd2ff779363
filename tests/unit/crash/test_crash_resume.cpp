// SPDX-License-Identifier: Apache-2.0
// Crash safety of `langsvr train`: the real tool is started, killed with SIGKILL at seeded
// pseudo-random moments (half of them just after one of its files starts being written, a few
// after its final checkpoint), and resumed with --resume until it finishes. After every kill
// each file with a final name loads completely; the only other files are the killed writers'
// temporary files, which the next run removes. The finished scene equals that of an
// uninterrupted run bit for bit (docs/training.md claims exact resume at a fixed thread count;
// every run here uses --threads 2).
//
// The tool's path comes from LANGSVR_CLI (CTest sets it); without it the test only prints a
// message and passes.
#include <doctest/doctest.h>

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <random>
#include <regex>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "langsvr/image.h"
#include "langsvr/io/lsvr_file.h"
#include "langsvr/train/data_source.h"
#include "langsvr/train/trainer.h"
#include "langsvr/train/training_report.h"
#include "langsvr/util/files.h"
#include "test_support.h"

extern char** environ;

namespace fs = std::filesystem;
using namespace langsvr;
using langsvr::test::TempDir;
using Clock = std::chrono::steady_clock;

namespace {

// The run: small enough that one uninterrupted run takes a few seconds on 2 cores, with a
// checkpoint every few iterations so that kills land during checkpoint writes.
constexpr int kIterations = 100;
constexpr int kCheckpointEvery = 3;
constexpr int kSynthViews = 8, kSynthSize = 32;
constexpr int kMaxRounds = 50;  // killed runs until one finishes first; in practice 25-40
constexpr int kMinKills = 8;
constexpr uint32_t kSeed = 20240607;

const char* cli_path() {
    const char* p = std::getenv("LANGSVR_CLI");
    return p && *p ? p : nullptr;
}

std::vector<std::string> train_args(const fs::path& out, bool resume) {
    std::vector<std::string> a = {cli_path(), "train", "--data", "synth", "--synth-views", std::to_string(kSynthViews),
                                  "--synth-width", std::to_string(kSynthSize), "--synth-height", std::to_string(kSynthSize),
                                  "--iterations", std::to_string(kIterations), "--checkpoint-every",
                                  std::to_string(kCheckpointEvery), "--log-every", std::to_string(kIterations),
                                  "--threads", "2", "--out", out.string()};
    if (resume) a.push_back("--resume");
    return a;
}

/// Starts the tool with stdout and stderr appended to `log`.
pid_t spawn(const std::vector<std::string>& args, const std::string& log) {
    std::vector<char*> argv;
    for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    posix_spawn_file_actions_t actions;
    REQUIRE(posix_spawn_file_actions_init(&actions) == 0);
    REQUIRE(posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644) == 0);
    REQUIRE(posix_spawn_file_actions_adddup2(&actions, STDOUT_FILENO, STDERR_FILENO) == 0);
    pid_t pid = -1;
    const int rc = posix_spawn(&pid, argv[0], &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    REQUIRE(rc == 0);
    return pid;
}

int wait_for(pid_t pid) {
    int status = 0;
    REQUIRE(waitpid(pid, &status, 0) == pid);
    return status;
}

/// Whether `pid` has not exited yet (it is left to be reaped by wait_for).
bool running(pid_t pid) {
    siginfo_t info{};
    return waitid(P_PID, id_t(pid), &info, WEXITED | WNOHANG | WNOWAIT) == 0 && info.si_pid == 0;
}

bool exited_ok(int status) { return WIFEXITED(status) && WEXITSTATUS(status) == 0; }

/// The temporary files ("NAME.tmp-PID-XXXXXXXX") of process `pid` in `dir` for the files a
/// kill aims at: the checkpoint, the render and the scene. The training log and plot are left
/// out: they are rewritten at every progress report, and counting them made the k-th write
/// mostly a log write, so that kills rarely followed a completed checkpoint.
std::set<std::string> kill_target_writes_of(const fs::path& dir, pid_t pid) {
    const std::string tag = ".tmp-" + std::to_string(pid) + "-";
    std::set<std::string> names;
    std::error_code ec;
    for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
        const std::string name = it->path().filename().string();
        const bool target = name.rfind("scene.ckpt", 0) == 0 || name.rfind("test_000.png", 0) == 0 || name.rfind("scene.lsvr", 0) == 0;
        if (target && name.find(tag) != std::string::npos) names.insert(name);
    }
    return names;
}

/// The scene with the one field that legitimately differs between runs (the creation time)
/// blanked, encoded: equal bytes mean equal scenes.
std::vector<uint8_t> normalized_encoding(Scene scene) {
    scene.metadata.erase("created_utc");
    return encode_scene(scene);
}

/// What the checks after a kill remember.
struct Progress {
    int checkpoint_iteration = 0;  ///< of the last valid scene.ckpt seen
    int temp_files_seen = 0;       ///< kills that left their own temporary file (killed mid-write)
    int checkpoints_advanced = 0;  ///< kills after which scene.ckpt was further than before
};

/// After a kill: every final-named file loads completely and validly, every other file is a
/// temporary file of a killed writer, named after a final file.
/// `just_killed`: the run killed last (its temporary files count in progress), or -1.
void check_folder(const fs::path& dir, Trainer& loader, const std::set<pid_t>& killed, pid_t just_killed, Progress& progress) {
    const std::set<std::string> finals = {"scene.ckpt", "scene.lsvr", "test_000.png", "training.svg", "training_log.csv"};
    const std::regex temp_pattern(R"((.+)\.tmp-([0-9]+)-[0-9a-f]{8})");
    const std::regex snapshot_pattern(R"(iter_[0-9]{6}\.png)");
    bool left_temp = false;
    // A file that is not an output must be a temporary file of an output, by a killed writer.
    auto check_temporary = [&](const std::string& name, auto&& is_output) {
        std::smatch m;
        REQUIRE_MESSAGE(std::regex_match(name, m, temp_pattern), "a file that is neither an output nor a temporary file");
        CHECK_MESSAGE(is_output(m[1].str()), "a temporary file of something that is not an output");
        const pid_t writer = pid_t(std::stoll(m[2].str()));
        CHECK_MESSAGE(killed.count(writer) == 1, "a temporary file of a writer that was not killed");
        left_temp |= writer == just_killed;
    };
    for (const auto& e : fs::directory_iterator(dir)) {
        const std::string name = e.path().filename().string();
        CAPTURE(name);
        if (finals.count(name)) continue;
        if (name == "snapshots" && e.is_directory()) {
            // The training pictures' snapshots: whole PNGs, or a killed writer's temporary file.
            for (const auto& f : fs::directory_iterator(e.path())) {
                const std::string snap = f.path().filename().string();
                CAPTURE(snap);
                if (std::regex_match(snap, snapshot_pattern)) {
                    CHECK_NOTHROW(read_image8(f.path().string()));
                    continue;
                }
                check_temporary(snap, [&](const std::string& base) { return std::regex_match(base, snapshot_pattern); });
            }
            continue;
        }
        check_temporary(name, [&](const std::string& base) { return finals.count(base) == 1; });
    }
    if (fs::exists(dir / "training_log.csv")) CHECK_NOTHROW(read_training_log((dir / "training_log.csv").string()));
    if (fs::exists(dir / "training.svg")) CHECK(read_file_text((dir / "training.svg").string()).find("</svg>") != std::string::npos);
    progress.temp_files_seen += left_temp;

    const fs::path ckpt = dir / "scene.ckpt";
    if (fs::exists(ckpt)) {
        // The full load checks the fingerprint, every table, the state and the trailer.
        REQUIRE_NOTHROW(loader.load_checkpoint(ckpt.string()));
        const int it = loader.state().iteration;
        CHECK((it % kCheckpointEvery == 0 || it == kIterations));
        CHECK(it >= progress.checkpoint_iteration);  // a checkpoint never goes back
        CHECK(it <= kIterations);
        CHECK_NOTHROW(read_checkpoint_scene(ckpt.string()));
        progress.checkpoints_advanced += it > progress.checkpoint_iteration;
        progress.checkpoint_iteration = it;
    }
    const fs::path lsvr = dir / "scene.lsvr";
    if (fs::exists(lsvr)) {
        // Only a finished run writes it.
        Scene s;
        REQUIRE_NOTHROW(s = read_scene_file(lsvr.string()));
        CHECK(s.metadata["iterations_done"] == kIterations);
        CHECK(s.language.has_value());
    }
    const fs::path png = dir / "test_000.png";
    if (fs::exists(png)) {
        Image8 img;
        REQUIRE_NOTHROW(img = read_image8(png.string()));
        CHECK(img.width == kSynthSize);
        CHECK(img.height == kSynthSize);
    }
}

}  // namespace

TEST_CASE("langsvr train killed with SIGKILL at random moments resumes to the uninterrupted run's scene") {
    if (!cli_path()) {
        MESSAGE("LANGSVR_CLI is not set: skipping the crash test");
        return;
    }
    TempDir dir;
    const std::string log = dir.file("train.log");
    INFO("tool output in " << log << " (kept only while the test runs); seed " << kSeed);

    // The reference: one uninterrupted run.
    const fs::path ref = dir.path() / "ref";
    const auto ref_start = Clock::now();
    REQUIRE(exited_ok(wait_for(spawn(train_args(ref, false), log))));
    const double ref_seconds = std::chrono::duration<double>(Clock::now() - ref_start).count();
    MESSAGE("uninterrupted run: " << ref_seconds << " s");

    // A trainer for the same data and options as the tool's, to load its checkpoints fully.
    DataSourceOptions data_options;
    data_options.synth_views = kSynthViews;
    data_options.synth_width = kSynthSize;
    data_options.synth_height = kSynthSize;
    const Dataset data = open_dataset("synth", data_options);
    TrainOptions options = default_train_options(data, kIterations);
    options.seed = 1;  // the tool's default
    Trainer loader(data, options);

    // The killed runs. Even kills come after a random time of up to a fifth of a whole run
    // (the start, dataset and codec fit included); odd kills wait until the run has started
    // writing its k-th file (k random in 1..3: a checkpoint, the render or the scene), then a
    // random fraction of a millisecond, so that they land inside or just after a write. Each
    // kill thus costs a fraction of the run. Rounds go on until a run ends before its kill.
    const fs::path out = dir.path() / "killed";
    std::mt19937 rng(kSeed);
    std::uniform_real_distribution<double> random_delay(0.0, ref_seconds / 5);
    std::uniform_int_distribution<int> nth_write(1, 3), write_delay_us(0, 1000);
    std::set<pid_t> killed;
    Progress progress;
    int kills = 0, kills_at_end = 0;  // kills_at_end: after the final checkpoint
    int end_rounds = 0;
    bool finished = false;
    for (int round = 0; round < kMaxRounds && !finished; ++round) {
        CAPTURE(round);
        const pid_t pid = spawn(train_args(out, round > 0), log);
        // From 80% of the run on, the next two rounds wait for the writes that follow the final
        // checkpoint (the render, then the scene). An earlier round does not finish the run (at
        // the reference run's speed): a random delay, a fifth of a whole run with its start, is
        // too short to train the last fifth, and an odd round waits for 3 writes at most.
        std::string end_file;
        if (progress.checkpoint_iteration >= kIterations * 8 / 10 && end_rounds < 2)
            end_file = end_rounds++ == 0 ? "test_000.png" : "scene.lsvr";
        if (end_file.empty() && round % 2 == 0) {
            std::this_thread::sleep_for(std::chrono::duration<double>(random_delay(rng)));
        } else {
            // Polling, not a sleep for synchronization: the kill time is what is being varied.
            const size_t writes = size_t(nth_write(rng));
            const auto deadline = Clock::now() + std::chrono::duration<double>(10 * ref_seconds + 10);
            std::set<std::string> seen;
            auto done_waiting = [&] {
                if (end_file.empty()) return seen.size() >= writes;
                for (const std::string& name : seen)
                    if (name.rfind(end_file, 0) == 0) return true;
                return false;
            };
            while (!done_waiting() && Clock::now() < deadline && running(pid)) {
                for (const std::string& name : kill_target_writes_of(out, pid)) seen.insert(name);
                std::this_thread::sleep_for(std::chrono::microseconds(200));
            }
            std::this_thread::sleep_for(std::chrono::microseconds(write_delay_us(rng)));
        }
        kill(pid, SIGKILL);
        const int status = wait_for(pid);
        if (WIFSIGNALED(status)) {
            CHECK(WTERMSIG(status) == SIGKILL);
            killed.insert(pid);
            ++kills;
        } else {
            CHECK(exited_ok(status));  // finished before the kill came
            finished = true;
        }
        if (fs::exists(out)) check_folder(out, loader, killed, WIFSIGNALED(status) ? pid : -1, progress);
        kills_at_end += WIFSIGNALED(status) && progress.checkpoint_iteration == kIterations;
    }
    MESSAGE(kills << " kills (" << progress.temp_files_seen << " left a temporary file, " << progress.checkpoints_advanced
                  << " after new checkpoints, " << kills_at_end << " after the last one); "
                  << (finished ? "a run then finished" : "resuming to the end"));
    CHECK(kills >= kMinKills);
    // The seeded schedule must have exercised what it is for: kills in the middle of training,
    // in the middle of a write, and after the final checkpoint.
    CHECK(progress.checkpoints_advanced >= 2);
    CHECK(progress.temp_files_seen >= 1);
    // Whether a kill lands after the final checkpoint depends on the machine's load between the
    // reference run and the killed ones (a faster round can finish the run first): report it.
    WARN(kills_at_end >= 1);

    // Resume, without kills now, to the end.
    if (!finished) REQUIRE(exited_ok(wait_for(spawn(train_args(out, true), log))));

    // Finished: only the outputs are left, the stale temporary files are gone.
    std::set<std::string> names;
    for (const auto& e : fs::directory_iterator(out)) names.insert(e.path().filename().string());
    std::string listing;
    for (const std::string& name : names) listing.append(" ").append(name);
    INFO("files:" << listing);
    CHECK(names == std::set<std::string>{"scene.ckpt", "scene.lsvr", "snapshots", "test_000.png", "training.svg", "training_log.csv"});
    for (const auto& e : fs::directory_iterator(out / "snapshots")) {
        INFO("snapshot " << e.path().filename().string());
        CHECK(e.path().filename().string().find(".tmp-") == std::string::npos);
    }
    // The resumed runs kept the training history: one row per progress report up to the end.
    const std::vector<TrainingRecord> history = read_training_log((out / "training_log.csv").string());
    REQUIRE_FALSE(history.empty());
    CHECK(history.back().iteration == kIterations);
    for (size_t i = 1; i < history.size(); ++i) CHECK(history[i].iteration > history[i - 1].iteration);
    check_folder(out, loader, killed, -1, progress);
    CHECK(loader.state().iteration == kIterations);

    // Exact resume: the same scene as the uninterrupted run, bit for bit, and the same render.
    const Scene resumed = read_scene_file((out / "scene.lsvr").string());
    const Scene reference = read_scene_file((ref / "scene.lsvr").string());
    CHECK(resumed.metadata["iterations_done"] == kIterations);
    CHECK(resumed.voxels.num_voxels() == reference.voxels.num_voxels());
    CHECK(resumed.voxels.fields.density == reference.voxels.fields.density);
    CHECK(normalized_encoding(resumed) == normalized_encoding(reference));
    CHECK(read_file_bytes((out / "test_000.png").string()) == read_file_bytes((ref / "test_000.png").string()));
}
