// SPDX-License-Identifier: Apache-2.0
// Writes the fuzz targets' seed corpora: small valid files made by the library's own writers
// (or byte by byte where the library writes no such file), plus a few near-valid ones that stop
// at one check. `fuzz_make_corpus <dir>` writes <dir>/<target>/<name>; the committed corpora in
// tests/fuzz/corpus/ came from it (docs/fuzzing.md).
#include <ImfChannelList.h>
#include <ImfFrameBuffer.h>
#include <ImfHeader.h>
#include <ImfMultiPartOutputFile.h>
#include <ImfOutputPart.h>
#include <ImfPartType.h>
#include <ImfOutputFile.h>
#include <ImfTiledOutputFile.h>
#include <stb_image_write.h>
#include <zlib.h>

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "langsvr/image.h"
#include "langsvr/io/lsvr_file.h"
#include "langsvr/io/npy.h"
#include "langsvr/io/safetensors.h"
#include "langsvr/language/autoencoder.h"
#include "langsvr/language/feature_codec.h"
#include "langsvr/util/checksum.h"
#include "langsvr/util/files.h"

using namespace langsvr;
namespace fs = std::filesystem;

namespace {

fs::path g_out;

void put(const std::string& target, const std::string& name, const void* data, size_t size) {
    const fs::path dir = g_out / target;
    fs::create_directories(dir);
    std::ofstream f(dir / name, std::ios::binary);
    f.write(static_cast<const char*>(data), std::streamsize(size));
    if (!f) throw std::runtime_error("cannot write " + (dir / name).string());
}
void put(const std::string& target, const std::string& name, const std::vector<uint8_t>& b) { put(target, name, b.data(), b.size()); }
void put(const std::string& target, const std::string& name, const std::string& s) { put(target, name, s.data(), s.size()); }

std::vector<uint8_t> bytes_of(const std::string& path) { return read_file_bytes(path); }

// Little-endian appends, for the binary formats built by hand.
template <class T>
void append(std::vector<uint8_t>& b, T v) {
    uint8_t tmp[sizeof(T)];
    std::memcpy(tmp, &v, sizeof(T));
    b.insert(b.end(), tmp, tmp + sizeof(T));
}

// ---- .lsvr ----

Scene small_scene(int feature_dim) {
    Scene s;
    VoxelScene& v = s.voxels;
    v.grid = Grid::dense({0.0, 0.5, -0.25}, 1.5, 1);
    reset_fields(v, feature_dim);
    std::vector<uint8_t> mask(v.num_voxels(), 0);
    mask[2] = 1;
    subdivide_voxels(v, mask);
    for (size_t i = 0; i < v.fields.density.size(); ++i) v.fields.density[i] = float(i) * 0.5f - 2.0f;
    for (size_t i = 0; i < v.fields.sh.size(); ++i) v.fields.sh[i] = float(int(i % 31) - 15) / 16.0f;
    for (size_t i = 0; i < v.fields.feature.size(); ++i) v.fields.feature[i] = float(int(i % 7) - 3) / 4.0f;
    for (size_t i = 0; i < v.fields.confidence.size(); ++i) v.fields.confidence[i] = float(i % 5) - 2.0f;
    v.active_sh_degree = 1;
    v.inside_center = v.grid.center;
    v.inside_extent = 1.0;
    return s;
}

void lsvr_seeds(const std::string& source_dir) {
    // The test fixture: PCA codec, two levels, two cameras.
    const std::vector<uint8_t> golden = bytes_of(source_dir + "/tests/data/lsvr/tiny-v1.0.lsvr.golden");
    put("lsvr", "tiny-pca", golden);

    // No language, no cameras, unbounded.
    Scene plain = small_scene(0);
    plain.voxels.unbounded = true;
    plain.metadata = {{"source", "fuzz seed"}, {"list", {1, 2.5, "x", nullptr, true}}};
    put("lsvr", "plain", encode_scene(plain));

    // An autoencoder codec 3 -> 2 -> 3 and one camera.
    Scene ae = small_scene(2);
    auto net = [](const std::vector<int>& widths, float scale) {
        size_t n = 0;
        for (size_t l = 0; l + 1 < widths.size(); ++l) n += size_t(widths[l]) * size_t(widths[l + 1]) + size_t(widths[l + 1]);
        std::vector<float> p(n);
        for (size_t i = 0; i < n; ++i) p[i] = scale * float(int(i % 9) - 4);
        return Mlp::from_flat(widths, p.data());
    };
    SceneLanguage l;
    l.codec = autoencoder_codec(net({3, 2}, 0.25f), net({2, 3}, 0.125f));
    l.levels = {2};
    l.text_encoder = {"lexicon", "procedural-room/v1", 512, 99};
    l.negatives.assign(4 * 3, 0.5f);
    ae.language = std::move(l);
    Camera c = Camera::look_at({0, -3, 1}, {0, 0, 0}, {0, 0, 1}, 16, 12, 1.0);
    ae.cameras = {{"view", "train", c}};
    put("lsvr", "autoencoder", encode_scene(ae));

    // Near-valid: cut short, and a header whose checksum no longer matches.
    put("lsvr", "truncated", std::vector<uint8_t>(golden.begin(), golden.begin() + std::ptrdiff_t(golden.size() / 2)));
    std::vector<uint8_t> bad = golden;
    bad[10] ^= 1;  // minor version
    put("lsvr", "bad-header-crc", bad);
}

// ---- .npy ----

std::vector<uint8_t> npy_file(const std::string& dict, const std::vector<uint8_t>& data, int major = 1) {
    std::string header = dict;
    const size_t pre = 6 + 2 + (major == 1 ? 2 : 4);
    while ((pre + header.size() + 1) % 64 != 0) header += ' ';
    header += '\n';
    std::vector<uint8_t> b = {0x93, 'N', 'U', 'M', 'P', 'Y', uint8_t(major), 0};
    if (major == 1) append(b, uint16_t(header.size()));
    else append(b, uint32_t(header.size()));
    b.insert(b.end(), header.begin(), header.end());
    b.insert(b.end(), data.begin(), data.end());
    return b;
}

void npy_seeds(const fs::path& tmp) {
    // Through write_npy, as the library writes them.
    const std::vector<float> f = {0.5f, -1.25f, 3e10f, 1e-30f, 0.0f, 7.0f};
    write_npy((tmp / "f.npy").string(), {2, 3}, f.data());
    put("npy", "f4-2x3", bytes_of((tmp / "f.npy").string()));
    const std::vector<int32_t> i = {-5, 0, 7, 2147483647};
    write_npy((tmp / "i.npy").string(), {4}, i.data());
    put("npy", "i4-4", bytes_of((tmp / "i.npy").string()));
    const float one = 4.5f;
    write_npy((tmp / "s.npy").string(), {}, &one);
    put("npy", "f4-scalar", bytes_of((tmp / "s.npy").string()));

    // Other dtypes and spellings, byte by byte.
    put("npy", "f2-3", npy_file("{'descr': '<f2', 'fortran_order': False, 'shape': (3,), }", {0x00, 0x3c, 0x00, 0xc0, 0x00, 0x7c}));
    put("npy", "u1-2x2", npy_file("{'descr': '|u1', 'fortran_order': False, 'shape': (2, 2), }", {1, 2, 3, 255}));
    put("npy", "b1-3", npy_file("{'descr': '|b1', 'fortran_order': False, 'shape': (3,), }", {1, 0, 1}));
    std::vector<uint8_t> i8;
    append(i8, int64_t(-3));
    append(i8, int64_t(1) << 40);
    put("npy", "i8-2-v2", npy_file("{'descr': '<i8', 'fortran_order': False, 'shape': (2L,), }", i8, 2));
    std::vector<uint8_t> f8;
    append(f8, 1.5);
    put("npy", "f8-1x1-v3", npy_file("{\"descr\": \"<f8\", \"fortran_order\": False, \"shape\": (1, 1)}", f8, 3));
    put("npy", "u2-empty", npy_file("{'descr': 'u2', 'fortran_order': False, 'shape': (0, 5), }", {}));
    // Near-valid: data cut short, Fortran order, big-endian, a structured dtype.
    put("npy", "truncated", npy_file("{'descr': '<f4', 'fortran_order': False, 'shape': (4,), }", {0, 0, 128, 63}));
    put("npy", "fortran", npy_file("{'descr': '<i2', 'fortran_order': True, 'shape': (1,), }", {1, 0}));
    put("npy", "big-endian", npy_file("{'descr': '>u4', 'fortran_order': False, 'shape': (1,), }", {0, 0, 0, 1}));
    put("npy", "structured", npy_file("{'descr': [('a', '<f4')], 'fortran_order': False, 'shape': (1,), }", {0, 0, 0, 0}));
}

// ---- safetensors ----

std::vector<uint8_t> safetensors_file(const std::string& header, const std::vector<uint8_t>& data) {
    std::vector<uint8_t> b;
    append(b, uint64_t(header.size()));
    b.insert(b.end(), header.begin(), header.end());
    b.insert(b.end(), data.begin(), data.end());
    return b;
}

void safetensors_seeds() {
    put("safetensors", "floats", encode_safetensors({{"a.weight", {2, 2}, {1.0f, -2.0f, 0.5f, 3.0f}, "F32"},
                                                     {"b", {3}, {0.25f, 65504.0f, -1e-7f}, "F16"},
                                                     {"c", {1, 2}, {1e30f, -0.0f}, "BF16"},
                                                     {"scalar", {}, {7.0f}, "F32"},
                                                     {"empty", {0, 4}, {}, "F32"}},
                                                    {{"format", "pt"}, {"note", "fuzz seed"}}));
    std::vector<uint8_t> data;
    append(data, 2.5);          // F64 [1]
    append(data, int64_t(-9));  // I64 [1]
    data.push_back(200);        // U8 [1]
    data.push_back(1);          // BOOL [1]
    put("safetensors", "other-dtypes",
        safetensors_file("{\"d\":{\"dtype\":\"F64\",\"shape\":[1],\"data_offsets\":[0,8]},"
                         "\"i\":{\"dtype\":\"I64\",\"shape\":[1],\"data_offsets\":[8,16]},"
                         "\"u\":{\"dtype\":\"U8\",\"shape\":[1],\"data_offsets\":[16,17]},"
                         "\"b\":{\"dtype\":\"BOOL\",\"shape\":[1],\"data_offsets\":[17,18]}}",
                         data));
    // Near-valid: overlapping tensors, a hole, a header length beyond the file.
    put("safetensors", "overlap",
        safetensors_file("{\"x\":{\"dtype\":\"U8\",\"shape\":[2],\"data_offsets\":[0,2]},"
                         "\"y\":{\"dtype\":\"U8\",\"shape\":[2],\"data_offsets\":[1,3]}}",
                         {1, 2, 3}));
    put("safetensors", "hole", safetensors_file("{\"x\":{\"dtype\":\"U8\",\"shape\":[1],\"data_offsets\":[1,2]}}", {1, 2}));
    std::vector<uint8_t> long_header = safetensors_file("{}", {});
    long_header[0] = 0xff;
    put("safetensors", "header-too-long", long_header);
}

// ---- OVS labels ----

void ovs_seeds(const std::string& source_dir) {
    put("ovs_label", "frame_00001.json", bytes_of(source_dir + "/tests/data/ovs/frame_00001.json"));
    put("ovs_label", "small.json",
        std::string(R"({"info": {"name": "frame_00002.jpg", "width": 16, "height": 12},
 "objects": [{"category": "mug", "bbox": [1, 1, 6, 9], "segmentation": [[1, 1], [6, 1], [6, 9], [1, 9]]},
             {"category": "tea pot", "bbox": [8.5, 2, 15, 11.5], "segmentation": [[8.5, 2], [15, 6], [9, 11.5]]},
             {"category": "mug", "bbox": [0, 0, 0, 0], "segmentation": [[3, 3]]},
             {"category": "line", "bbox": [0, 11, 15, 11], "segmentation": [[-4, 11], [20, 11]]}]})"));
    put("ovs_label", "empty-objects.json", std::string(R"({"info": {"name": "a.jpg", "width": 1, "height": 1}, "objects": []})"));
    // Near-valid: a missing field, a size out of range.
    put("ovs_label", "no-bbox.json",
        std::string(R"({"info": {"name": "a.jpg", "width": 4, "height": 4}, "objects": [{"category": "x", "segmentation": []}]})"));
    put("ovs_label", "too-wide.json", std::string(R"({"info": {"name": "a.jpg", "width": 70000, "height": 1}, "objects": []})"));
}

// ---- transforms.json ----

void transforms_seeds() {
    put("transforms_json", "nerf-synthetic.json", std::string(R"({
  "camera_angle_x": 0.6911112070083618,
  "frames": [
    {"file_path": "./train/r_0", "rotation": 0.012566370614359171,
     "transform_matrix": [[-0.9999, 0.0042, -0.0133, -0.0538], [-0.0140, -0.2997, 0.9539, 3.8455],
                          [0.0, 0.9540, 0.2997, 1.2081], [0.0, 0.0, 0.0, 1.0]]},
    {"file_path": "./train/r_10",
     "transform_matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 4], [0, 0, 0, 1]]},
    {"file_path": "./train/r_2",
     "transform_matrix": [[0, 0, 1, 4], [1, 0, 0, 0], [0, 1, 0, 0]]}
  ]
})"));
    put("transforms_json", "instant-ngp.json", std::string(R"({
  "fl_x": 1100.5, "fl_y": 1098.0, "cx": 640.0, "cy": 360.0, "w": 1280, "h": 720,
  "k1": 0.01, "k2": -0.002, "k3": 0.0, "p1": 0.0001, "p2": -0.0002, "camera_model": "OPENCV",
  "aabb_scale": 16,
  "frames": [
    {"file_path": "images/0001.jpg", "sharpness": 30.5,
     "transform_matrix": [[1, 0, 0, 0.5], [0, 1, 0, 0.1], [0, 0, 1, -2], [0, 0, 0, 1]]},
    {"file_path": "images/0002.jpg", "fl_x": 900, "cx": 600, "w": 1200, "camera_angle_y": 1.0,
     "transform_matrix": [[0, -1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 3], [0, 0, 0, 1]]}
  ]
})"));
    put("transforms_json", "langsvr-bounds.json", std::string(R"({
  "camera_angle_x": 0.8, "camera_angle_y": 0.6, "w": 64, "h": 48,
  "langsvr_bounds": {"center": [0.0, 0.5, -1.0], "radius": 2.5},
  "frames": [{"file_path": "train/view_000.png", "transform_matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 5], [0, 0, 0, 1]]}]
})"));
    // Near-valid: a fisheye camera, a frame without a focal length.
    put("transforms_json", "fisheye.json", std::string(R"({"fl_x": 300, "is_fisheye": true,
  "frames": [{"file_path": "a.png", "transform_matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}]})"));
    put("transforms_json", "no-focal.json", std::string(R"({"frames": [{"file_path": "a.png",
  "transform_matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}]})"));
}

// ---- COLMAP ----

void colmap_seeds() {
    put("colmap_text", "cameras.txt", std::string(
        "# Camera list with one line of data per camera:\n"
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
        "# Number of cameras: 6\n"
        "1 PINHOLE 640 480 500.5 501 320 240\n"
        "2 SIMPLE_PINHOLE 320 240 260 160 120\n"
        "3 SIMPLE_RADIAL 800 600 700 400 300 0.01\n"
        "4 RADIAL 800 600 700 400 300 0.01 -0.002\r\n"
        "5 OPENCV 1280 720 1000 1001 640 360 0.1 -0.05 0.001 0.002\n"
        "6 OPENCV_FISHEYE 100 100 50 50 50 50 0 0 0 0\n"));
    put("colmap_text", "images.txt", std::string(
        "# Image list with two lines of data per image:\n"
        "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
        "#   POINTS2D[] as (X, Y, POINT3D_ID)\n"
        "1 0.851 0.156 -0.490 0.103 -0.5 1.2 3.4 1 frame 0001.png\n"
        "10.5 20.25 3 11 12 -1\n"
        "2 1 0 0 0 0 0 0 2 sub/dir/img2.jpg\n"
        "\n"
        "3 +1e0 0 0 0 1 2 3 5 c.png\t\n"
        "1 2 7\n"));
    put("colmap_text", "points3D.txt", std::string(
        "# 3D point list with one line of data per point:\n"
        "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
        "1 0.5 0.25 2 255 128 0 0.8 1 0 2 3\n"
        "2 -1 -1 4 0 0 0 1.5 1 1\n"));
    // Near-valid: too few parameters for the model, an image line cut short.
    put("colmap_text", "cameras-bad-params.txt", std::string("1 OPENCV 640 480 500 500 320 240\n"));
    put("colmap_text", "images-short.txt", std::string("1 1 0 0 0 0 0 0\n"));

    struct Cam {
        int32_t id, model;
        uint64_t w, h;
        std::vector<double> params;
    };
    const std::vector<Cam> cams = {{1, 1, 640, 480, {500.5, 501, 320, 240}},
                                   {2, 0, 320, 240, {260, 160, 120}},
                                   {3, 4, 1280, 720, {1000, 1001, 640, 360, 0.1, -0.05, 0.001, 0.002}},
                                   {4, 2, 800, 600, {700, 400, 300, 0.01}}};
    std::vector<uint8_t> cb;
    append(cb, uint64_t(cams.size()));
    for (const Cam& c : cams) {
        append(cb, c.id);
        append(cb, c.model);
        append(cb, c.w);
        append(cb, c.h);
        for (double p : c.params) append(cb, p);
    }
    put("colmap_binary", "cameras.bin", cb);

    std::vector<uint8_t> ib;
    append(ib, uint64_t(2));
    for (int k = 0; k < 2; ++k) {
        append(ib, int32_t(10 + k));
        for (double q : {0.851, 0.156, -0.490, 0.103}) append(ib, q);
        for (double t : {-0.5, 1.2, 3.4 + k}) append(ib, t);
        append(ib, int32_t(1 + k));
        const std::string name = k ? "images/b.png" : "a.jpg";
        ib.insert(ib.end(), name.begin(), name.end());
        ib.push_back(0);
        append(ib, uint64_t(k));  // 2D points
        for (int p = 0; p < k; ++p) {
            append(ib, 10.5);
            append(ib, 20.25);
            append(ib, int64_t(-1));
        }
    }
    put("colmap_binary", "images.bin", ib);

    std::vector<uint8_t> pb;
    append(pb, uint64_t(2));
    for (int k = 0; k < 2; ++k) {
        append(pb, uint64_t(k + 1));
        for (double x : {0.5, 0.25, 2.0}) append(pb, x);
        for (uint8_t c : {255, 128, 0}) pb.push_back(c);
        append(pb, 0.8);
        append(pb, uint64_t(k + 1));  // track length
        for (int t = 0; t <= k; ++t) {
            append(pb, int32_t(10 + t));
            append(pb, int32_t(t));
        }
    }
    put("colmap_binary", "points3D.bin", pb);
    // Near-valid: a count larger than the file holds, an unknown model id.
    std::vector<uint8_t> big = cb;
    big[7] = 0x40;
    put("colmap_binary", "cameras-huge-count.bin", big);
    std::vector<uint8_t> unknown = cb;
    unknown[12] = 99;  // model id of the first camera
    put("colmap_binary", "cameras-unknown-model.bin", unknown);
}

// ---- images ----

// A PNG of 16-bit samples, which stb cannot write: one IDAT of zlib'd filter-0 rows.
std::vector<uint8_t> png16(int w, int h, int channels) {
    const uint8_t color_type = channels == 1 ? 0 : channels == 2 ? 4 : channels == 3 ? 2 : 6;
    std::vector<uint8_t> raw;
    for (int y = 0; y < h; ++y) {
        raw.push_back(0);
        for (int x = 0; x < w * channels; ++x) {
            const uint16_t v = uint16_t((x * 4099 + y * 257) & 0xffff);
            raw.push_back(uint8_t(v >> 8));
            raw.push_back(uint8_t(v & 0xff));
        }
    }
    uLongf zlen = compressBound(uLong(raw.size()));
    std::vector<uint8_t> z(zlen);
    if (compress(z.data(), &zlen, raw.data(), uLong(raw.size())) != Z_OK) throw std::runtime_error("zlib failed");
    z.resize(zlen);
    std::vector<uint8_t> png = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
    auto chunk = [&](const char* type, const std::vector<uint8_t>& body) {
        const uint32_t n = uint32_t(body.size());
        for (int s = 24; s >= 0; s -= 8) png.push_back(uint8_t(n >> s));
        std::vector<uint8_t> typed(type, type + 4);
        typed.insert(typed.end(), body.begin(), body.end());
        png.insert(png.end(), typed.begin(), typed.end());
        const uint32_t crc = crc32(typed.data(), typed.size());
        for (int s = 24; s >= 0; s -= 8) png.push_back(uint8_t(crc >> s));
    };
    std::vector<uint8_t> ihdr;
    for (uint32_t v : {uint32_t(w), uint32_t(h)})
        for (int s = 24; s >= 0; s -= 8) ihdr.push_back(uint8_t(v >> s));
    for (uint8_t v : {uint8_t(16), color_type, uint8_t(0), uint8_t(0), uint8_t(0)}) ihdr.push_back(v);
    chunk("IHDR", ihdr);
    chunk("IDAT", z);
    chunk("IEND", {});
    return png;
}

Image8 pattern8(int w, int h, int c) {
    Image8 img(w, h, c);
    for (size_t i = 0; i < img.data.size(); ++i) img.data[i] = uint8_t((i * 37 + i / 7) & 0xff);
    return img;
}

// An EXR of half or float channels with the given compression, scanlines or tiles.
void exr_seed(const fs::path& tmp, const std::string& name, Imf::Compression compression, Imf::PixelType type,
              const std::vector<std::string>& channels, bool tiled) {
    const int w = 5, h = 4;
    Imf::Header header(w, h);
    header.compression() = compression;
    for (const auto& n : channels) header.channels().insert(n, Imf::Channel(type));
    std::vector<float> f(size_t(w) * h * channels.size());
    std::vector<uint16_t> half_bits(f.size());
    for (size_t i = 0; i < f.size(); ++i) {
        f[i] = float(i % 11) * 0.125f - 0.5f;
        half_bits[i] = float_to_half(f[i]);
    }
    Imf::FrameBuffer fb;
    const size_t item = type == Imf::HALF ? 2 : 4;
    char* base = type == Imf::HALF ? reinterpret_cast<char*>(half_bits.data()) : reinterpret_cast<char*>(f.data());
    const size_t xs = item * channels.size(), ys = xs * size_t(w);
    for (size_t c = 0; c < channels.size(); ++c) fb.insert(channels[c], Imf::Slice(type, base + c * item, xs, ys));
    const std::string path = (tmp / (name + ".exr")).string();
    if (tiled) {
        header.setTileDescription(Imf::TileDescription(2, 2, Imf::ONE_LEVEL));
        Imf::TiledOutputFile file(path.c_str(), header);
        file.setFrameBuffer(fb);
        file.writeTiles(0, file.numXTiles() - 1, 0, file.numYTiles() - 1);
    } else {
        Imf::OutputFile file(path.c_str(), header);
        file.setFrameBuffer(fb);
        file.writePixels(h);
    }
    put("image", name, bytes_of(path));
}

// Two scanline parts (the reader decodes the first).
void exr_multipart_seed(const fs::path& tmp) {
    const int w = 3, h = 2;
    std::vector<float> values(size_t(w) * h, 0.25f);
    std::vector<Imf::Header> headers(2, Imf::Header(w, h));
    for (size_t i = 0; i < headers.size(); ++i) {
        headers[i].setName(i ? "second" : "first");
        headers[i].setType(Imf::SCANLINEIMAGE);
        headers[i].compression() = Imf::ZIP_COMPRESSION;
        headers[i].channels().insert("Y", Imf::Channel(Imf::FLOAT));
    }
    const std::string path = (tmp / "multipart.exr").string();
    {
        Imf::MultiPartOutputFile file(path.c_str(), headers.data(), int(headers.size()));
        for (int i = 0; i < 2; ++i) {
            Imf::OutputPart part(file, i);
            Imf::FrameBuffer fb;
            fb.insert("Y", Imf::Slice(Imf::FLOAT, reinterpret_cast<char*>(values.data()), sizeof(float), sizeof(float) * w));
            part.setFrameBuffer(fb);
            part.writePixels(h);
        }
    }
    put("image", "exr-multipart", bytes_of(path));
}

void image_seeds(const fs::path& tmp) {
    for (int c = 1; c <= 4; ++c) {
        const std::string path = (tmp / "p.png").string();
        write_png(path, pattern8(5 - c % 2, 3 + c, c));
        put("image", "png8-c" + std::to_string(c), bytes_of(path));
    }
    put("image", "png16-c1", png16(3, 2, 1));
    put("image", "png16-c4", png16(2, 3, 4));
    std::vector<uint8_t> jpeg;
    auto sink = [](void* ctx, void* data, int size) {
        auto* out = static_cast<std::vector<uint8_t>*>(ctx);
        out->insert(out->end(), static_cast<uint8_t*>(data), static_cast<uint8_t*>(data) + size);
    };
    const Image8 rgb = pattern8(9, 7, 3);
    stbi_write_jpg_to_func(sink, &jpeg, rgb.width, rgb.height, 3, rgb.data.data(), 80);
    put("image", "jpeg-rgb", jpeg);
    jpeg.clear();
    const Image8 gray = pattern8(8, 8, 1);
    stbi_write_jpg_to_func(sink, &jpeg, gray.width, gray.height, 1, gray.data.data(), 50);
    put("image", "jpeg-gray", jpeg);

    // EXR through the library's writer (ZIP, float), then other compressions and layouts.
    ImageF y(4, 3, 1);
    for (size_t i = 0; i < y.data.size(); ++i) y.data[i] = float(i) * 0.5f;
    write_exr((tmp / "y.exr").string(), y);
    put("image", "exr-zip-y", bytes_of((tmp / "y.exr").string()));
    ImageF five(3, 2, 5);
    for (size_t i = 0; i < five.data.size(); ++i) five.data[i] = -float(i);
    write_exr((tmp / "c5.exr").string(), five);
    put("image", "exr-zip-c5", bytes_of((tmp / "c5.exr").string()));
    exr_seed(tmp, "exr-none-rgb-half", Imf::NO_COMPRESSION, Imf::HALF, {"R", "G", "B"}, false);
    exr_seed(tmp, "exr-rle-rgba-half", Imf::RLE_COMPRESSION, Imf::HALF, {"A", "B", "G", "R"}, false);
    exr_seed(tmp, "exr-piz-ya", Imf::PIZ_COMPRESSION, Imf::HALF, {"Y", "A"}, false);
    exr_seed(tmp, "exr-pxr24-float", Imf::PXR24_COMPRESSION, Imf::FLOAT, {"Z"}, false);
    exr_seed(tmp, "exr-b44-half", Imf::B44_COMPRESSION, Imf::HALF, {"R", "G", "B"}, false);
    exr_seed(tmp, "exr-dwaa-half", Imf::DWAA_COMPRESSION, Imf::HALF, {"R", "G", "B"}, false);
    exr_seed(tmp, "exr-zips-tiled", Imf::ZIPS_COMPRESSION, Imf::FLOAT, {"c000", "c001"}, true);
    exr_multipart_seed(tmp);
    // Near-valid: a PNG cut inside its data, an EXR cut after its header.
    const std::vector<uint8_t> p = png16(3, 2, 1);
    put("image", "png-truncated", std::vector<uint8_t>(p.begin(), p.end() - 20));
    const std::vector<uint8_t> e = bytes_of((tmp / "y.exr").string());
    put("image", "exr-truncated", std::vector<uint8_t>(e.begin(), e.end() - 10));  // inside the pixel data
}

}  // namespace

int main(int argc, char** argv) {
    if (argc != 2) {
        std::fprintf(stderr, "usage: %s <output folder>\n", argv[0]);
        return 2;
    }
    try {
        g_out = argv[1];
        const fs::path tmp = g_out / ".tmp";
        fs::create_directories(tmp);
        const std::string source_dir = LANGSVR_SOURCE_DIR;
        lsvr_seeds(source_dir);
        npy_seeds(tmp);
        safetensors_seeds();
        ovs_seeds(source_dir);
        transforms_seeds();
        colmap_seeds();
        image_seeds(tmp);
        fs::remove_all(tmp);
    } catch (const std::exception& e) {
        std::fprintf(stderr, "fuzz_make_corpus: %s\n", e.what());
        return 1;
    }
    return 0;
}
