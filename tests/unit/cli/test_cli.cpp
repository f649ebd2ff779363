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

#if defined(LANGSVR_TEST_HAS_HTTPLIB)
#include <httplib.h>
#endif
#include <nlohmann/json.hpp>
#include <signal.h>

#include <chrono>
#include <thread>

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
        CHECK_MESSAGE((name == "scene.ckpt" || name == "scene.lsvr" || name == "test_000.png" || name == "training.svg" ||
                       name == "training_log.csv" || name == "snapshots"),
                      "unexpected file " << name);
    }
    // The training pictures: the history (one row per progress report, the last at iteration
    // 20), its plot, and snapshots of the held-out view at 0 and every 2 iterations (20 / 10).
    const std::string log = read_file_text((fs::path(t.out) / "training_log.csv").string());
    CHECK(log.rfind("iteration,loss,psnr,voxels,elapsed_seconds\n", 0) == 0);
    CHECK(log.find("\n20,") != std::string::npos);
    CHECK(read_file_text((fs::path(t.out) / "training.svg").string()).find("<polyline") != std::string::npos);
    for (const char* snap : {"iter_000000.png", "iter_000010.png", "iter_000020.png"}) {
        const std::string path = (fs::path(t.out) / "snapshots" / snap).string();
        REQUIRE_MESSAGE(fs::is_regular_file(path), path);
        CHECK(read_image8(path).width == 32);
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

#if defined(LANGSVR_TEST_HAS_HTTPLIB)
TEST_CASE("langsvr serve answers the viewer's requests over HTTP and refuses bad ones") {
    REQUIRE_CLI();
    const TrainedScene& t = trained();
    REQUIRE(t.result.code == 0);
    const TempDir dir;
    const std::string log = dir.file("serve.log"), pid_file = dir.file("serve.pid");
    const std::string scene = (fs::path(t.out) / "scene.lsvr").string();
    const std::string cmd = fmt::format("'{}' serve '{}' --port 0 --backend cpu > '{}' 2>&1 & echo $! > '{}'", cli_path(), scene, log, pid_file);
    REQUIRE(std::system(cmd.c_str()) == 0);
    // The server prints its address once it listens (a sanitized build loads slowly).
    int port = 0;
    std::string printed;
    for (int i = 0; i < 600 && port == 0; ++i) {
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
        printed = fs::exists(log) ? read_file_text(log) : "";
        std::smatch m;
        if (std::regex_search(printed, m, std::regex(R"(serving http://127\.0\.0\.1:([0-9]+)/)"))) port = std::stoi(m[1].str());
    }
    const int pid = std::stoi(read_file_text(pid_file));
    struct KillAtExit {  // whatever fails below, the server does not outlive the test
        int pid;
        ~KillAtExit() { kill(pid, SIGTERM); }
    } killer{pid};
    INFO("server output:\n" << printed);
    REQUIRE(port > 0);
    httplib::Client http("127.0.0.1", port);
    http.set_read_timeout(120, 0);

    const auto page = http.Get("/");
    REQUIRE(page);
    CHECK(page->status == 200);
    CHECK(page->body.find("langsvr viewer") != std::string::npos);
    const auto info = http.Get("/api/info");
    REQUIRE(info);
    const nlohmann::json j = nlohmann::json::parse(info->body);
    CHECK(j["scene"] == true);
    CHECK(j["voxels"].get<size_t>() > 0);
    CHECK(j["backend"].get<std::string>().find("CPU") == 0);
    const std::string camera = "eye=0,-3,1&target=0,0,0&up=0,0,1&fov=50&width=48&height=32";
    for (const char* channel : {"rgb", "depth", "normal", "confidence"}) {
        const auto f = http.Get(fmt::format("/api/frame?channel={}&format=png&{}", channel, camera));
        REQUIRE(f);
        INFO(channel << ": " << f->body.substr(0, 200));
        CHECK(f->status == 200);
        CHECK(f->get_header_value("Content-Type") == "image/png");
        const Image8 img = decode_image8(reinterpret_cast<const uint8_t*>(f->body.data()), f->body.size(), channel);
        CHECK(img.width == 48);
        CHECK(img.height == 32);
    }
    const auto jpg = http.Get("/api/frame?channel=relevancy&query=red%20ball&" + camera);
    REQUIRE(jpg);
    CHECK(jpg->status == 200);
    CHECK(jpg->get_header_value("Content-Type") == "image/jpeg");
    CHECK(std::stod(jpg->get_header_value("X-Render-Ms")) >= 0);
    const auto q = http.Get("/api/query?text=red%20ball");
    REQUIRE(q);
    CHECK(q->status == 200);
    CHECK(nlohmann::json::parse(q->body)["text"] == "red ball");
    const auto ply = http.Get("/api/export?format=ply&text=red%20ball");
    REQUIRE(ply);
    CHECK(ply->status == 200);
    CHECK(ply->body.rfind("ply\n", 0) == 0);

    // Bad requests: 400 with a JSON message naming the problem; the server keeps serving.
    const std::vector<std::pair<std::string, std::string>> bad = {
        {"/api/frame?eye=0,0&target=0,0,0&up=0,0,1", "parameter eye"},
        {"/api/frame?channel=albedo&" + camera, "unknown channel 'albedo'"},
        {"/api/frame?channel=relevancy&" + camera, "needs a query text"},
        {"/api/frame?width=100000&" + camera.substr(0, camera.find("&width")), "parameter width"},
        {"/api/frame?format=gif&" + camera, "jpg or png"},
        {"/api/frame?eye=0,-3,0&target=0,0,0&up=0,1,0", "parallel to the viewing direction"},
        {"/api/frame?width=4096&height=4096&" + camera.substr(0, camera.find("&width")), "larger than the"},
        {"/api/query?text=", "empty"},
        {"/api/export?format=obj&text=ball", "not ply or glb"},
    };
    for (const auto& request : bad) {
        const std::string& path = request.first;  // named, not bound: clang 14 cannot capture bindings in INFO
        const std::string& fragment = request.second;
        const auto r = http.Get(path);
        REQUIRE(r);
        INFO(path << " -> " << r->body);
        CHECK(r->status == 400);
        CHECK(nlohmann::json::parse(r->body)["error"].get<std::string>().find(fragment) != std::string::npos);
    }
    const auto missing = http.Get("/snapshots/..%2Fscene.lsvr");
    REQUIRE(missing);
    CHECK(missing->status == 404);
    CHECK(http.Get("/api/info")->status == 200);
    // A second server on the same port is refused (not silently sharing it).
    const CliResult busy = run_cli(fmt::format("serve '{}' --port {}", scene, port));
    CHECK(busy.code == 1);
    CHECK(busy.err.find(fmt::format("cannot listen on 127.0.0.1:{}", port)) != std::string::npos);
    // A request naming another host (DNS rebinding) is refused.
    const auto foreign = http.Get("/api/info", {{"Host", "evil.example:80"}});
    REQUIRE(foreign);
    CHECK(foreign->status == 403);

    // A missing scene and a wrong invocation are reported, not crashed on.
    const CliResult none = run_cli("serve /nonexistent.lsvr --port 0");
    CHECK(none.code != 0);
    CHECK(none.err.find("/nonexistent.lsvr") != std::string::npos);
    const CliResult two = run_cli("serve a.lsvr b.lsvr");
    CHECK(two.code == 2);
}
#endif  // LANGSVR_TEST_HAS_HTTPLIB
