// SPDX-License-Identifier: Apache-2.0
// Evaluation metrics on whole images, built on the loss functions.
#include "langsvr/loss/metrics.h"

#include <cmath>
#include <vector>

#include <fmt/format.h>

#include "langsvr/common.h"
#include "langsvr/loss/image_losses.h"

namespace langsvr::loss {
namespace {

template <class T>
void check_pair(const char* fn, const ImageT<T>& a, const ImageT<T>& b) {
    if (a.width != b.width || a.height != b.height || a.channels != b.channels)
        throw Error(Status::invalid_argument,
                    fmt::format("{}: image shapes differ: {}x{}x{} vs {}x{}x{}", fn, a.width, a.height,
                                a.channels, b.width, b.height, b.channels));
    if (a.width <= 0 || a.height <= 0 || a.channels <= 0)
        throw Error(Status::invalid_argument,
                    fmt::format("{}: empty image {}x{}x{}", fn, a.width, a.height, a.channels));
    const size_t expected = a.num_pixels() * size_t(a.channels);
    if (a.data.size() != expected || b.data.size() != expected)
        throw Error(Status::invalid_argument,
                    fmt::format("{}: data sizes {} and {} do not match shape {}x{}x{}", fn, a.data.size(),
                                b.data.size(), a.width, a.height, a.channels));
}

double psnr_from_mse(double m) {
    // 10 log10(1/mse) passes the cap at mse = 1e-10; identical images land there too.
    if (!(m > 1e-10)) return psnr_cap;
    return -10.0 * std::log10(m);
}

std::vector<double> to_unit(const Image8& image) {
    std::vector<double> out(image.data.size());
    for (size_t i = 0; i < out.size(); ++i) out[i] = double(image.data[i]) / 255.0;
    return out;
}

}  // namespace

double psnr(const ImageF& a, const ImageF& b) {
    check_pair("psnr", a, b);
    return psnr_from_mse(mse<float>(a.data.data(), b.data.data(), a.width, a.height, a.channels, nullptr));
}

double psnr(const Image8& a, const Image8& b) {
    check_pair("psnr", a, b);
    // Integer differences are exact; only the final mean is floating point.
    double sum = 0.0;
    for (size_t i = 0; i < a.data.size(); ++i) {
        const double d = double(int(a.data[i]) - int(b.data[i]));
        sum += d * d;
    }
    return psnr_from_mse(sum / double(a.data.size()) / (255.0 * 255.0));
}

double ssim(const ImageF& a, const ImageF& b) {
    check_pair("ssim", a, b);
    return 1.0 - ssim_loss<float>(a.data.data(), b.data.data(), a.width, a.height, a.channels, nullptr);
}

double ssim(const Image8& a, const Image8& b) {
    check_pair("ssim", a, b);
    const std::vector<double> ua = to_unit(a), ub = to_unit(b);
    return 1.0 - ssim_loss<double>(ua.data(), ub.data(), a.width, a.height, a.channels, nullptr);
}

}  // namespace langsvr::loss
