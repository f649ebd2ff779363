// SPDX-License-Identifier: Apache-2.0
// LangSplat feature files: round trips, resampling, LangSplat's float32 index maps, and every
// malformed input named in the error.
#include <doctest/doctest.h>

#include <random>

#include "io_fixtures.h"
#include "langsvr/dataset.h"
#include "langsvr/io/langsplat_features.h"
#include "langsvr/io/npy.h"
#include "langsvr/io/transforms_json.h"

using namespace langsvr;
using langsvr::test::TempDir;

namespace {

/// Random features: `rows` unit rows of `dim`, and four w x h maps of indices in [-1, rows).
LanguageFeatures random_features(int rows, int dim, int w, int h, uint32_t seed) {
    std::mt19937 rng(seed);
    std::normal_distribution<float> normal;
    LanguageFeatures f;
    f.dim = dim;
    f.num_rows = rows;
    for (int i = 0; i < rows * dim; ++i) f.rows.push_back(normal(rng));
    std::uniform_int_distribution<int> index(-1, rows - 1);
    for (int l = 0; l < 4; ++l) {
        ImageT<int32_t> m(w, h, 1);
        for (int32_t& v : m.data) v = index(rng);
        f.levels.push_back(std::move(m));
    }
    return f;
}

}  // namespace

TEST_CASE("langsplat features: write then read gives the same rows and maps") {
    TempDir dir;
    const LanguageFeatures f = random_features(7, 12, 9, 5, 3);
    write_langsplat_features(dir.path().string(), "frame_00001", f);
    const LanguageFeatures g = read_langsplat_features(dir.path().string(), "frame_00001", 9, 5);
    CHECK(g.dim == 12);
    CHECK(g.num_rows == 7);
    CHECK(g.rows == f.rows);
    REQUIRE(g.levels.size() == 4);
    for (int l = 0; l < 4; ++l) CHECK(g.levels[size_t(l)].data == f.levels[size_t(l)].data);
    // The maps are stored as LangSplat does: float32 (4, H, W).
    const NpyArray s = read_npy(dir.file("frame_00001_s.npy"));
    CHECK(s.dtype == "<f4");
    CHECK(s.shape == std::vector<int64_t>{4, 5, 9});
}

TEST_CASE("langsplat features: maps at another resolution are resampled by nearest pixel centre") {
    TempDir dir;
    // A 4x2 map read at 8x4 (each source pixel becomes a 2x2 block) and at 2x1 (every other pixel).
    LanguageFeatures f = random_features(8, 3, 4, 2, 5);
    for (int l = 0; l < 4; ++l)
        for (int p = 0; p < 8; ++p) f.levels[size_t(l)].data[size_t(p)] = (p + l) % 8;
    write_langsplat_features(dir.path().string(), "a", f);
    const LanguageFeatures up = read_langsplat_features(dir.path().string(), "a", 8, 4);
    for (int l = 0; l < 4; ++l)
        for (int y = 0; y < 4; ++y)
            for (int x = 0; x < 8; ++x) CHECK(up.levels[size_t(l)].at(x, y, 0) == f.levels[size_t(l)].at(x / 2, y / 2, 0));
    const LanguageFeatures down = read_langsplat_features(dir.path().string(), "a", 2, 1);
    // Centre of output pixel x maps to source (x + 0.5) * 2 -> pixels 1 and 3 of row 1 (centre 0.5 * 2 = 1).
    for (int l = 0; l < 4; ++l) {
        CHECK(down.levels[size_t(l)].at(0, 0, 0) == f.levels[size_t(l)].at(1, 1, 0));
        CHECK(down.levels[size_t(l)].at(1, 0, 0) == f.levels[size_t(l)].at(3, 1, 0));
    }
}

TEST_CASE("langsplat features: integer index maps are accepted too") {
    TempDir dir;
    const LanguageFeatures f = random_features(4, 2, 3, 3, 9);
    write_langsplat_features(dir.path().string(), "b", f);
    std::vector<int32_t> maps;
    for (const auto& m : f.levels) maps.insert(maps.end(), m.data.begin(), m.data.end());
    write_npy(dir.file("b_s.npy"), {4, 3, 3}, maps.data());
    const LanguageFeatures g = read_langsplat_features(dir.path().string(), "b", 3, 3);
    for (int l = 0; l < 4; ++l) CHECK(g.levels[size_t(l)].data == f.levels[size_t(l)].data);
}

TEST_CASE("langsplat features: malformed files name the file and the problem") {
    TempDir dir;
    const std::string d = dir.path().string();
    const LanguageFeatures f = random_features(5, 4, 6, 4, 11);
    write_langsplat_features(d, "c", f);
    LANGSVR_CHECK_ERROR_CONTAINS(read_langsplat_features(d, "missing", 6, 4), "missing_f.npy");

    std::vector<float> maps(size_t(4) * 6 * 4, 0.0f);
    maps[7] = 5.0f;  // one past the last row
    write_npy(dir.file("c_s.npy"), {4, 4, 6}, maps.data());
    LANGSVR_CHECK_ERROR_CONTAINS(read_langsplat_features(d, "c", 6, 4), "c_s.npy: level default pixel (1, 1) holds 5");
    maps[7] = 0.5f;  // not an integer
    write_npy(dir.file("c_s.npy"), {4, 4, 6}, maps.data());
    LANGSVR_CHECK_ERROR_CONTAINS(read_langsplat_features(d, "c", 6, 4), "not a row index");
    maps[7] = -2.0f;
    write_npy(dir.file("c_s.npy"), {4, 4, 6}, maps.data());
    LANGSVR_CHECK_ERROR_CONTAINS(read_langsplat_features(d, "c", 6, 4), "not a row index in [-1, 4]");
    maps[7] = 0.0f;
    write_npy(dir.file("c_s.npy"), {3, 4, 6}, maps.data());  // three levels
    LANGSVR_CHECK_ERROR_CONTAINS(read_langsplat_features(d, "c", 6, 4), "expected mask-index maps of shape (4, H, W)");
    write_npy(dir.file("c_s.npy"), {4, 4, 6}, maps.data());

    std::vector<float> rows = f.rows;
    rows[6] = std::numeric_limits<float>::quiet_NaN();
    write_npy(dir.file("c_f.npy"), {5, 4}, rows.data());
    LANGSVR_CHECK_ERROR_CONTAINS(read_langsplat_features(d, "c", 6, 4), "c_f.npy: row 1 has a non-finite value");
    write_npy(dir.file("c_f.npy"), {20}, f.rows.data());  // rank 1
    LANGSVR_CHECK_ERROR_CONTAINS(read_langsplat_features(d, "c", 6, 4), "c_f.npy: expected feature rows of shape (N, D)");
    const std::vector<int32_t> int_rows(20, 1);
    write_npy(dir.file("c_f.npy"), {5, 4}, int_rows.data());
    LANGSVR_CHECK_ERROR_CONTAINS(read_langsplat_features(d, "c", 6, 4), "must be floating point");
    test::write_file(dir.file("c_f.npy"), "\x93NUMPY garbage");
    LANGSVR_CHECK_ERROR_CONTAINS(read_langsplat_features(d, "c", 6, 4), "c_f.npy");
}

TEST_CASE("langsplat features: text_encoder.json names the encoder, CLIP ViT-B/16 without it") {
    TempDir dir;
    const std::string d = dir.path().string();
    const TextEncoderId clip = read_language_encoder_id(d, 512);
    CHECK(clip.kind == "clip");
    CHECK(clip.model == kLangSplatClipModel);
    CHECK(clip.dim == 512);
    write_language_encoder_id(d, {"lexicon", "", 64, 77});
    const TextEncoderId lex = read_language_encoder_id(d, 64);
    CHECK(lex.kind == "lexicon");
    CHECK(lex.dim == 64);
    CHECK(lex.salt == 77);
    LANGSVR_CHECK_ERROR_CONTAINS(read_language_encoder_id(d, 512), "says the features are 64-d, the feature files hold 512-d rows");
    test::write_file(dir.file("text_encoder.json"), R"({"kind": "word2vec", "dim": 64})");
    LANGSVR_CHECK_ERROR_CONTAINS(read_language_encoder_id(d, 64), "unknown text encoder kind 'word2vec'");
    test::write_file(dir.file("text_encoder.json"), "{");
    LANGSVR_CHECK_ERROR_CONTAINS(read_language_encoder_id(d, 64), "text_encoder.json: not a text encoder description");
}

TEST_CASE("langsplat features: load_dataset attaches language_features/ to every training view") {
    TempDir dir;
    const std::string root = dir.path().string();
    std::filesystem::create_directories(dir.path() / "images");
    nlohmann::json frames = nlohmann::json::array();
    const int n = 9, w = 16, h = 12;
    for (int i = 0; i < n; ++i) {
        const std::string name = fmt::format("r_{}", i);
        write_png((dir.path() / "images" / (name + ".png")).string(), test::pattern_image(w, h, 3, i));
        const Camera c = test::ring_camera(i, n, w, h);
        frames.push_back({{"file_path", "images/" + name + ".png"}, {"transform_matrix", test::gl_matrix(c)}});
    }
    test::write_file(dir.file("transforms.json"), nlohmann::json({{"camera_angle_x", 0.8}, {"frames", frames}}).dump());

    // Without the folder: no language; with it, every training view needs its pair.
    CHECK_FALSE(load_dataset(root).train[0].language.has_value());
    const std::string features = (dir.path() / kLanguageFeaturesFolder).string();
    std::vector<LanguageFeatures> written;
    for (int i = 0; i < n; ++i) {
        // Maps at twice the image size: the loader resamples them.
        written.push_back(random_features(3 + i, 8, 2 * w, 2 * h, uint32_t(100 + i)));
        if (i != 4) write_langsplat_features(features, fmt::format("r_{}", i), written.back());
    }
    LANGSVR_CHECK_ERROR_CONTAINS(load_dataset(root), "r_4_f.npy: missing");
    write_langsplat_features(features, "r_4", written[4]);
    const Dataset ds = load_dataset(root);
    REQUIRE(ds.train.size() == 7);  // views 0 and 8 are held out
    CHECK(ds.text_encoder.kind == "clip");
    for (const View& v : ds.train) {
        REQUIRE(v.language.has_value());
        const int i = std::stoi(v.name.substr(2));
        CHECK(v.language->rows == written[size_t(i)].rows);
        CHECK(v.language->levels[2].width == w);
        CHECK(v.language->levels[2].at(5, 7, 0) == written[size_t(i)].levels[2].at(11, 15, 0));
    }
    CHECK(ds.test[0].language.has_value());  // held-out views get theirs when present

    DatasetOptions none;
    none.language_features = "none";
    CHECK_FALSE(load_dataset(root, none).train[0].language.has_value());
    DatasetOptions elsewhere;
    elsewhere.language_features = dir.file("nowhere");
    LANGSVR_CHECK_ERROR_CONTAINS(load_dataset(root, elsewhere), "nowhere: language feature folder not found");
}
