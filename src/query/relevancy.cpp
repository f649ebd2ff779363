// SPDX-License-Identifier: Apache-2.0
// LangSplat v1 query math: relevancy, 30x30 reflect-101 box, majority filter, segmentation,
// localization and the per-query level choice (langsplat-protocol.md §3.2-§3.3, §4.4-§4.5).
#include "langsvr/query/relevancy.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "langsvr/common.h"
#include "langsvr/util/parallel.h"

namespace langsvr::query {
namespace {

template <class T>
void check_single_channel(const char* fn, const ImageT<T>& image) {
    if (image.width <= 0 || image.height <= 0)
        throw Error(Status::invalid_argument, fmt::format("{}: empty image {}x{}", fn, image.width, image.height));
    if (image.channels != 1)
        throw Error(Status::invalid_argument,
                    fmt::format("{}: expected 1 channel, got {} ({}x{})", fn, image.channels, image.width,
                                image.height));
    if (image.data.size() != image.num_pixels())
        throw Error(Status::invalid_argument, fmt::format("{}: data size {} does not match shape {}x{}x1", fn,
                                                          image.data.size(), image.width, image.height));
}

void check_finite(const char* fn, const ImageF& image) {
    for (size_t i = 0; i < image.data.size(); ++i)
        if (!std::isfinite(image.data[i]))
            throw Error(Status::invalid_argument,
                        fmt::format("{}: non-finite relevancy {} at pixel ({}, {})", fn, image.data[i],
                                    i % size_t(image.width), i / size_t(image.width)));
}

// Numerically safe logistic function (no overflow of exp for large |z|).
double sigmoid(double z) {
    if (z >= 0) return 1.0 / (1.0 + std::exp(-z));
    const double e = std::exp(z);
    return e / (1.0 + e);
}

// Index table for one axis: table[k] = reflect101(k - anchor, n) for k in [0, n + size - 1).
std::vector<int> reflect_table(int n, int size) {
    const int anchor = size / 2;
    std::vector<int> table(size_t(n) + size_t(size) - 1);
    for (size_t k = 0; k < table.size(); ++k) table[k] = reflect101((long long)k - anchor, n);
    return table;
}

ImageF box_filter_impl(const ImageF& image, int size) {
    const int w = image.width, h = image.height;
    const std::vector<int> tx = reflect_table(w, size), ty = reflect_table(h, size);
    // Horizontal pass: window sums along each row, kept in double for the vertical pass.
    std::vector<double> row_sums(size_t(w) * h);
    parallel_for(
        size_t(h),
        [&](size_t y, int) {
            const float* src = image.data.data() + y * size_t(w);
            double* dst = row_sums.data() + y * size_t(w);
            for (int x = 0; x < w; ++x) {
                double s = 0.0;
                for (int k = 0; k < size; ++k) s += double(src[tx[size_t(x) + k]]);
                dst[x] = s;
            }
        },
        8);
    // Vertical pass, row by row for contiguous access. Each output is summed in window order, so
    // identical window contents give bit-identical results (ties in localize stay ties).
    ImageF out(w, h, 1);
    const double norm = 1.0 / (double(size) * double(size));
    parallel_for(
        size_t(h),
        [&](size_t y, int) {
            std::vector<double> acc(size_t(w), 0.0);
            for (int k = 0; k < size; ++k) {
                const double* src = row_sums.data() + size_t(ty[y + size_t(k)]) * size_t(w);
                for (int x = 0; x < w; ++x) acc[size_t(x)] += src[x];
            }
            float* dst = out.data.data() + y * size_t(w);
            for (int x = 0; x < w; ++x) dst[x] = float(acc[size_t(x)] * norm);
        },
        8);
    return out;
}

ImageF mix_half(const ImageF& relevancy, const ImageF& box) {
    ImageF mixed(relevancy.width, relevancy.height, 1);
    for (size_t i = 0; i < mixed.data.size(); ++i) mixed.data[i] = 0.5f * (relevancy.data[i] + box.data[i]);
    return mixed;
}

// segment() given Box30(R) (shared with localization in evaluate_query).
Segmentation segment_with_box(const ImageF& relevancy, const ImageF& box, float threshold) {
    const ImageF mixed = mix_half(relevancy, box);
    const auto [lo_it, hi_it] = std::minmax_element(mixed.data.begin(), mixed.data.end());
    const double lo = *lo_it, hi = *hi_it;
    const double denom = (hi - lo) + 1e-9;
    ImageT<uint8_t> raw(relevancy.width, relevancy.height, 1);
    for (size_t i = 0; i < mixed.data.size(); ++i) {
        const double n = (double(mixed.data[i]) - lo) / denom;
        const double m = std::clamp(2.0 * n - 1.0, 0.0, 1.0);
        raw.data[i] = m > double(threshold) ? 1 : 0;
    }
    Segmentation seg;
    seg.mask = majority_filter(raw);
    seg.score = float(hi);
    return seg;
}

Localization localize_box(const ImageF& box) {
    Localization loc;
    loc.score = *std::max_element(box.data.begin(), box.data.end());
    for (int y = 0; y < box.height; ++y)
        for (int x = 0; x < box.width; ++x)
            if (box.at(x, y, 0) == loc.score) loc.argmax_pixels.emplace_back(x, y);
    return loc;
}

}  // namespace

void relevancy(const float* features, size_t count, int dim, const float* query, const float* negatives, int num_neg,
               float* out) {
    if (dim < 1) throw Error(Status::invalid_argument, fmt::format("relevancy: dim must be >= 1, got {}", dim));
    if (num_neg < 1)
        throw Error(Status::invalid_argument, fmt::format("relevancy: need at least one negative, got {}", num_neg));
    if (count == 0) return;
    if (!features || !query || !negatives || !out)
        throw Error(Status::invalid_argument, "relevancy: null features, query, negatives or output pointer");
    const size_t d = size_t(dim);
    parallel_for(
        count,
        [&](size_t i, int) {
            const float* phi = features + i * d;
            double norm2 = 0.0, sq = 0.0;
            for (size_t k = 0; k < d; ++k) {
                norm2 += double(phi[k]) * double(phi[k]);
                sq += double(phi[k]) * double(query[k]);
            }
            double smax = -std::numeric_limits<double>::infinity();
            for (int j = 0; j < num_neg; ++j) {
                const float* neg = negatives + size_t(j) * d;
                double s = 0.0;
                for (size_t k = 0; k < d; ++k) s += double(phi[k]) * double(neg[k]);
                smax = std::max(smax, s);
            }
            // Cosines share the 1/|phi| factor; a zero feature has all cosines 0 (r = 0.5).
            const double inv = norm2 > 0.0 ? 1.0 / std::sqrt(norm2) : 0.0;
            const double z = kRelevancyScale * (sq * inv - smax * inv);
            out[i] = float(sigmoid(z));
        },
        256);
}

int reflect101(long long p, int n) {
    if (n <= 1) return 0;
    const long long period = 2LL * (n - 1);
    long long m = p % period;
    if (m < 0) m += period;
    return int(m < n ? m : period - m);
}

ImageF box_filter_reflect101(const ImageF& image, int size) {
    check_single_channel("box_filter_reflect101", image);
    if (size < 1 || size > kMaxBoxSize)
        throw Error(Status::invalid_argument,
                    fmt::format("box_filter_reflect101: size must be in [1, {}], got {}", kMaxBoxSize, size));
    return box_filter_impl(image, size);
}

ImageT<uint8_t> majority_filter(const ImageT<uint8_t>& mask) {
    check_single_channel("majority_filter", mask);
    const int w = mask.width, h = mask.height;
    // Integral image of ones: ii[(y) * (w + 1) + x] = ones in rows [0, y) x cols [0, x).
    std::vector<long long> ii(size_t(w + 1) * size_t(h + 1), 0);
    for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x)
            ii[size_t(y + 1) * (w + 1) + (x + 1)] = (mask.at(x, y, 0) ? 1 : 0) + ii[size_t(y) * (w + 1) + (x + 1)] +
                                                    ii[size_t(y + 1) * (w + 1) + x] - ii[size_t(y) * (w + 1) + x];
    auto ones = [&](int y0, int y1, int x0, int x1) {
        return ii[size_t(y1) * (w + 1) + x1] - ii[size_t(y0) * (w + 1) + x1] - ii[size_t(y1) * (w + 1) + x0] +
               ii[size_t(y0) * (w + 1) + x0];
    };
    ImageT<uint8_t> out(w, h, 1);
    for (int y = 0; y < h; ++y) {
        // The reference's window: [max(0, i-3), min(i+4, n-1)); may be empty when n == 1.
        const int y0 = std::max(0, y - 3), y1 = std::min(y + 4, h - 1);
        for (int x = 0; x < w; ++x) {
            const int x0 = std::max(0, x - 3), x1 = std::min(x + 4, w - 1);
            if (y1 <= y0 || x1 <= x0) continue;  // empty window: no majority, stays 0
            const long long area = (long long)(y1 - y0) * (x1 - x0);
            out.at(x, y, 0) = 2 * ones(y0, y1, x0, x1) > area ? 1 : 0;  // ties -> 0
        }
    }
    return out;
}

ImageF smoothed_relevancy(const ImageF& relevancy) {
    check_single_channel("smoothed_relevancy", relevancy);
    return mix_half(relevancy, box_filter_impl(relevancy, kBoxSize));
}

Segmentation segment(const ImageF& relevancy, float threshold) {
    check_single_channel("segment", relevancy);
    check_finite("segment", relevancy);
    return segment_with_box(relevancy, box_filter_impl(relevancy, kBoxSize), threshold);
}

Localization localize(const ImageF& relevancy) {
    check_single_channel("localize", relevancy);
    check_finite("localize", relevancy);
    return localize_box(box_filter_impl(relevancy, kBoxSize));
}

bool localization_hit(const Localization& loc, const std::vector<Box2i>& boxes) {
    for (const auto& [x, y] : loc.argmax_pixels)
        for (const Box2i& b : boxes)
            if (b.x0 <= x && x <= b.x1 && b.y0 <= y && y <= b.y1) return true;
    return false;
}

double iou(const ImageT<uint8_t>& a, const ImageT<uint8_t>& b) {
    check_single_channel("iou", a);
    check_single_channel("iou", b);
    if (a.width != b.width || a.height != b.height)
        throw Error(Status::invalid_argument,
                    fmt::format("iou: mask shapes differ: {}x{} vs {}x{}", a.width, a.height, b.width, b.height));
    size_t inter = 0, uni = 0;
    for (size_t i = 0; i < a.data.size(); ++i) {
        const bool ia = a.data[i] != 0, ib = b.data[i] != 0;
        inter += (ia && ib) ? 1 : 0;
        uni += (ia || ib) ? 1 : 0;
    }
    return uni == 0 ? 0.0 : double(inter) / double(uni);
}

QueryEvaluation evaluate_query(const std::vector<ImageF>& level_maps, const ImageT<uint8_t>& gt_mask,
                               const std::vector<Box2i>& gt_boxes, float threshold) {
    if (level_maps.empty()) throw Error(Status::invalid_argument, "evaluate_query: no relevancy maps");
    check_single_channel("evaluate_query (gt_mask)", gt_mask);
    QueryEvaluation ev;
    Segmentation best_seg;
    Localization best_loc;
    for (size_t l = 0; l < level_maps.size(); ++l) {
        const ImageF& r = level_maps[l];
        check_single_channel("evaluate_query", r);
        if (r.width != gt_mask.width || r.height != gt_mask.height)
            throw Error(Status::invalid_argument,
                        fmt::format("evaluate_query: level {} map is {}x{} but the GT mask is {}x{}", l, r.width,
                                    r.height, gt_mask.width, gt_mask.height));
        check_finite("evaluate_query", r);
        // One box filter per level serves both the segmentation and the localization score.
        const ImageF box = box_filter_impl(r, kBoxSize);
        Segmentation seg = segment_with_box(r, box, threshold);
        Localization loc = localize_box(box);
        // Strict '>' keeps the first level on ties, like the reference's argmax.
        if (l == 0 || seg.score > best_seg.score) {
            best_seg = std::move(seg);
            ev.segmentation_level = int(l);
        }
        if (l == 0 || loc.score > best_loc.score) {
            best_loc = std::move(loc);
            ev.localization_level = int(l);
        }
    }
    ev.iou = iou(best_seg.mask, gt_mask);
    ev.hit = localization_hit(best_loc, gt_boxes);
    for (uint8_t m : best_seg.mask.data) ev.predicted_pixels += m != 0;
    return ev;
}

}  // namespace langsvr::query
