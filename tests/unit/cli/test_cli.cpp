// SPDX-License-Identifier: Apache-2.0
// End-to-end tests of the `langsvr` command-line tool: train, info, eval and render on a tiny
// procedural scene, and the exit codes and messages of bad invocations.
//
// The tool's path comes from the environment variable LANGSVR_CLI (CTest sets it to the built
// langsvr_cli target); without it every test here only prints a message and passes.
#include <doctest/doctest.h>
#include <fmt/format.h>

#include <sys/wait.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <regex>
#include <string>

#include "langsvr/image.h"
#include "langsvr/render/rasterizer_cuda.h"
#include "langsvr/train/trainer.h"
#include "langsvr/util/files.h"
#include "langsvr/util/system_info.h"
#include "test_support.h"

namespace fs = std::filesystem;
using namespace langsvr;
using langsvr::test::TempDir;
using namespace std::string_literals;

namespace {

const char* cli_path() {
    const char* p = std::getenv("LANGSVR_CLI");
    return p && *p ? p : nullptr;
}

#define REQUIRE_CLI()                                                                        \
    if (!cli_path()) {                                                                       \
        MESSAGE("LANGSVR_CLI is not set: skipping the command-line tests");                  \
        return;                                                                              \
    }

struct CliResult {
    int code = -1;       ///< exit status, -1 if killed by a signal
    std::string out, err;
    std::string all() const { return out + err; }
};

/// Runs `langsvr <args>` with stdout and stderr captured in files of a private folder.
CliResult run_cli(const std::string& args) {
    static TempDir logs;
    static std::atomic<int> counter{0};
    const int n = counter++;
    const std::string out = logs.file("out" + std::to_string(n) + ".log");
    const std::string err = logs.file("err" + std::to_string(n) + ".log");
    std::string cmd = "'";
    for (const std::string& part : {std::string(cli_path()), "' "s, args, " > '"s, out, "' 2> '"s, err, "'"s}) cmd += part;
    const int status = std::system(cmd.c_str());
    CliResult r;
    r.code = (status != -1 && WIFEXITED(status)) ? WEXITSTATUS(status) : -1;
    if (fs::exists(out)) r.out = read_file_text(out);
    if (fs::exists(err)) r.err = read_file_text(err);
    INFO("langsvr " << args << "\nstdout:\n" << r.out << "\nstderr:\n" << r.err);
    return r;
}

const std::string kData = "--data synth --synth-views 8 --synth-width 32 --synth-height 32";

/// One 20-iteration training run shared by the tests that read its output.
struct TrainedScene {
    TempDir dir;
    std::string out, ckpt;
    CliResult result;
    TrainedScene() {
        out = dir.file("run");
        ckpt = (fs::path(out) / "scene.ckpt").string();
        result = run_cli("train " + kData + " --iterations 20 --out '" + out + "'");
    }
};

const TrainedScene& trained() {
    static const TrainedScene t;
    return t;
}

/// The first floating-point number after `label` in `text`, or NaN.
double number_after(const std::string& text, const std::string& label) {
    std::smatch m;
    if (std::regex_search(text, m, std::regex(label + R"(\s+(-?[0-9]+(\.[0-9]+)?))"))) return std::stod(m[1].str());
    return std::nan("");
}

}  // namespace

TEST_CASE("langsvr train writes a checkpoint and held-out renders and prints held-out PSNR") {
    REQUIRE_CLI();
    const TrainedScene& t = trained();
    INFO("stdout:\n" << t.result.out << "\nstderr:\n" << t.result.err);
    CHECK(t.result.code == 0);
    CHECK(fs::is_regular_file(t.ckpt));
    CHECK(t.result.out.find("held-out views: 1") != std::string::npos);  // view 0 of 8 is held out
    const double psnr = number_after(t.result.out, "PSNR");
    CHECK(std::isfinite(psnr));
    CHECK(psnr > 5.0);
    CHECK(t.result.out.find("iter     20/20") != std::string::npos);
    CHECK(t.result.out.find("scene written to " + (fs::path(t.out) / "scene.lsvr").string()) != std::string::npos);
    CHECK(fs::is_regular_file(fs::path(t.out) / "scene.lsvr"));
    // The held-out render is a real image of the data's size.
    const std::string png = (fs::path(t.out) / "test_000.png").string();
    REQUIRE(fs::is_regular_file(png));
    const Image8 img = read_image8(png);
    CHECK(img.width == 32);
    CHECK(img.height == 32);
    // Nothing but the outputs is left in the folder (no temporary files).
    for (const auto& e : fs::directory_iterator(t.out)) {
        const std::string name = e.path().filename().string();
        CHECK_MESSAGE((name == "scene.ckpt" || name == "scene.lsvr" || name == "test_000.png"), "unexpected file " << name);
    }
}

TEST_CASE("langsvr train --resume continues from the checkpoint") {
    REQUIRE_CLI();
    const TrainedScene& t = trained();
    REQUIRE(t.result.code == 0);
    TempDir dir;
    const fs::path out = dir.path() / "copy";
    fs::create_directories(out);
    fs::copy_file(t.ckpt, out / "scene.ckpt");
    const CliResult r = run_cli("train " + kData + " --iterations 20 --resume --out '" + out.string() + "'");
    CHECK(r.code == 0);
    CHECK(r.out.find("at iteration 20") != std::string::npos);
    CHECK(r.out.find("iter ") == std::string::npos);  // nothing left to train
    // Same options, other run length: the checkpoint does not fit and the tool says so.
    const CliResult bad = run_cli("train " + kData + " --iterations 30 --resume --out '" + out.string() + "'");
    CHECK(bad.code != 0);
    CHECK(bad.err.find("scene.ckpt") != std::string::npos);
}

TEST_CASE("langsvr info prints the voxel count of a checkpoint") {
    REQUIRE_CLI();
    const TrainedScene& t = trained();
    REQUIRE(t.result.code == 0);
    const CliResult r = run_cli("info --scene '" + t.ckpt + "'");
    CHECK(r.code == 0);
    const VoxelScene scene = read_checkpoint_scene(t.ckpt);
    CHECK(number_after(r.out, "voxels") == double(scene.num_voxels()));
    CHECK(r.out.find("grid points " + std::to_string(scene.grid.num_points())) != std::string::npos);
    CHECK(r.out.find("SH degree " + std::to_string(scene.active_sh_degree)) != std::string::npos);
}

TEST_CASE("langsvr eval prints PSNR and SSIM that match the library's evaluation") {
    REQUIRE_CLI();
    const TrainedScene& t = trained();
    REQUIRE(t.result.code == 0);
    const CliResult r = run_cli("eval --scene '" + t.ckpt + "' " + kData);
    CHECK(r.code == 0);
    CHECK(r.out.find("held-out views: 1") != std::string::npos);
    const double psnr = number_after(r.out, "PSNR");
    CHECK(psnr == doctest::Approx(number_after(t.result.out, "PSNR")).epsilon(1e-3));
    CHECK(std::isfinite(number_after(r.out, "SSIM")));
    const CliResult train = run_cli("eval --scene '" + t.ckpt + "' " + kData + " --split train");
    CHECK(train.code == 0);
    CHECK(train.out.find("training views: 7") != std::string::npos);
}

TEST_CASE("langsvr render writes PNG and EXR files for every channel") {
    REQUIRE_CLI();
    const TrainedScene& t = trained();
    REQUIRE(t.result.code == 0);
    TempDir dir;
    const std::string out = dir.file("renders");
    const CliResult r = run_cli("render --scene '" + t.ckpt + "' " + kData + " --channels rgb,depth,median-depth,normal,feature,alpha --out '" + out + "'");
    CHECK(r.code == 0);
    const fs::path stem = fs::path(out) / "test_000";
    for (const char* suffix : {"_rgb.png", "_depth.exr", "_median_depth.exr", "_normal.exr", "_feature.exr", "_alpha.png"}) {
        CAPTURE(suffix);
        const std::string file = stem.string() + suffix;
        REQUIRE(fs::is_regular_file(file));
        const ImageF img = read_image_float(file);
        CHECK(img.width == 32);
        CHECK(img.height == 32);
    }
    CHECK(read_image_float(stem.string() + "_depth.exr").channels == 1);
    CHECK(read_image_float(stem.string() + "_normal.exr").channels == 3);
    CHECK(read_image_float(stem.string() + "_median_depth.exr").channels == 1);
    CHECK(read_image_float(stem.string() + "_feature.exr").channels == 32);  // the synth preset's latent size
    // The RGB render is the same image train wrote for the held-out view.
    CHECK(read_image8(stem.string() + "_rgb.png").data == read_image8((fs::path(t.out) / "test_000.png").string()).data);
    // Depth is positive where the room is seen (it is enclosed: everywhere, once trained).
    const ImageF depth = read_image_float(stem.string() + "_depth.exr");
    int positive = 0;
    for (float d : depth.data) positive += d > 0;
    CHECK(positive > 0);

    SUBCASE("one training view") {
        const std::string out2 = dir.file("one");
        const CliResult one = run_cli("render --scene '" + t.ckpt + "' " + kData + " --split train --view 3 --out '" + out2 + "'");
        CHECK(one.code == 0);
        CHECK(fs::is_regular_file(fs::path(out2) / "train_003_rgb.png"));
        CHECK_FALSE(fs::exists(fs::path(out2) / "train_000_rgb.png"));
    }
    SUBCASE("bad channel, split or view") {
        const CliResult ch = run_cli("render --scene '" + t.ckpt + "' " + kData + " --channels rgb,colour --out '" + out + "'");
        CHECK(ch.code == 2);
        CHECK(ch.err.find("colour") != std::string::npos);
        const CliResult sp = run_cli("render --scene '" + t.ckpt + "' " + kData + " --split val --out '" + out + "'");
        CHECK(sp.code == 2);
        CHECK(sp.err.find("--split") != std::string::npos);
        const CliResult vw = run_cli("render --scene '" + t.ckpt + "' " + kData + " --view 5 --out '" + out + "'");
        CHECK(vw.code == 2);
        CHECK(vw.err.find("--view 5") != std::string::npos);
    }
}

TEST_CASE("bad invocations exit non-zero with a message naming the problem") {
    REQUIRE_CLI();
    SUBCASE("unknown option") {
        const CliResult r = run_cli("train --bogus");
        CHECK(r.code == 2);
        CHECK(r.err.find("--bogus") != std::string::npos);
    }
    SUBCASE("missing scene file") {
        const CliResult r = run_cli("info --scene /nonexistent");
        CHECK(r.code != 0);
        CHECK(r.err.find("/nonexistent") != std::string::npos);
    }
    SUBCASE("a file that is not a checkpoint") {
        TempDir dir;
        const std::string file = dir.file("notes.txt");
        langsvr::test::write_file(file, "not a checkpoint at all, but long enough to have a header");
        const CliResult r = run_cli("info --scene '" + file + "'");
        CHECK(r.code != 0);
        CHECK(r.err.find(file) != std::string::npos);
    }
    SUBCASE("missing required option") {
        const CliResult r = run_cli("train --data synth");
        CHECK(r.code == 2);
        CHECK(r.err.find("--out") != std::string::npos);
    }
    SUBCASE("option without its value") {
        const CliResult r = run_cli("info --scene");
        CHECK(r.code == 2);
        CHECK(r.err.find("--scene") != std::string::npos);
    }
    SUBCASE("non-integer value") {
        TempDir dir;
        const CliResult r = run_cli("train " + kData + " --iterations many --out '" + dir.file("x") + "'");
        CHECK(r.code == 2);
        CHECK(r.err.find("--iterations") != std::string::npos);
        CHECK(r.err.find("many") != std::string::npos);
    }
    SUBCASE("bad data spec") {
        const CliResult r = run_cli("eval --scene /nonexistent --data synth:abc");
        CHECK(r.code != 0);
        CHECK(r.err.find("/nonexistent") != std::string::npos);  // the scene is read first
    }
    SUBCASE("unknown command and no command") {
        const CliResult r = run_cli("frobnicate");
        CHECK(r.code == 2);
        CHECK(r.err.find("frobnicate") != std::string::npos);
        const CliResult none = run_cli("");
        CHECK(none.code == 2);
        CHECK(none.err.find("usage") != std::string::npos);
        const CliResult help = run_cli("--help");
        CHECK(help.code == 0);
        CHECK(help.out.find("usage") != std::string::npos);
    }
}

TEST_CASE("langsvr synth writes a room that train and eval-ovs run on as on a real capture") {
    REQUIRE_CLI();
    TempDir dir;
    const std::string room = dir.file("room"), out = dir.file("scene"), json = dir.file("ovs.json");
    const CliResult s = run_cli("synth --out '" + room + "' --views 8 --width 32 --height 32 --eval-views 1 --eval-size 96");
    REQUIRE(s.code == 0);
    CHECK(fs::exists(fs::path(room) / "language_features" / "synth_00001_f.npy"));
    CHECK(fs::exists(fs::path(room) / "labels" / "eval_00000.json"));
    const CliResult t = run_cli("train --data '" + room + "' --iterations 20 --out '" + out + "'");
    REQUIRE(t.code == 0);
    CHECK(t.out.find("pca codec:") != std::string::npos);  // language features were found on disk
    const std::string scene = (fs::path(out) / "scene.lsvr").string();
    const CliResult e = run_cli("eval-ovs --scene '" + scene + "' --labels '" + room + "/labels' --cameras '" + room +
                                "/transforms_eval.json' --json '" + json + "'");
    REQUIRE(e.code == 0);
    CHECK(e.out.find("localization accuracy") != std::string::npos);
    const std::string report = read_file_text(json);
    CHECK(report.find("\"mean_miou\"") != std::string::npos);
    CHECK(report.find("\"per_pair\"") != std::string::npos);
    // One label folder per scene; labels whose frames have no camera name the file.
    const CliResult pairs = run_cli("eval-ovs --scene '" + scene + "' --scene '" + scene + "' --labels '" + room + "/labels'");
    CHECK(pairs.code == 2);
    CHECK(pairs.err.find("give one label folder per scene") != std::string::npos);
    const CliResult nocam = run_cli("eval-ovs --scene '" + scene + "' --labels '" + room + "/labels'");
    CHECK(nocam.code != 0);
    CHECK(nocam.err.find("no camera named 'eval_00000'") != std::string::npos);
}

TEST_CASE("langsvr mesh writes the surface, and with --query one glTF node per matching object") {
    REQUIRE_CLI();
    TempDir dir;
    // Long enough (200 iterations) for opaque surfaces, with the room's language features.
    const std::string run = dir.file("run");
    REQUIRE(run_cli("train " + kData + " --iterations 200 --out '" + run + "'").code == 0);
    const std::string scene = (fs::path(run) / "scene.lsvr").string();
    const std::string glb = dir.file("room.glb"), ply = dir.file("room.ply"), ball = dir.file("ball.gltf");
    const CliResult m = run_cli("mesh --scene '" + scene + "' --out '" + glb + "'");
    CHECK(m.code == 0);
    std::smatch counts;
    REQUIRE(std::regex_search(m.out, counts, std::regex(R"(([0-9]+) vertices, ([0-9]+) triangles)")));
    CHECK(std::stol(counts[1].str()) > 0);
    CHECK(std::stol(counts[2].str()) > 0);
    const std::vector<uint8_t> bytes = read_file_bytes(glb);
    REQUIRE(bytes.size() > 12);
    CHECK(std::string(bytes.begin(), bytes.begin() + 4) == "glTF");
    CHECK(run_cli("mesh --scene '" + scene + "' --out '" + ply + "' " + kData).code == 0);  // cameras from --data
    CHECK(read_file_text(ply).rfind("ply\n", 0) == 0);
    const CliResult q = run_cli("mesh --scene '" + scene + "' --query 'red ball' --out '" + ball + "'");
    CHECK(q.code == 0);
    CHECK(q.out.find("rest:") != std::string::npos);
    // The parts split the surface: their triangles add up to the whole mesh's. (This tiny scene is
    // too coarse to promise that the ball's voxels carry surface triangles.)
    long parts_total = 0;
    const std::regex part_line(R"(" (instance_[0-9]+|rest): ([0-9]+) triangles)");
    for (auto it = std::sregex_iterator(q.out.begin(), q.out.end(), part_line); it != std::sregex_iterator(); ++it)
        parts_total += std::stol((*it)[2].str());
    CHECK(parts_total == std::stol(counts[2].str()));
    const std::string gltf = read_file_text(ball);
    CHECK(gltf.find("\"rest\"") != std::string::npos);
    CHECK(gltf.find("_RELEVANCY") != std::string::npos);

    const CliResult bad = run_cli("mesh --scene '" + scene + "' --out '" + dir.file("room.obj") + "'");
    CHECK(bad.code == 2);
    CHECK(bad.err.find("room.obj") != std::string::npos);
    const CliResult missing = run_cli("mesh --scene '" + dir.file("none.lsvr") + "' --out '" + glb + "'");
    CHECK(missing.code != 0);
    CHECK(missing.err.find("none.lsvr") != std::string::npos);
}

TEST_CASE("langsvr doctor reports the build, CPU, memory and GPU") {
    REQUIRE_CLI();
    const CliResult r = run_cli("doctor --threads 3");
    REQUIRE(r.code == 0);
    for (const char* section : {"build", "cpu", "memory", "gpu", "compiler", "threads"}) CHECK(r.out.find(section) != std::string::npos);
    CHECK(r.out.find("3 (LANGSVR_NUM_THREADS=3)") != std::string::npos);
    const BuildInfo build = build_info();
    CHECK(r.out.find(build.version) != std::string::npos);
    CHECK(r.out.find(build.compiler) != std::string::npos);
    // A problem always comes with its fix; the summary counts them.
    size_t fixes = 0;
    for (size_t at = r.out.find("fix: "); at != std::string::npos; at = r.out.find("fix: ", at + 1)) ++fixes;
    if (fixes == 0)
        CHECK(r.out.find("everything langsvr needs is in place") != std::string::npos);
    else
        CHECK(r.out.find(fmt::format("{} problem", fixes)) != std::string::npos);
    std::string reason;
    if (!raster::cuda_device_available(&reason)) {
        const CliResult gpu = run_cli("doctor --require-gpu");
        CHECK(gpu.code == 1);
        if (!build.with_cuda) CHECK(gpu.out.find("built without CUDA") != std::string::npos);
    }
    CHECK(run_cli("doctor --bogus").code == 2);
}
