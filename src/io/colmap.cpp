// SPDX-License-Identifier: Apache-2.0
// COLMAP sparse-model reader, written from COLMAP's documented text and binary layouts.
#include "langsvr/io/colmap.h"

#include <fmt/format.h>

#include <algorithm>
#include <charconv>
#include <cstdint>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <string_view>

#include "langsvr/common.h"
#include "langsvr/util/files.h"

namespace langsvr {

namespace fs = std::filesystem;

namespace {

struct ModelInfo {
    int id;
    const char* name;
    int num_params;
};

// Every model COLMAP defines, so that files using any of them parse (and unsupported ones are
// reported by name rather than as corrupt).
constexpr ModelInfo kModels[] = {
    {0, "SIMPLE_PINHOLE", 3},         {1, "PINHOLE", 4},       {2, "SIMPLE_RADIAL", 4},
    {3, "RADIAL", 5},                 {4, "OPENCV", 8},        {5, "OPENCV_FISHEYE", 8},
    {6, "FULL_OPENCV", 12},           {7, "FOV", 5},           {8, "SIMPLE_RADIAL_FISHEYE", 4},
    {9, "RADIAL_FISHEYE", 5},         {10, "THIN_PRISM_FISHEYE", 12}, {11, "RAD_TAN_THIN_PRISM_FISHEYE", 16},
};

const ModelInfo* model_by_id(int id) {
    for (const auto& m : kModels)
        if (m.id == id) return &m;
    return nullptr;
}

const ModelInfo* model_by_name(const std::string& name) {
    for (const auto& m : kModels)
        if (name == m.name) return &m;
    return nullptr;
}

bool is_file(const fs::path& p) {
    std::error_code ec;
    return fs::is_regular_file(p, ec);
}

bool is_dir(const fs::path& p) {
    std::error_code ec;
    return fs::is_directory(p, ec);
}

// ---- binary ----

// Reads the bytes of a file held by the caller; every read is bounds-checked.
class ByteReader {
public:
    ByteReader(const uint8_t* data, size_t size, const std::string& path) : m_data(data), m_size(size), m_path(path) {}

    template <class T>
    T get(const char* what) {
        if (m_size - m_pos < sizeof(T))
            throw Error(Status::format_error, fmt::format("{}: truncated at byte {} of {} while reading {}", m_path, m_pos,
                                                          m_size, what));
        T v;
        std::memcpy(&v, m_data + m_pos, sizeof(T));  // COLMAP files and our hosts are little-endian
        m_pos += sizeof(T);
        return v;
    }
    std::string get_cstring(const char* what) {
        const uint8_t* begin = m_data + m_pos;
        const uint8_t* end = m_data + m_size;
        const uint8_t* nul = std::find(begin, end, uint8_t(0));
        if (nul == end)
            throw Error(Status::format_error,
                        fmt::format("{}: truncated at byte {} while reading {} (no terminating NUL)", m_path, m_pos, what));
        std::string s(begin, nul);
        m_pos += s.size() + 1;
        return s;
    }
    void skip(uint64_t count, uint64_t item_size, const char* what) {
        if (item_size && count > (m_size - m_pos) / item_size)
            throw Error(Status::format_error, fmt::format("{}: truncated at byte {}: {} needs {} x {} bytes, {} left", m_path,
                                                          m_pos, what, count, item_size, m_size - m_pos));
        m_pos += size_t(count * item_size);
    }
    // Rejects counts that cannot fit in the rest of the file before anything is reserved.
    void check_count(uint64_t count, size_t min_record, const char* what) {
        if (count > (m_size - m_pos) / min_record)
            throw Error(Status::format_error, fmt::format("{}: {} count {} does not fit in the file's {} remaining bytes",
                                                          m_path, what, count, m_size - m_pos));
    }
    size_t pos() const { return m_pos; }
    size_t size() const { return m_size; }
    const std::string& path() const { return m_path; }

private:
    const uint8_t* m_data;
    size_t m_size;
    const std::string& m_path;
    size_t m_pos = 0;
};

}  // namespace

std::map<int, ColmapCamera> parse_colmap_cameras_bin(const uint8_t* data, size_t size, const std::string& path) {
    std::map<int, ColmapCamera> cameras;
    ByteReader r(data, size, path);
    const uint64_t count = r.get<uint64_t>("the camera count");
    r.check_count(count, 4 + 4 + 8 + 8 + 3 * 8, "camera");
    for (uint64_t i = 0; i < count; ++i) {
        ColmapCamera cam;
        cam.id = r.get<int32_t>("a camera id");
        cam.model_id = r.get<int32_t>("a camera model id");
        const uint64_t w = r.get<uint64_t>("a camera width"), h = r.get<uint64_t>("a camera height");
        const ModelInfo* m = model_by_id(cam.model_id);
        if (!m)
            throw Error(Status::unsupported,
                        fmt::format("{}: camera {} has unknown camera model id {}", path, cam.id, cam.model_id));
        if (w > 1000000 || h > 1000000)
            throw Error(Status::format_error, fmt::format("{}: camera {} has an invalid size {}x{}", path, cam.id, w, h));
        cam.model = m->name;
        cam.width = int64_t(w);
        cam.height = int64_t(h);
        for (int k = 0; k < m->num_params; ++k) cam.params.push_back(r.get<double>("camera parameters"));
        if (!cameras.emplace(cam.id, cam).second)
            throw Error(Status::format_error, fmt::format("{}: camera id {} appears twice", path, cam.id));
    }
    if (r.pos() != r.size())
        throw Error(Status::format_error,
                    fmt::format("{}: {} unexpected bytes after the last camera", path, r.size() - r.pos()));
    return cameras;
}

std::vector<ColmapImage> parse_colmap_images_bin(const uint8_t* data, size_t size, const std::string& path) {
    std::vector<ColmapImage> images;
    ByteReader r(data, size, path);
    const uint64_t count = r.get<uint64_t>("the image count");
    r.check_count(count, 4 + 7 * 8 + 4 + 1 + 8, "image");
    for (uint64_t i = 0; i < count; ++i) {
        ColmapImage im;
        im.id = r.get<int32_t>("an image id");
        for (auto& q : im.qvec) q = r.get<double>("an image rotation");
        for (auto& t : im.tvec) t = r.get<double>("an image translation");
        im.camera_id = r.get<int32_t>("an image's camera id");
        im.name = r.get_cstring("an image name");
        const uint64_t points = r.get<uint64_t>("an image's 2D point count");
        r.skip(points, 8 + 8 + 8, "2D points");
        images.push_back(std::move(im));
    }
    if (r.pos() != r.size())
        throw Error(Status::format_error, fmt::format("{}: {} unexpected bytes after the last image", path, r.size() - r.pos()));
    return images;
}

int64_t parse_colmap_points3d_bin(const uint8_t* data, size_t size, const std::string& path) {
    ByteReader r(data, size, path);
    const uint64_t count = r.get<uint64_t>("the point count");
    // Only the count is used, but it must be one the file can hold (a point takes at least 51
    // bytes: id, xyz, rgb, error, track length); else a corrupt count would pass as the model's.
    r.check_count(count, 8 + 3 * 8 + 3 + 8 + 8, "point");
    return int64_t(count);
}

namespace {

// ---- text ----

// Lines of a text file held by the caller.
class TextReader {
public:
    TextReader(const std::string& text, const std::string& path) : m_path(path), m_text(text) {}

    // Next line (without '\r\n'); false at the end of the file.
    bool next(std::string& line) {
        if (m_pos >= m_text.size()) return false;
        size_t end = m_text.find('\n', m_pos);
        if (end == std::string::npos) end = m_text.size();
        line.assign(m_text, m_pos, end - m_pos);
        if (!line.empty() && line.back() == '\r') line.pop_back();
        m_pos = end + 1;
        ++m_line;
        return true;
    }
    // Next line that is neither empty nor a comment.
    bool next_content(std::string& line) {
        while (next(line)) {
            const size_t first = line.find_first_not_of(" \t");
            if (first == std::string::npos || line[first] == '#') continue;
            return true;
        }
        return false;
    }
    [[noreturn]] void fail(const std::string& what) const {
        throw Error(Status::format_error, fmt::format("{}: line {}: {}", m_path, m_line, what));
    }
    int line_number() const { return m_line; }
    const std::string& path() const { return m_path; }

private:
    const std::string& m_path;
    const std::string& m_text;
    size_t m_pos = 0;
    int m_line = 0;
};

struct Tokens {
    std::vector<std::string_view> items;
    std::vector<size_t> starts;  // offsets into the line, for "the rest of the line"
};

Tokens split(const std::string& line) {
    Tokens t;
    size_t i = 0;
    while (i < line.size()) {
        while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
        if (i >= line.size()) break;
        size_t j = i;
        while (j < line.size() && line[j] != ' ' && line[j] != '\t') ++j;
        t.items.emplace_back(line.data() + i, j - i);
        t.starts.push_back(i);
        i = j;
    }
    return t;
}

double parse_double(const TextReader& r, std::string_view s, const char* what) {
    if (s.size() > 1 && s[0] == '+') s.remove_prefix(1);  // from_chars rejects a leading '+'
    double v = 0;
    const auto res = std::from_chars(s.data(), s.data() + s.size(), v);
    if (res.ec != std::errc() || res.ptr != s.data() + s.size())
        r.fail(fmt::format("expected a number for {}, got '{}'", what, s));
    return v;
}

int64_t parse_int(const TextReader& r, std::string_view s, const char* what) {
    int64_t v = 0;
    const auto res = std::from_chars(s.data(), s.data() + s.size(), v);
    if (res.ec != std::errc() || res.ptr != s.data() + s.size())
        r.fail(fmt::format("expected an integer for {}, got '{}'", what, s));
    return v;
}

int parse_id(const TextReader& r, std::string_view s, const char* what) {
    const int64_t v = parse_int(r, s, what);
    if (v < INT32_MIN || v > INT32_MAX) r.fail(fmt::format("{} {} is out of range", what, v));
    return int(v);
}

}  // namespace

std::map<int, ColmapCamera> parse_colmap_cameras_txt(const std::string& text, const std::string& path) {
    std::map<int, ColmapCamera> cameras;
    TextReader r(text, path);
    std::string line;
    while (r.next_content(line)) {
        const Tokens t = split(line);
        if (t.items.size() < 4) r.fail("expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]");
        ColmapCamera cam;
        cam.id = parse_id(r, t.items[0], "the camera id");
        cam.model = std::string(t.items[1]);
        const ModelInfo* m = model_by_name(cam.model);
        if (!m) throw Error(Status::unsupported, fmt::format("{}: line {}: unknown camera model '{}'", path, r.line_number(), cam.model));
        cam.model_id = m->id;
        cam.width = parse_int(r, t.items[2], "the width");
        cam.height = parse_int(r, t.items[3], "the height");
        if (cam.width <= 0 || cam.height <= 0 || cam.width > 1000000 || cam.height > 1000000)
            r.fail(fmt::format("invalid image size {}x{}", cam.width, cam.height));
        if (t.items.size() != size_t(4 + m->num_params))
            r.fail(fmt::format("camera model {} needs {} parameters, found {}", cam.model, m->num_params, t.items.size() - 4));
        for (size_t k = 4; k < t.items.size(); ++k) cam.params.push_back(parse_double(r, t.items[k], "a camera parameter"));
        if (!cameras.emplace(cam.id, cam).second) r.fail(fmt::format("camera id {} appears twice", cam.id));
    }
    return cameras;
}

std::vector<ColmapImage> parse_colmap_images_txt(const std::string& text, const std::string& path) {
    std::vector<ColmapImage> images;
    TextReader r(text, path);
    std::string line;
    while (r.next_content(line)) {
        const Tokens t = split(line);
        if (t.items.size() < 10) r.fail("expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME");
        ColmapImage im;
        im.id = parse_id(r, t.items[0], "the image id");
        for (int k = 0; k < 4; ++k) im.qvec[size_t(k)] = parse_double(r, t.items[size_t(1 + k)], "the rotation");
        for (int k = 0; k < 3; ++k) im.tvec[size_t(k)] = parse_double(r, t.items[size_t(5 + k)], "the translation");
        im.camera_id = parse_id(r, t.items[8], "the camera id");
        // The name is the rest of the line, so names with spaces survive.
        im.name = line.substr(t.starts[9]);
        while (!im.name.empty() && (im.name.back() == ' ' || im.name.back() == '\t')) im.name.pop_back();
        images.push_back(std::move(im));
        // The 2D-point line follows unconditionally (it may be empty); its content is not needed.
        std::string points;
        if (r.next(points)) {
            const Tokens p = split(points);
            if (p.items.size() % 3 != 0) r.fail("the 2D point line must hold X Y POINT3D_ID triples");
        }
    }
    return images;
}

int64_t parse_colmap_points3d_txt(const std::string& text, const std::string& path) {
    TextReader r(text, path);
    std::string line;
    int64_t n = 0;
    while (r.next_content(line)) ++n;
    return n;
}

namespace {

// A camera made from a file's values that fails validate_camera means a malformed file:
// format_error, not the invalid_argument that a caller's bad camera gets.
void validate_file_camera(const Camera& c, const std::string& what) {
    try {
        validate_camera(c, what);
    } catch (const Error& e) {
        throw Error(Status::format_error, e.what());
    }
}

// Rotation matrix (row-major) of a unit quaternion (w, x, y, z).
std::array<double, 9> quat_to_matrix(double w, double x, double y, double z) {
    return {1 - 2 * (y * y + z * z), 2 * (x * y - w * z),     2 * (x * z + w * y),
            2 * (x * y + w * z),     1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y),     2 * (y * z + w * x),     1 - 2 * (x * x + y * y)};
}

std::string view_name(const std::string& image_name) {
    fs::path p(image_name);
    std::string s = (p.parent_path() / p.stem()).generic_string();
    std::replace(s.begin(), s.end(), '/', '_');
    return s;
}

std::string resolve_image(const fs::path& dir, const std::string& name, const std::string& what) {
    const fs::path p = dir / name;
    if (is_file(p)) return p.string();
    static const char* const kExts[] = {".png", ".jpg", ".jpeg", ".PNG", ".JPG", ".JPEG"};
    for (const char* ext : kExts) {
        fs::path q = p;
        q.replace_extension(ext);
        if (is_file(q)) return q.string();
    }
    throw Error(Status::io_error, fmt::format("{}: image file not found: {}", what, p.string()));
}

// N for a folder named images_<N> (pre-downscaled images), else 1.
int folder_downscale(const fs::path& dir) {
    const std::string n = dir.filename().string();
    if (n.rfind("images_", 0) != 0 || n.size() <= 7) return 1;
    int v = 0;
    const auto res = std::from_chars(n.data() + 7, n.data() + n.size(), v);
    return res.ec == std::errc() && res.ptr == n.data() + n.size() && v >= 1 ? v : 1;
}

}  // namespace

std::string colmap_model_name(int model_id) {
    const ModelInfo* m = model_by_id(model_id);
    return m ? m->name : "UNKNOWN";
}

std::string find_colmap_model(const std::string& root) {
    const fs::path r(root);
    for (const fs::path& dir : {r / "sparse" / "0", r / "colmap" / "sparse" / "0", r / "sparse", r}) {
        if ((is_file(dir / "cameras.bin") && is_file(dir / "images.bin")) ||
            (is_file(dir / "cameras.txt") && is_file(dir / "images.txt")))
            return dir.string();
    }
    return {};
}

ColmapModel read_colmap_model(const std::string& folder) {
    ColmapModel model;
    model.folder = folder;
    const fs::path d(folder);
    // Each file is read whole, then parsed in memory.
    const auto binary = [](const fs::path& p, auto parse) {
        const std::vector<uint8_t> bytes = read_file_bytes(p.string());
        return parse(bytes.data(), bytes.size(), p.string());
    };
    const auto text = [](const fs::path& p, auto parse) { return parse(read_file_text(p.string()), p.string()); };
    if (is_file(d / "cameras.bin") && is_file(d / "images.bin")) {
        model.binary = true;
        model.cameras = binary(d / "cameras.bin", parse_colmap_cameras_bin);
        model.images = binary(d / "images.bin", parse_colmap_images_bin);
        if (is_file(d / "points3D.bin")) model.num_points3D = binary(d / "points3D.bin", parse_colmap_points3d_bin);
    } else if (is_file(d / "cameras.txt") && is_file(d / "images.txt")) {
        model.cameras = text(d / "cameras.txt", parse_colmap_cameras_txt);
        model.images = text(d / "images.txt", parse_colmap_images_txt);
        if (is_file(d / "points3D.txt")) model.num_points3D = text(d / "points3D.txt", parse_colmap_points3d_txt);
    } else {
        throw Error(Status::io_error,
                    fmt::format("{}: no COLMAP model here (needs cameras.bin + images.bin or cameras.txt + images.txt)", folder));
    }
    return model;
}

void colmap_camera_to_pinhole(const ColmapCamera& c, const std::string& what, Camera& camera, Distortion& d) {
    const ModelInfo* m = model_by_id(c.model_id);
    if (!m || int(c.params.size()) != m->num_params)
        throw Error(Status::format_error, fmt::format("{}: camera {} has {} parameters for model {}", what, c.id,
                                                      c.params.size(), c.model));
    if (c.width <= 0 || c.height <= 0 || c.width > 65535 || c.height > 65535)
        throw Error(Status::format_error, fmt::format("{}: camera {} has an invalid size {}x{}", what, c.id, c.width, c.height));
    const auto& p = c.params;
    camera.width = int(c.width);
    camera.height = int(c.height);
    d = Distortion{};
    switch (c.model_id) {
        case 0: camera.fx = camera.fy = p[0]; camera.cx = p[1]; camera.cy = p[2]; break;
        case 1: camera.fx = p[0]; camera.fy = p[1]; camera.cx = p[2]; camera.cy = p[3]; break;
        case 2: camera.fx = camera.fy = p[0]; camera.cx = p[1]; camera.cy = p[2]; d.k1 = p[3]; break;
        case 3: camera.fx = camera.fy = p[0]; camera.cx = p[1]; camera.cy = p[2]; d.k1 = p[3]; d.k2 = p[4]; break;
        case 4:
            camera.fx = p[0]; camera.fy = p[1]; camera.cx = p[2]; camera.cy = p[3];
            d.k1 = p[4]; d.k2 = p[5]; d.p1 = p[6]; d.p2 = p[7];
            break;
        default:
            throw Error(Status::unsupported,
                        fmt::format("{}: camera {} uses camera model {}, which is not supported (supported: SIMPLE_PINHOLE, "
                                    "PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV)", what, c.id, c.model));
    }
    for (double v : {d.k1, d.k2, d.p1, d.p2})
        if (!std::isfinite(v)) throw Error(Status::format_error, fmt::format("{}: camera {} has non-finite distortion", what, c.id));
}

Dataset load_colmap_dataset(const std::string& root, const DatasetOptions& options, const std::string& images_folder,
                            const LoadProgress& progress) {
    (void)scaled_size(1, 1, options);  // reject bad options before any work
    if (!is_dir(root)) throw Error(Status::io_error, fmt::format("{}: folder not found", root));
    const std::string model_dir = find_colmap_model(root);
    if (model_dir.empty())
        throw Error(Status::io_error, fmt::format("{}: no COLMAP model found (looked for sparse/0, colmap/sparse/0, sparse "
                                                  "and the folder itself, each needing cameras.bin + images.bin or "
                                                  "cameras.txt + images.txt)", root));
    const ColmapModel model = read_colmap_model(model_dir);
    const std::string ext = model.binary ? ".bin" : ".txt";
    const std::string cameras_file = (fs::path(model_dir) / ("cameras" + ext)).string();
    const std::string images_file = (fs::path(model_dir) / ("images" + ext)).string();
    if (model.images.empty()) throw Error(Status::format_error, fmt::format("{}: the model has no images", images_file));

    // Images folder: the option, else root/images, else an images folder beside the model's parents.
    fs::path image_dir;
    std::vector<fs::path> tried;
    if (!images_folder.empty()) {
        const fs::path f(images_folder);
        image_dir = f.is_absolute() ? f : fs::path(root) / f;
        if (!is_dir(image_dir)) throw Error(Status::io_error, fmt::format("{}: images folder not found", image_dir.string()));
    } else {
        tried.push_back(fs::path(root) / "images");
        fs::path p = fs::path(model_dir);
        for (int up = 0; up < 3 && !p.empty(); ++up, p = p.parent_path()) tried.push_back(p / "images");
        for (const auto& t : tried)
            if (is_dir(t)) {
                image_dir = t;
                break;
            }
        if (image_dir.empty())
            throw Error(Status::io_error, fmt::format("{}: images folder not found (looked for {})", root, tried[0].string()));
    }
    const int folder_scale = folder_downscale(image_dir);

    std::vector<const ColmapImage*> order;
    for (const auto& im : model.images) order.push_back(&im);
    std::stable_sort(order.begin(), order.end(),
                     [](const ColmapImage* a, const ColmapImage* b) { return natural_less(a->name, b->name); });
    for (size_t i = 1; i < order.size(); ++i)
        if (order[i]->name == order[i - 1]->name)
            throw Error(Status::format_error, fmt::format("{}: image name '{}' appears twice", images_file, order[i]->name));

    // Everything but the pixels is checked before any image is read.
    struct Job {
        std::string what, path, name;
        Camera camera;
        Distortion distortion;
    };
    std::vector<Job> jobs(order.size());
    for (size_t i = 0; i < order.size(); ++i) {
        const ColmapImage& im = *order[i];
        Job& job = jobs[i];
        job.what = fmt::format("{}: image {} ({})", images_file, im.id, im.name);
        const auto cam_it = model.cameras.find(im.camera_id);
        if (cam_it == model.cameras.end())
            throw Error(Status::format_error, fmt::format("{}: refers to camera {}, which is not in {}", job.what, im.camera_id, cameras_file));
        colmap_camera_to_pinhole(cam_it->second, cameras_file, job.camera, job.distortion);
        const auto& q = im.qvec;
        const double qn = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
        if (!std::isfinite(qn) || !std::isfinite(im.tvec[0]) || !std::isfinite(im.tvec[1]) || !std::isfinite(im.tvec[2]))
            throw Error(Status::format_error, fmt::format("{}: pose contains NaN or infinity", job.what));
        if (qn < 1e-6)
            throw Error(Status::format_error, fmt::format("{}: rotation quaternion is zero (singular pose)", job.what));
        // COLMAP stores world-to-camera; camera-to-world is R^T with centre -R^T t.
        const auto Rw2c = quat_to_matrix(q[0] / qn, q[1] / qn, q[2] / qn, q[3] / qn);
        for (int r = 0; r < 3; ++r)
            for (int c = 0; c < 3; ++c) job.camera.rotation[size_t(r * 3 + c)] = Rw2c[size_t(c * 3 + r)];
        const auto& R = job.camera.rotation;
        const auto& t = im.tvec;
        job.camera.position = {-(R[0] * t[0] + R[1] * t[1] + R[2] * t[2]), -(R[3] * t[0] + R[4] * t[1] + R[5] * t[2]),
                               -(R[6] * t[0] + R[7] * t[1] + R[8] * t[2])};
        validate_file_camera(job.camera, job.what);
        job.path = resolve_image(image_dir, im.name, job.what);
        job.name = view_name(im.name);
    }

    const float background = options.white_background ? 1.0f : 0.0f;
    std::vector<View> views(jobs.size());
    std::vector<char> alpha(jobs.size(), 0);
    const LoadBudget budget{root, dataset_memory_budget(options), 0, "images"};
    parallel_load(jobs.size(), [&](size_t i) {
        const Job& job = jobs[i];
        Image8 image;
        try {
            image = read_image8(job.path);
        } catch (const Error& e) {
            throw Error(e.status(), fmt::format("{}: {}", job.what, e.what()));
        }
        Camera cam = job.camera;
        if (image.width != cam.width || image.height != cam.height) {
            // images_<N> folders hold copies downscaled N times (rounded either way).
            const bool scaled = folder_scale > 1 && std::abs(image.width - double(cam.width) / folder_scale) < 1.0 &&
                                std::abs(image.height - double(cam.height) / folder_scale) < 1.0;
            if (!scaled)
                throw Error(Status::format_error, fmt::format("{}: image {} is {}x{} but camera {} is {}x{}", job.what, job.path,
                                                              image.width, image.height, order[i]->camera_id, cam.width, cam.height));
            cam = cam.resized(image.width, image.height);
        }
        bool a = false;
        views[i] = make_view(job.name, std::move(image), cam, job.distortion, options, background, a);
        alpha[i] = a;
        return view_bytes(views[i]);
    }, progress, &budget);

    Dataset ds;
    ds.source = root;
    ds.unbounded = true;
    std::vector<Camera> cams;
    for (const auto& v : views) cams.push_back(v.camera);
    ds.bounds = bounds_from_cameras(cams);
    if (std::any_of(alpha.begin(), alpha.end(), [](char a) { return a != 0; })) ds.background = background;
    split_train_test(std::move(views), options.test_every, ds);
    return ds;
}

}  // namespace langsvr
