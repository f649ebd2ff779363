// SPDX-License-Identifier: Apache-2.0
#include "langsvr/loss/depth_losses.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "langsvr/common.h"

namespace langsvr::loss {

namespace {

/// 1 - Pearson over the valid entries; `defined` says whether it was (>= 2 valid, both maps
/// non-constant there). Undefined: returns 0 and adds nothing.
template <class T>
double pearson_loss(const T* r, const T* d, const unsigned char* valid, size_t n, T* dL_dr, double weight, bool* defined) {
    *defined = false;
    double count = 0, sum_r = 0, sum_d = 0;
    for (size_t i = 0; i < n; ++i) {
        if (valid && !valid[i]) continue;
        count += 1;
        sum_r += r[i];
        sum_d += d[i];
    }
    if (count < 2) return 0.0;
    const double mean_r = sum_r / count, mean_d = sum_d / count;
    double var_r = 0, var_d = 0, cov = 0;
    for (size_t i = 0; i < n; ++i) {
        if (valid && !valid[i]) continue;
        const double a = r[i] - mean_r, b = d[i] - mean_d;
        var_r += a * a;
        var_d += b * b;
        cov += a * b;
    }
    var_r /= count;
    var_d /= count;
    cov /= count;
    if (!(var_r > 1e-20) || !(var_d > 1e-20)) return 0.0;
    *defined = true;
    const double sr = std::sqrt(var_r), sd = std::sqrt(var_d);
    const double rho = cov / (sr * sd);
    if (dL_dr) {
        // d rho / d r_i = (b_i / sd - rho * a_i / sr) / (count * sr), with a, b centred values.
        for (size_t i = 0; i < n; ++i) {
            if (valid && !valid[i]) continue;
            const double a = r[i] - mean_r, b = d[i] - mean_d;
            dL_dr[i] += T(-weight * (b / sd - rho * a / sr) / (count * sr));
        }
    }
    return 1.0 - rho;
}

}  // namespace

template <class T>
double depth_correlation_loss(const T* r, const T* d, const unsigned char* valid, size_t n, T* dL_dr, double weight) {
    bool defined = false;
    return pearson_loss(r, d, valid, n, dL_dr, weight, &defined);
}

template <class T>
double patch_depth_correlation_loss(const T* r, const T* d, const unsigned char* valid, int width, int height, int patch, T* dL_dr,
                                    double weight) {
    if (width < 1 || height < 1 || patch < 2)
        throw Error(Status::invalid_argument, "patch_depth_correlation_loss: need a positive image size and a patch of at least 2");
    // Each tile is gathered into contiguous buffers and scored; the gradients of the scored tiles
    // are scaled by 1 / (number of scored tiles) once that number is known.
    std::vector<std::vector<size_t>> tile_pixels;
    std::vector<std::vector<T>> tile_grads;
    std::vector<T> tr, td;
    std::vector<unsigned char> tv;
    double total = 0;
    for (int y0 = 0; y0 < height; y0 += patch)
        for (int x0 = 0; x0 < width; x0 += patch) {
            std::vector<size_t> idx;
            for (int y = y0; y < std::min(height, y0 + patch); ++y)
                for (int x = x0; x < std::min(width, x0 + patch); ++x) idx.push_back(size_t(y) * width + x);
            tr.resize(idx.size()), td.resize(idx.size()), tv.resize(idx.size());
            for (size_t j = 0; j < idx.size(); ++j) {
                tr[j] = r[idx[j]];
                td[j] = d[idx[j]];
                tv[j] = valid ? valid[idx[j]] : 1;
            }
            std::vector<T> tg(idx.size(), T(0));
            bool defined = false;
            const double v = pearson_loss(tr.data(), td.data(), tv.data(), idx.size(), dL_dr ? tg.data() : nullptr, 1.0, &defined);
            if (!defined) continue;
            total += v;
            tile_pixels.push_back(std::move(idx));
            tile_grads.push_back(std::move(tg));
        }
    if (tile_pixels.empty()) return 0.0;
    const double tiles = double(tile_pixels.size());
    if (dL_dr)
        for (size_t t = 0; t < tile_pixels.size(); ++t)
            for (size_t j = 0; j < tile_pixels[t].size(); ++j) dL_dr[tile_pixels[t][j]] += T(weight / tiles * double(tile_grads[t][j]));
    return total / tiles;
}

template <class T>
double expected_depth_correlation_loss(const T* depth, const T* transmittance, const T* prior, int width, int height, int patch,
                                       double min_opacity, T* dL_ddepth, T* dL_dtransmittance, double weight) {
    const size_t pixels = size_t(width) * size_t(height);
    std::vector<T> expected(pixels, T(0)), dL_dexpected(pixels, T(0));
    std::vector<unsigned char> valid(pixels, 0);
    for (size_t p = 0; p < pixels; ++p) {
        const double opacity = 1.0 - double(transmittance[p]);
        valid[p] = prior[p] > 0 && opacity >= min_opacity && opacity > 0;
        if (valid[p]) expected[p] = T(double(depth[p]) / opacity);
    }
    const double loss = patch > 0 ? patch_depth_correlation_loss(expected.data(), prior, valid.data(), width, height, patch,
                                                                 dL_dexpected.data(), weight)
                                  : depth_correlation_loss(expected.data(), prior, valid.data(), pixels, dL_dexpected.data(), weight);
    for (size_t p = 0; p < pixels; ++p) {
        if (!valid[p]) continue;
        const double opacity = 1.0 - double(transmittance[p]), g = double(dL_dexpected[p]);
        if (dL_ddepth) dL_ddepth[p] += T(g / opacity);
        if (dL_dtransmittance) dL_dtransmittance[p] += T(g * double(depth[p]) / (opacity * opacity));
    }
    return loss;
}

template double expected_depth_correlation_loss<float>(const float*, const float*, const float*, int, int, int, double, float*, float*,
                                                       double);
template double expected_depth_correlation_loss<double>(const double*, const double*, const double*, int, int, int, double, double*,
                                                        double*, double);

namespace {

constexpr double kCosEps = 1e-12;

template <class T>
double dot(const T* a, const T* b, int n) {
    double s = 0;
    for (int c = 0; c < n; ++c) s += double(a[c]) * double(b[c]);
    return s;
}

}  // namespace

template <class T>
double pattern_consistency_loss(const T* f, int cf, const T* g, int cg, const unsigned char* valid, int width, int height, T* dL_df,
                                double weight) {
    if (width < 1 || height < 1 || cf < 1 || cg < 1)
        throw Error(Status::invalid_argument, "pattern_consistency_loss: need a positive image size and channel counts");
    const size_t pixels = size_t(width) * height;
    std::vector<double> norm_f(pixels), norm_g(pixels);
    for (size_t p = 0; p < pixels; ++p) {
        norm_f[p] = std::sqrt(dot(f + p * cf, f + p * cf, cf) + kCosEps);
        norm_g[p] = std::sqrt(dot(g + p * cg, g + p * cg, cg) + kCosEps);
    }
    // First pass: the value and each pair's sign; the mean needs the pair count first.
    double total = 0;
    size_t pairs = 0;
    struct Pair {
        size_t p, q;
        double sign, cos_f;
    };
    std::vector<Pair> used;
    for (int y = 0; y < height; ++y)
        for (int x = 0; x < width; ++x)
            for (const auto& o : kPatternOffsets) {
                const int qx = x + o[0], qy = y + o[1];
                if (qx < 0 || qx >= width || qy >= height) continue;
                const size_t p = size_t(y) * width + x, q = size_t(qy) * width + qx;
                if (valid && (!valid[p] || !valid[q])) continue;
                const double cos_f = dot(f + p * cf, f + q * cf, cf) / (norm_f[p] * norm_f[q]);
                const double cos_g = dot(g + p * cg, g + q * cg, cg) / (norm_g[p] * norm_g[q]);
                const double diff = cos_f - cos_g;
                total += std::abs(diff);
                ++pairs;
                if (dL_df && diff != 0) used.push_back({p, q, diff > 0 ? 1.0 : -1.0, cos_f});
            }
    if (pairs == 0) return 0.0;
    if (dL_df) {
        // d cos(a, b) / d a = b / (n(a) n(b)) - cos(a, b) a / n(a)^2.
        const double scale = weight / double(pairs);
        for (const Pair& u : used) {
            const T* a = f + u.p * cf;
            const T* b = f + u.q * cf;
            const double nab = norm_f[u.p] * norm_f[u.q], na2 = norm_f[u.p] * norm_f[u.p], nb2 = norm_f[u.q] * norm_f[u.q];
            const double s = scale * u.sign;
            for (int c = 0; c < cf; ++c) {
                dL_df[u.p * cf + size_t(c)] += T(s * (double(b[c]) / nab - u.cos_f * double(a[c]) / na2));
                dL_df[u.q * cf + size_t(c)] += T(s * (double(a[c]) / nab - u.cos_f * double(b[c]) / nb2));
            }
        }
    }
    return total / double(pairs);
}

std::vector<float> normals_from_depth(const float* depth, const Camera& camera) {
    const int W = camera.width, H = camera.height;
    std::vector<float> normals(size_t(W) * H * 3, 0.0f);
    auto valid = [&](int x, int y) {
        const float z = depth[size_t(y) * W + x];
        return std::isfinite(z) && z > 0;
    };
    auto point = [&](int x, int y) {
        const double z = depth[size_t(y) * W + x];
        return camera.position + camera.to_world_direction(camera.camera_direction(x + 0.5, y + 0.5) * z);
    };
    for (int y = 1; y + 1 < H; ++y)
        for (int x = 1; x + 1 < W; ++x) {
            if (!valid(x, y) || !valid(x - 1, y) || !valid(x + 1, y) || !valid(x, y - 1) || !valid(x, y + 1)) continue;
            Vec3d n = cross(point(x + 1, y) - point(x - 1, y), point(x, y + 1) - point(x, y - 1));
            const double len = norm(n);
            if (!(len > 0)) continue;
            n = n / len;
            if (dot(n, point(x, y) - camera.position) > 0) n = -n;  // face the camera
            float* out = &normals[(size_t(y) * W + x) * 3];
            out[0] = float(n.x);
            out[1] = float(n.y);
            out[2] = float(n.z);
        }
    return normals;
}

template <class T>
double depth_normal_loss(const T* rendered_normal, const float* depth_normal, size_t pixels, T* dL_dnormal, double weight) {
    size_t count = 0;
    for (size_t p = 0; p < pixels; ++p) {
        const float* t = depth_normal + p * 3;
        count += (t[0] != 0 || t[1] != 0 || t[2] != 0);
    }
    if (count == 0) return 0.0;
    const double inv = 1.0 / double(count);
    double sum = 0;
    for (size_t p = 0; p < pixels; ++p) {
        const float* t = depth_normal + p * 3;
        if (t[0] == 0 && t[1] == 0 && t[2] == 0) continue;
        const T* n = rendered_normal + p * 3;
        sum += 1.0 - (double(n[0]) * t[0] + double(n[1]) * t[1] + double(n[2]) * t[2]);
        if (dL_dnormal)
            for (int c = 0; c < 3; ++c) dL_dnormal[p * 3 + c] += T(-weight * inv * t[c]);
    }
    return sum * inv;
}

template double depth_normal_loss<float>(const float*, const float*, size_t, float*, double);
template double depth_normal_loss<double>(const double*, const float*, size_t, double*, double);
template double depth_correlation_loss<float>(const float*, const float*, const unsigned char*, size_t, float*, double);
template double depth_correlation_loss<double>(const double*, const double*, const unsigned char*, size_t, double*, double);
template double patch_depth_correlation_loss<float>(const float*, const float*, const unsigned char*, int, int, int, float*, double);
template double patch_depth_correlation_loss<double>(const double*, const double*, const unsigned char*, int, int, int, double*, double);
template double pattern_consistency_loss<float>(const float*, int, const float*, int, const unsigned char*, int, int, float*, double);
template double pattern_consistency_loss<double>(const double*, int, const double*, int, const unsigned char*, int, int, double*,
                                                 double);

}  // namespace langsvr::loss
