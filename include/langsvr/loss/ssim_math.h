// SPDX-License-Identifier: Apache-2.0
/// @file ssim_math.h
/// @brief Per-position SSIM math shared by the CPU loss and (later) the CUDA kernels.
///
/// SSIM at one window position, from the Gaussian-weighted raw moments of the prediction x and
/// the target y (mu_x = E[x], exx = E[x^2], exy = E[xy], ...):
///   S = (2 mu_x mu_y + C1)(2 s_xy + C2) / ((mu_x^2 + mu_y^2 + C1)(s_xx + s_yy + C2)),
///   s_xx = exx - mu_x^2, s_yy = eyy - mu_y^2, s_xy = exy - mu_x mu_y.
/// The derivatives are taken w.r.t. the raw moments of x (not the variances) because the raw
/// moments are plain linear filters of x, x^2 and xy, whose adjoint is again a filter.
#pragma once

#include "langsvr/common.h"

namespace langsvr::loss {

inline constexpr int ssim_window = 11;         ///< window side in pixels
inline constexpr int ssim_radius = 5;          ///< (ssim_window - 1) / 2
inline constexpr double ssim_sigma = 1.5;      ///< Gaussian sigma in pixels
inline constexpr double ssim_c1 = 0.01 * 0.01; ///< (K1 * L)^2 with K1 = 0.01, data range L = 1
inline constexpr double ssim_c2 = 0.03 * 0.03; ///< (K2 * L)^2 with K2 = 0.03, data range L = 1

/// SSIM value at one position and its partial derivatives w.r.t. x's raw moments.
template <class S>
struct SsimTerm {
    S value;   ///< S
    S d_mu_x;  ///< dS / dE[x]
    S d_exx;   ///< dS / dE[x^2]
    S d_exy;   ///< dS / dE[xy]
};

template <class S>
LANGSVR_HOST_DEVICE inline SsimTerm<S> ssim_term(S mu_x, S mu_y, S exx, S eyy, S exy, S c1, S c2) {
    const S a1 = S(2) * mu_x * mu_y + c1;
    const S a2 = S(2) * (exy - mu_x * mu_y) + c2;
    const S b1 = mu_x * mu_x + mu_y * mu_y + c1;
    const S b2 = (exx - mu_x * mu_x) + (eyy - mu_y * mu_y) + c2;
    // b1 >= c1 > 0 always; b2 >= c2 > 0 up to rounding of the variances, so no zero division.
    const S inv_b1 = S(1) / b1;
    const S inv_b2 = S(1) / b2;
    const S d = inv_b1 * inv_b2;
    const S s = a1 * a2 * d;
    SsimTerm<S> out;
    out.value = s;
    // a1, a2, b1, b2 all depend on mu_x: d a1 = 2 mu_y, d a2 = -2 mu_y, d b1 = 2 mu_x, d b2 = -2 mu_x.
    out.d_mu_x = S(2) * (mu_y * (a2 - a1) * d + mu_x * s * (inv_b2 - inv_b1));
    out.d_exx = -s * inv_b2;
    out.d_exy = S(2) * a1 * d;
    return out;
}

}  // namespace langsvr::loss
