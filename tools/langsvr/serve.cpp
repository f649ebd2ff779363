// SPDX-License-Identifier: Apache-2.0
#include "serve.h"

#include <fmt/format.h>
#include <httplib.h>
#include <sys/socket.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <atomic>
#include <chrono>
#include <semaphore>
#include <stdexcept>
#include <thread>

#include "cli_args.h"
#include "commands.h"
#include "langsvr/util/files.h"
#include "viewer_page.h"  // kViewerPage, generated from viewer/index.html

namespace langsvr::cli {

namespace fs = std::filesystem;

namespace {

constexpr int kMaxFrameSide = 4096;
/// A frame's pixels are capped too (3840 x 2160): the rasterizer's float buffers grow with them.
constexpr double kMaxFramePixels = 3840.0 * 2160.0;
/// Frames rendered at once; more requests wait (each CPU render already uses every thread).
constexpr int kMaxConcurrentRenders = 2;
constexpr int kJpegQuality = 88;

void reply_error(httplib::Response& res, int http_status, const std::string& message) {
    res.status = http_status;
    res.set_content(nlohmann::json{{"error", message}}.dump(), "application/json");
}

void reply_json(httplib::Response& res, const nlohmann::json& j) {
    res.set_header("Cache-Control", "no-store");
    res.set_content(j.dump(), "application/json");
}

std::string param(const httplib::Request& req, const char* name, const std::string& fallback = "") {
    return req.has_param(name) ? req.get_param_value(name) : fallback;
}

Vec3d vec3_param(const httplib::Request& req, const char* name) {
    const std::string text = param(req, name);
    Vec3d v{};
    char tail = 0;
    if (std::sscanf(text.c_str(), "%lf,%lf,%lf%c", &v.x, &v.y, &v.z, &tail) != 3 || !std::isfinite(v.x) || !std::isfinite(v.y) ||
        !std::isfinite(v.z))
        throw Error(Status::invalid_argument, fmt::format("parameter {}='{}' is not three finite numbers x,y,z", name, text.substr(0, 80)));
    return v;
}

double number_param(const httplib::Request& req, const char* name, double fallback, double lo, double hi) {
    if (!req.has_param(name)) return fallback;
    const std::string text = req.get_param_value(name);
    char* end = nullptr;
    const double v = std::strtod(text.c_str(), &end);
    if (text.empty() || *end != '\0' || !(v >= lo && v <= hi))
        throw Error(Status::invalid_argument, fmt::format("parameter {}='{}' is not a number in [{}, {}]", name, text.substr(0, 80), lo, hi));
    return v;
}

/// The camera a frame request describes: eye, target, up, horizontal field of view, size.
Camera camera_of(const httplib::Request& req) {
    const Vec3d eye = vec3_param(req, "eye"), target = vec3_param(req, "target"), up = vec3_param(req, "up");
    if (norm(target - eye) < 1e-12) throw Error(Status::invalid_argument, "eye and target are the same point");
    if (norm(cross(target - eye, up)) <= 1e-9 * norm(target - eye) * norm(up))
        throw Error(Status::invalid_argument, "parameter up is zero or parallel to the viewing direction (target - eye)");
    const double fov = number_param(req, "fov", 50, 1, 170);
    const int width = int(number_param(req, "width", 640, 8, kMaxFrameSide));
    const int height = int(number_param(req, "height", 360, 8, kMaxFrameSide));
    if (double(width) * height > kMaxFramePixels)
        throw Error(Status::invalid_argument, fmt::format("a {}x{} frame is larger than the {:.0f} pixels a frame may have", width, height,
                                                          kMaxFramePixels));
    return Camera::look_at(eye, target, up, width, height, fov * 3.14159265358979323846 / 180.0);
}

/// No scene is loaded yet (training runs): 503, try again later.
struct NoScene : std::runtime_error {
    NoScene() : std::runtime_error("no scene is loaded yet: training is still running") {}
};

/// Runs a handler, turning library errors into replies with the message: 400 for a bad request,
/// 501 for what this scene or build cannot do, 503 before a scene is loaded, 500 otherwise.
template <class Handler>
auto guarded(Handler handler) {
    return [handler](const httplib::Request& req, httplib::Response& res) {
        try {
            handler(req, res);
        } catch (const NoScene& e) {
            reply_error(res, 503, e.what());
        } catch (const Error& e) {
            reply_error(res, e.status() == Status::invalid_argument ? 400 : e.status() == Status::unsupported ? 501 : 500, e.what());
        } catch (const std::exception& e) {
            reply_error(res, 500, e.what());
        }
    };
}

/// Only plain file names inside snapshots/ are served.
bool is_plain_file_name(const std::string& name) {
    if (name.empty() || name.size() > 128 || name[0] == '.') return false;
    for (char c : name)
        if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-' || c == '.')) return false;
    return true;
}

}  // namespace

struct ViewerServer::Impl {
    httplib::Server http;
    std::string host;
    int port = 0;
    std::thread thread;
    std::atomic<bool> listen_returned{false};
    std::counting_semaphore<kMaxConcurrentRenders> renders{kMaxConcurrentRenders};

    std::mutex mutex;  // guards viewer, name, training
    std::shared_ptr<viewer::SceneViewer> viewer;
    std::string name;
    std::shared_ptr<TrainingStatus> training;

    std::shared_ptr<viewer::SceneViewer> current_viewer() {
        std::lock_guard<std::mutex> lock(mutex);
        return viewer;
    }
    std::shared_ptr<viewer::SceneViewer> require_viewer() {
        auto v = current_viewer();
        if (!v) throw NoScene();
        return v;
    }
    std::shared_ptr<TrainingStatus> current_training() {
        std::lock_guard<std::mutex> lock(mutex);
        return training;
    }
    void add_routes();
};

/// Requests must name this server in their Host header: a web page elsewhere that resolves its
/// own name to 127.0.0.1 (DNS rebinding) cannot then read the scene through the victim's browser.
bool host_allowed(const std::string& host_header, const std::string& bound_host, int port) {
    // Bound to all addresses: the user chose to serve the network; any host name is theirs.
    if (bound_host == "0.0.0.0" || bound_host == "::") return true;
    std::string name = host_header;
    const std::string suffix = fmt::format(":{}", port);
    if (name.size() > suffix.size() && name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0)
        name.resize(name.size() - suffix.size());
    return name == bound_host || name == "127.0.0.1" || name == "localhost" || name == "[::1]";
}

void ViewerServer::Impl::add_routes() {
    http.set_pre_routing_handler([this](const httplib::Request& req, httplib::Response& res) {
        if (host_allowed(req.get_header_value("Host"), host, port)) return httplib::Server::HandlerResponse::Unhandled;
        reply_error(res, 403, "the Host header does not name this server (" + req.get_header_value("Host").substr(0, 80) + ")");
        return httplib::Server::HandlerResponse::Handled;
    });
    http.Get("/", [](const httplib::Request&, httplib::Response& res) { res.set_content(kViewerPage, "text/html; charset=utf-8"); });
    http.Get("/api/info", guarded([this](const httplib::Request&, httplib::Response& res) {
        auto v = current_viewer();
        if (!v) {
            reply_json(res, {{"scene", false}, {"message", "no scene yet: training is running"}});
            return;
        }
        nlohmann::json j = v->info();
        j["scene"] = true;
        std::lock_guard<std::mutex> lock(mutex);
        j["name"] = name;
        reply_json(res, j);
    }));
    http.Get("/api/frame", guarded([this](const httplib::Request& req, httplib::Response& res) {
        auto v = require_viewer();
        viewer::FrameRequest f;
        f.camera = camera_of(req);
        f.channel = viewer::parse_channel(param(req, "channel", "rgb"));
        f.query = param(req, "query");
        f.draw_box = param(req, "box", "1") != "0";
        const std::string format = param(req, "format", "jpg");
        if (format != "jpg" && format != "png") throw Error(Status::invalid_argument, "format must be jpg or png");
        renders.acquire();
        struct Release {
            std::counting_semaphore<kMaxConcurrentRenders>& s;
            ~Release() { s.release(); }
        } release{renders};
        const viewer::Frame frame = v->render(f);
        const std::vector<uint8_t> bytes = format == "png" ? encode_png(frame.image, "frame") : encode_jpeg(frame.image, kJpegQuality, "frame");
        res.set_header("Cache-Control", "no-store");
        res.set_header("X-Render-Ms", fmt::format("{:.1f}", frame.render_ms));
        res.set_header("X-Frame-Ms", fmt::format("{:.1f}", frame.total_ms));
        res.set_content(reinterpret_cast<const char*>(bytes.data()), bytes.size(), format == "png" ? "image/png" : "image/jpeg");
    }));
    http.Get("/api/query", guarded([this](const httplib::Request& req, httplib::Response& res) {
        reply_json(res, viewer::to_json(*require_viewer()->query(param(req, "text"))));
    }));
    http.Get("/api/export", guarded([this](const httplib::Request& req, httplib::Response& res) {
        const std::string format = param(req, "format", "glb");
        const std::vector<uint8_t> bytes = require_viewer()->export_matches(param(req, "text"), format);
        res.set_header("Content-Disposition", fmt::format("attachment; filename=\"match.{}\"", format));
        res.set_content(reinterpret_cast<const char*>(bytes.data()), bytes.size(),
                        format == "glb" ? "model/gltf-binary" : "application/octet-stream");
    }));
    http.Get("/api/training", guarded([this](const httplib::Request&, httplib::Response& res) {
        auto t = current_training();
        if (!t) {
            reply_json(res, {{"training", false}});
            return;
        }
        nlohmann::json records = nlohmann::json::array();
        std::lock_guard<std::mutex> lock(t->mutex);
        // JSON has no infinity or NaN (nlohmann writes null): a perfect fit's PSNR is sent as 100 dB,
        // the training log's cap.
        auto finite = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
        for (const TrainingRecord& r : t->records)
            records.push_back({{"iteration", r.iteration}, {"loss", finite(r.loss)}, {"psnr", finite(std::min(r.psnr, 100.0))},
                               {"voxels", r.voxels}, {"elapsed_seconds", r.elapsed_seconds}});
        reply_json(res, {{"training", true}, {"running", t->running}, {"total", t->total}, {"records", records},
                         {"snapshot", t->latest_snapshot}, {"message", t->message}, {"scene_ready", current_viewer() != nullptr}});
    }));
    http.Get("/training.svg", guarded([this](const httplib::Request&, httplib::Response& res) {
        auto t = current_training();
        if (!t) throw Error(Status::invalid_argument, "no training run is being served");
        std::vector<TrainingRecord> records;
        {
            std::lock_guard<std::mutex> lock(t->mutex);
            records = t->records;
        }
        res.set_header("Cache-Control", "no-store");
        res.set_content(training_plot_svg(records, "langsvr training"), "image/svg+xml");
    }));
    http.Get(R"(/snapshots/([^/]+))", guarded([this](const httplib::Request& req, httplib::Response& res) {
        auto t = current_training();
        const std::string file = req.matches[1];
        if (!t || !is_plain_file_name(file)) {
            reply_error(res, 404, "no such snapshot");
            return;
        }
        const fs::path path = fs::path(t->output_folder) / "snapshots" / file;
        if (!fs::is_regular_file(path)) {
            reply_error(res, 404, "no such snapshot: " + file);
            return;
        }
        const std::vector<uint8_t> bytes = read_file_bytes(path.string());
        res.set_content(reinterpret_cast<const char*>(bytes.data()), bytes.size(), "image/png");
    }));
}

ViewerServer::ViewerServer(const std::string& host, int port) : m(std::make_unique<Impl>()) {
    m->host = host;
    m->add_routes();
    // SO_REUSEADDR only: cpp-httplib's default also sets SO_REUSEPORT, which lets a second
    // server bind a port already in use and silently share its connections.
    m->http.set_socket_options([](socket_t sock) {
        int yes = 1;
        setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, reinterpret_cast<const void*>(&yes), sizeof(yes));
    });
    if (port == 0) {
        m->port = m->http.bind_to_any_port(host.c_str());
        if (m->port < 0) m->port = 0;
    } else {
        m->port = m->http.bind_to_port(host.c_str(), port) ? port : 0;
    }
    if (m->port <= 0)
        throw Error(Status::io_error, fmt::format("cannot listen on {}:{} (in use, or not an address of this machine)", host, port));
}

ViewerServer::~ViewerServer() { stop(); }

int ViewerServer::port() const { return m->port; }
std::string ViewerServer::url() const { return fmt::format("http://{}:{}/", m->host, m->port); }

void ViewerServer::set_viewer(std::shared_ptr<viewer::SceneViewer> viewer, std::string name) {
    std::lock_guard<std::mutex> lock(m->mutex);
    m->viewer = std::move(viewer);
    m->name = std::move(name);
}

void ViewerServer::set_training(std::shared_ptr<TrainingStatus> training) {
    std::lock_guard<std::mutex> lock(m->mutex);
    m->training = std::move(training);
}

void ViewerServer::start() {
    if (m->thread.joinable()) return;
    m->thread = std::thread([this] {
        m->http.listen_after_bind();
        m->listen_returned = true;
    });
    // httplib's stop() does nothing before the server runs: wait for it, so that a stop() right
    // after start() (an error while loading data) cannot leave join() waiting forever.
    for (int i = 0; i < 10000 && !m->http.is_running() && !m->listen_returned; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
}

void ViewerServer::stop() {
    m->http.stop();
    if (m->thread.joinable()) m->thread.join();
}

void ViewerServer::wait() {
    if (m->thread.joinable()) m->thread.join();
}

namespace {

constexpr const char* kServeUsage = R"(langsvr serve: view a trained scene in a web browser

usage: langsvr serve SCENE.lsvr [--port N] [--host ADDRESS] [--backend auto|cpu|cuda] [--clip-model FILE]

  --port N         port to listen on (default 8080; 0 picks a free one)
  --host ADDRESS   address to listen on (default 127.0.0.1: this machine only)
  --backend B      renderer: auto (GPU when usable), cpu or cuda (default auto)
  --clip-model F   CLIP text weights (.safetensors) for scenes whose queries need CLIP
  --threads N      CPU threads

Open the printed address: drag to orbit, shift-drag to pan, wheel to zoom, pick a channel, type a
query. Ctrl-C stops the server.
)";

}  // namespace

int cmd_serve(int argc, char** argv) {
    const Args args(argc, argv, 2, {.values = {"port", "host", "backend", "clip-model", "threads", "scene"}, .allow_positional = true});
    if (args.help()) {
        std::fputs(kServeUsage, stdout);
        return 0;
    }
    std::string path = args.get("scene");
    if (path.empty() && !args.positional().empty()) path = args.positional().front();
    if (path.empty() || args.positional().size() > 1) throw UsageError("give one scene file: langsvr serve SCENE.lsvr");
    viewer::ViewerOptions o;
    o.backend = args.get("backend", "auto");
    o.text.clip_model_path = args.get("clip-model", "");
    const int port = int(args.get_int("port", 8080, 0, 65535));
    fmt::print("loading {} ...\n", path);
    std::fflush(stdout);
    auto v = std::make_shared<viewer::SceneViewer>(load_scene(path), o);
    ViewerServer server(args.get("host", "127.0.0.1"), port);
    server.set_viewer(v, fs::path(path).filename().string());
    server.start();
    fmt::print("{} voxels, renderer: {}\nserving {} (Ctrl-C to stop)\n", v->scene().voxels.num_voxels(), v->backend_name(), server.url());
    std::fflush(stdout);
    server.wait();
    return 0;
}

}  // namespace langsvr::cli
