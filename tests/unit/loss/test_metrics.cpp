// SPDX-License-Identifier: Apache-2.0
// PSNR and SSIM metrics on ImageF / Image8, and their shape validation.
#include <doctest/doctest.h>

#include <cmath>
#include <random>

#include "langsvr/loss/image_losses.h"
#include "langsvr/loss/metrics.h"
#include "test_support.h"

namespace {

using namespace langsvr;

ImageF random_imagef(std::mt19937_64& rng, int w, int h, int c, float lo = 0.f, float hi = 1.f) {
    std::uniform_real_distribution<float> u(lo, hi);
    ImageF img(w, h, c);
    for (auto& x : img.data) x = u(rng);
    return img;
}

}  // namespace

TEST_CASE("psnr known values") {
    std::mt19937_64 rng(21);
    const ImageF a = random_imagef(rng, 40, 30, 3, 0.f, 0.5f);
    CHECK(loss::psnr(a, a) == loss::psnr_cap);
    for (float d : {0.5f, 0.1f, 0.01f}) {
        ImageF b = a;
        for (auto& x : b.data) x += d;
        // Float rounding of a + d is ~1e-8, far below the tolerance.
        CHECK(loss::psnr(a, b) == doctest::Approx(-20.0 * std::log10(double(d))).epsilon(1e-5));
    }
    const ImageF b = random_imagef(rng, 40, 30, 3);
    const double m = loss::mse<float>(a.data.data(), b.data.data(), 40, 30, 3, nullptr);
    CHECK(loss::psnr(a, b) == doctest::Approx(10.0 * std::log10(1.0 / m)).epsilon(1e-12));
}

TEST_CASE("psnr on 8-bit images") {
    Image8 a(16, 12, 3, 100), b(16, 12, 3, 110);
    CHECK(loss::psnr(a, a) == loss::psnr_cap);
    CHECK(loss::psnr(a, b) == doctest::Approx(-20.0 * std::log10(10.0 / 255.0)).epsilon(1e-12));
}

TEST_CASE("ssim metric equals 1 - ssim_loss") {
    std::mt19937_64 rng(22);
    const ImageF a = random_imagef(rng, 37, 26, 3), b = random_imagef(rng, 37, 26, 3);
    CHECK(loss::ssim(a, a) == doctest::Approx(1.0).epsilon(1e-12));
    const double s = loss::ssim(a, b);
    CHECK(s == doctest::Approx(1.0 - loss::ssim_loss<float>(a.data.data(), b.data.data(), 37, 26, 3, nullptr)));
    CHECK(s < 0.5);  // independent noise images are nearly uncorrelated

    // 8-bit overload: same as converting to [0,1] floats.
    Image8 a8(37, 26, 1), b8(37, 26, 1);
    std::uniform_int_distribution<int> u(0, 255);
    for (size_t i = 0; i < a8.data.size(); ++i) a8.data[i] = uint8_t(u(rng)), b8.data[i] = uint8_t(u(rng));
    ImageF af(37, 26, 1), bf(37, 26, 1);
    for (size_t i = 0; i < a8.data.size(); ++i) af.data[i] = a8.data[i] / 255.f, bf.data[i] = b8.data[i] / 255.f;
    CHECK(loss::ssim(a8, b8) == doctest::Approx(loss::ssim(af, bf)).epsilon(1e-6));
    CHECK(loss::ssim(a8, a8) == doctest::Approx(1.0).epsilon(1e-12));
}

TEST_CASE("metrics reject mismatched or empty images") {
    const ImageF a(64, 48, 3), b(64, 48, 1), c(48, 64, 3);
    LANGSVR_CHECK_ERROR_CONTAINS(loss::psnr(a, b), "64x48x3");
    LANGSVR_CHECK_ERROR_CONTAINS(loss::psnr(a, b), "64x48x1");
    LANGSVR_CHECK_ERROR_CONTAINS(loss::ssim(a, c), "48x64x3");
    LANGSVR_CHECK_ERROR_CONTAINS(loss::ssim(Image8(20, 20, 3), Image8(20, 21, 3)), "20x21x3");
    LANGSVR_CHECK_ERROR_CONTAINS(loss::psnr(ImageF(), ImageF()), "empty");
    LANGSVR_CHECK_ERROR_CONTAINS(loss::ssim(ImageF(8, 8, 1), ImageF(8, 8, 1)), "smaller");
    try {
        loss::psnr(a, c);
        FAIL("expected an error");
    } catch (const Error& e) {
        CHECK(e.status() == Status::invalid_argument);
    }
}
