// SPDX-License-Identifier: Apache-2.0
/// @file language_losses.h
/// @brief LangSVR's language-distillation terms on rendered maps (header-only; the CUDA backend
/// reuses the per-pixel function).
///
///   L_f = mean over valid pixels and channels of |sigmoid(c) f - sigmoid(c) a|
///   L_c = mean over valid pixels of -log sigmoid(c)
/// with f the rendered k-channel feature, a the encoded target and c the rendered raw
/// confidence. L_f lets the model lower its confidence where the 2D masks disagree across views;
/// L_c keeps the confidence from collapsing to zero. Pixels without a mask are left out of both.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>

#include "langsvr/common.h"

namespace langsvr::loss {

struct LanguageLossValues {
    double feature = 0;        ///< L_f (unweighted)
    double confidence = 0;     ///< L_c (unweighted)
    size_t valid_pixels = 0;
};

/// -log sigmoid(c), stable for large |c|.
template <class T>
LANGSVR_HOST_DEVICE inline T neg_log_sigmoid(T c) {
    return c >= T(0) ? std::log1p(std::exp(-c)) : -c + std::log1p(std::exp(c));
}

template <class T>
LANGSVR_HOST_DEVICE inline T sigmoid(T c) {
    return c >= T(0) ? T(1) / (T(1) + std::exp(-c)) : std::exp(c) / (T(1) + std::exp(c));
}

/// Evaluates both terms and ADDS lambda_feature * dL_f + lambda_confidence * dL_c to the
/// gradient buffers (either may be null). feature, target, dL_dfeature: [pixels, k];
/// confidence, dL_dconfidence: [pixels]; valid: [pixels] (null: all valid).
template <class T>
LanguageLossValues language_distillation_loss(const T* feature, const T* confidence, const T* target, const uint8_t* valid,
                                              size_t pixels, int k, double lambda_feature, double lambda_confidence,
                                              T* dL_dfeature, T* dL_dconfidence) {
    LanguageLossValues out;
    for (size_t p = 0; p < pixels; ++p) out.valid_pixels += !valid || valid[p];
    if (out.valid_pixels == 0 || k < 1) return out;
    const double inv_feature = 1.0 / (double(out.valid_pixels) * k);
    const double inv_pixels = 1.0 / double(out.valid_pixels);
    for (size_t p = 0; p < pixels; ++p) {
        if (valid && !valid[p]) continue;
        const double s = sigmoid(double(confidence[p]));
        double abs_sum = 0;
        for (int j = 0; j < k; ++j) {
            const double e = double(feature[p * k + j]) - double(target[p * k + j]);
            abs_sum += std::fabs(e);
            // d|s e|/de = s sign(e) (s > 0); 0 at e = 0 (the subgradient the tests use).
            if (dL_dfeature) dL_dfeature[p * k + j] += T(lambda_feature * inv_feature * s * (e > 0 ? 1.0 : e < 0 ? -1.0 : 0.0));
        }
        out.feature += s * abs_sum * inv_feature;
        out.confidence += neg_log_sigmoid(double(confidence[p])) * inv_pixels;
        if (dL_dconfidence) {
            // d s/dc = s (1 - s); d(-log s)/dc = -(1 - s).
            dL_dconfidence[p] += T(lambda_feature * inv_feature * abs_sum * s * (1 - s) - lambda_confidence * inv_pixels * (1 - s));
        }
    }
    return out;
}

}  // namespace langsvr::loss
