// SPDX-License-Identifier: Apache-2.0
/// @file relevancy.h
/// @brief Open-vocabulary query math of the LangSplat / LERF-OVS protocol: relevancy, smoothing,
///        segmentation, localization and per-query evaluation (langsplat-protocol.md §3, §4.4, §4.5).
///
/// Contract:
/// - Relevancy maps are one-channel ImageF (width x height x 1); masks are one-channel ImageT<uint8_t>
///   where any nonzero value means "inside" and the functions here write 0 or 1.
/// - Pixel coordinates are (x, y) = (column, row), origin at the top-left pixel; boxes are inclusive.
/// - Nothing is accumulated into caller buffers: every output is overwritten or returned.
/// - Bad caller values (wrong channel count, empty or inconsistent images, size mismatches,
///   non-finite relevancy values where a max/min is needed) throw Error(Status::invalid_argument)
///   naming the function and the problem.
/// - This is the LangSplat v1 variant (30x30 reflect-101 off-centre box, majority filter with the
///   border off-by-one, level chosen by the maximum); see §4.7 for the other variants.
#pragma once

#include <cstddef>
#include <cstdint>
#include <utility>
#include <vector>

#include "langsvr/image.h"

namespace langsvr::query {

/// The four canonical negative phrases of LERF/LangSplat, encoded once per scene (§3.1).
inline constexpr const char* kCanonicalNegatives[4] = {"object", "things", "stuff", "texture"};
/// Logit scale of the pairwise softmax (temperature 0.1).
inline constexpr double kRelevancyScale = 10.0;
/// Side of the v1 box filter (cv2.filter2D, normalized box, BORDER_REFLECT_101).
inline constexpr int kBoxSize = 30;
/// Largest box side box_filter_reflect101 accepts (the cost is O(size) per pixel).
inline constexpr int kMaxBoxSize = 1024;
/// Default segmentation threshold on clip(2N - 1, 0, 1) (`--mask_thresh`); equivalent to N > 0.7.
inline constexpr float kMaskThreshold = 0.4f;

/// Relevancy r = sigmoid(10 (s_q - max_i s_i)), the closed form of min_i of the pairwise softmax
/// exp(10 s_q) / (exp(10 s_q) + exp(10 s_i)), with s = cos(phi, .).
/// - features [count, dim] row-major, any norm: each row phi is normalized here; a zero row gives
///   s_q = s_i = 0, hence r = 0.5. Non-finite features give NaN.
/// - query [dim] and negatives [num_neg, dim] are taken as unit vectors (not renormalized).
/// - out [count] is overwritten. Dot products are accumulated in double.
/// Throws invalid_argument for dim < 1, num_neg < 1 or a null pointer with count > 0.
void relevancy(const float* features, size_t count, int dim, const float* query, const float* negatives, int num_neg,
               float* out);

/// Reflect-101 index of p on an axis of length n >= 1 (OpenCV BORDER_REFLECT_101:
/// ..., 2, 1 | 0, 1, ..., n-1 | n-2, ...).
/// The reflection repeats (period 2(n-1)), so windows larger than the image stay defined;
/// for n == 1 every index maps to 0 (the image is extended by its single value).
int reflect101(long long p, int n);

/// cv2.filter2D with a normalized size x size box kernel, BORDER_REFLECT_101, anchor at the kernel
/// centre (size/2): the window of pixel x is [x - size/2, x - size/2 + size - 1], i.e.
/// [x - 15, x + 14] for the v1 size 30 (asymmetric for even sizes), [x - k, x + k] for size 2k + 1.
/// One channel only. Window sums are accumulated in double in window order and rounded once to
/// float, so identical window contents give bit-identical outputs (OpenCV may use a DFT for big
/// kernels and differ in the last bits, which can move float ties). Works for any image size >= 1x1,
/// including images smaller than the kernel (repeated reflection; a width-1 or height-1 axis
/// contributes its single value, so a 1x1 image is returned unchanged). Matches cv2.filter2D
/// (OpenCV 4.6, checked black-box on images from 1x1 to 41x33) to within 5e-8. Non-finite inputs
/// propagate into every window that holds them. Throws invalid_argument for size outside
/// [1, kMaxBoxSize], an empty image or channels != 1.
ImageF box_filter_reflect101(const ImageF& image, int size = kBoxSize);

/// LangSplat v1 majority filter (`eval/utils.py: smooth`) of a binary mask: pixel (x, y) becomes 1
/// iff the window rows [max(0, y-3), min(y+4, H-1)) x columns [max(0, x-3), min(x+4, W-1)) holds
/// strictly more ones than zeros (ties -> 0). The exclusive bound H-1 (W-1) is the reference's
/// off-by-one: the last row (column) never lies in any window. An axis of length 1 gives empty
/// windows, hence an all-zero result. Nonzero input values count as 1. Output values are 0/1.
/// Throws invalid_argument for channels != 1 or an empty mask.
ImageT<uint8_t> majority_filter(const ImageT<uint8_t>& mask);

/// R' = 0.5 (R + Box30(R)), the smoothed map used for segmentation and its level choice.
/// Throws invalid_argument for a bad image; non-finite values propagate.
ImageF smoothed_relevancy(const ImageF& relevancy);

/// Predicted mask of one relevancy map, and the map's level-choice score.
struct Segmentation {
    ImageT<uint8_t> mask;  ///< width x height x 1, values 0/1, after the majority filter
    float score = 0;       ///< max of R' (the 0.5-mixed smoothed map), compared across levels
};

/// §3.3: R' = 0.5 (R + Box30(R)); N = (R' - min R') / (max(R' - min R') + 1e-9);
/// mask = clip(2N - 1, 0, 1) > threshold, then majority_filter. N and the threshold test are in
/// double. A constant map gives N = 0 everywhere, hence an empty mask.
/// Throws invalid_argument for a bad image or non-finite values.
Segmentation segment(const ImageF& relevancy, float threshold = kMaskThreshold);

/// Localization result of one relevancy map.
struct Localization {
    float score = 0;                                ///< max of Box30(R) (no 0.5 mixing)
    std::vector<std::pair<int, int>> argmax_pixels;  ///< (x, y) of every pixel equal to score, row-major order
};

/// §4.5: A = Box30(R); score = max A; argmax_pixels = all pixels with A == score (exact float
/// equality, so ties give several pixels). Throws invalid_argument for a bad image or non-finite values.
Localization localize(const ImageF& relevancy);

/// Axis-aligned pixel box with inclusive bounds: x0 <= x <= x1 and y0 <= y <= y1. A box with
/// x0 > x1 or y0 > y1 contains no pixel (it is not reordered here; ovs_labels.h orders its boxes).
struct Box2i {
    int x0 = 0, y0 = 0, x1 = 0, y1 = 0;
};

/// True iff some argmax pixel lies inside some box (bounds inclusive). False for no boxes.
bool localization_hit(const Localization& loc, const std::vector<Box2i>& boxes);

/// Intersection over union of two masks (nonzero = inside): |a and b| / |a or b|.
/// Defined as 0 when both masks are empty: the protocol only queries present objects, so an empty
/// ground truth is a broken label and must not raise the mean. Throws invalid_argument when the
/// shapes differ or a mask has channels != 1.
double iou(const ImageT<uint8_t>& a, const ImageT<uint8_t>& b);

/// Result of one (frame, category) query over the scene's feature levels.
struct QueryEvaluation {
    double iou = 0;              ///< IoU of the chosen segmentation level's mask with the GT mask
    bool hit = false;            ///< localization hit at the chosen localization level
    int segmentation_level = 0;  ///< argmax over levels of Segmentation::score (first on ties)
    int localization_level = 0;  ///< argmax over levels of Localization::score (first on ties)
    size_t predicted_pixels = 0; ///< pixels of the chosen segmentation level's mask
};

/// §4.4 + §4.5 for one query: level_maps holds one relevancy map per level (3 for LangSplat, 1 for
/// GAGS), all of the GT mask's size. The segmentation level maximizes max R', the localization
/// level maximizes max Box30(R), each independently (first index on ties).
/// Throws invalid_argument for no levels, mismatched sizes or bad maps.
QueryEvaluation evaluate_query(const std::vector<ImageF>& level_maps, const ImageT<uint8_t>& gt_mask,
                               const std::vector<Box2i>& gt_boxes, float threshold = kMaskThreshold);

}  // namespace langsvr::query
