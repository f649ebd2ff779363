// SPDX-License-Identifier: Apache-2.0
// Depth priors and geometry features from .npy, .exr and .png, resampled to the view size.
#include <doctest/doctest.h>

#include <cmath>
#include <limits>

#include "io_fixtures.h"
#include "langsvr/dataset.h"
#include "langsvr/io/npy.h"
#include "langsvr/io/view_priors.h"

using namespace langsvr;
using langsvr::test::TempDir;

TEST_CASE("view priors: depth from npy shapes, exr and 16-bit png, resampled by nearest pixel centre") {
    TempDir dir;
    std::vector<float> d(6 * 4);
    for (size_t i = 0; i < d.size(); ++i) d[i] = 1.0f + float(i);
    d[5] = std::numeric_limits<float>::quiet_NaN();
    write_npy(dir.file("a.npy"), {4, 6}, d.data());
    const ImageF a = read_depth_prior(dir.file("a.npy"), 6, 4);
    CHECK(a.width == 6);
    CHECK(a.data[0] == 1.0f);
    CHECK(a.data[5] == 0.0f);  // NaN: no prior
    CHECK(a.data[23] == 24.0f);
    write_npy(dir.file("b.npy"), {1, 4, 6}, d.data());
    write_npy(dir.file("c.npy"), {4, 6, 1}, d.data());
    CHECK(read_depth_prior(dir.file("b.npy"), 6, 4).data == a.data);
    CHECK(read_depth_prior(dir.file("c.npy"), 6, 4).data == a.data);
    // Twice the size: each source pixel becomes a 2x2 block.
    const ImageF up = read_depth_prior(dir.file("a.npy"), 12, 8);
    for (int y = 0; y < 8; ++y)
        for (int x = 0; x < 12; ++x) CHECK(up.at(x, y, 0) == a.at(x / 2, y / 2, 0));
    ImageF e(6, 4, 1);
    e.data = a.data;
    write_exr(dir.file("e.exr"), e);
    CHECK(read_depth_prior(dir.file("e.exr"), 6, 4).data == a.data);
    // 16-bit PNG (millimetres): integer values are kept.
    std::vector<uint16_t> mm(24);
    for (size_t i = 0; i < mm.size(); ++i) mm[i] = uint16_t(1000 + 37 * i);
    test::write_png16(dir.file("p.png"), 6, 4, 1, mm);
    const ImageF p = read_depth_prior(dir.file("p.png"), 6, 4);
    for (size_t i = 0; i < mm.size(); ++i) CHECK(p.data[i] == float(mm[i]));

    write_npy(dir.file("bad.npy"), {2, 4, 3}, std::vector<float>(24, 1.0f).data());
    LANGSVR_CHECK_ERROR_CONTAINS(read_depth_prior(dir.file("bad.npy"), 6, 4), "bad.npy: a depth prior must be (H, W)");
    write_exr(dir.file("rgb.exr"), ImageF(3, 2, 3, 1.0f));
    LANGSVR_CHECK_ERROR_CONTAINS(read_depth_prior(dir.file("rgb.exr"), 6, 4), "rgb.exr: a depth prior must have one channel");
    test::write_file(dir.file("d.tiff"), "x");
    LANGSVR_CHECK_ERROR_CONTAINS(read_depth_prior(dir.file("d.tiff"), 6, 4), "d.tiff: depth priors are read from");
    LANGSVR_CHECK_ERROR_CONTAINS(read_depth_prior(dir.file("missing.npy"), 6, 4), "missing.npy");
}

TEST_CASE("view priors: geometry features (H, W, C) and (C, H, W), bilinear resampling, exr") {
    TempDir dir;
    const int H = 3, W = 5, C = 2;
    std::vector<float> hwc(size_t(H) * W * C), chw(hwc.size());
    for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x)
            for (int c = 0; c < C; ++c) {
                const float v = float(10 * x + 100 * y + c);
                hwc[(size_t(y) * W + x) * C + c] = v;
                chw[(size_t(c) * H + y) * W + x] = v;
            }
    write_npy(dir.file("hwc.npy"), {H, W, C}, hwc.data());
    write_npy(dir.file("chw.npy"), {C, H, W}, chw.data());
    const ImageF a = read_geometry_features(dir.file("hwc.npy"), W, H);
    CHECK(a.channels == C);
    CHECK(a.data == hwc);
    CHECK(read_geometry_features(dir.file("chw.npy"), W, H).data == hwc);
    // Bilinear at pixel centres: the field is linear in x and y, so resampling reproduces it
    // exactly inside (borders clamp to the edge values).
    const ImageF up = read_geometry_features(dir.file("hwc.npy"), 2 * W, 2 * H);
    for (int y = 1; y < 2 * H - 1; ++y)
        for (int x = 1; x < 2 * W - 1; ++x) {
            const double sx = (x + 0.5) / 2 - 0.5, sy = (y + 0.5) / 2 - 0.5;
            CHECK(up.at(x, y, 1) == doctest::Approx(10 * sx + 100 * sy + 1).epsilon(1e-6));
        }
    CHECK(up.at(0, 0, 0) == 0.0f);
    ImageF e(W, H, 4, 0.5f);
    write_exr(dir.file("f.exr"), e);
    CHECK(read_geometry_features(dir.file("f.exr"), W, H).channels == 4);
    hwc[3] = std::numeric_limits<float>::infinity();
    write_npy(dir.file("inf.npy"), {H, W, C}, hwc.data());
    LANGSVR_CHECK_ERROR_CONTAINS(read_geometry_features(dir.file("inf.npy"), W, H), "inf.npy: non-finite value at pixel 1 channel 1");
    write_npy(dir.file("rank4.npy"), {1, H, W, C}, hwc.data());
    LANGSVR_CHECK_ERROR_CONTAINS(read_geometry_features(dir.file("rank4.npy"), W, H), "must be (H, W, C) or (C, H, W)");
}
