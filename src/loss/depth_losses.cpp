// SPDX-License-Identifier: Apache-2.0
#include "langsvr/loss/depth_losses.h"

#include <cmath>

namespace langsvr::loss {

template <class T>
double depth_correlation_loss(const T* r, const T* d, const unsigned char* valid, size_t n, T* dL_dr, double weight) {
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

template double depth_correlation_loss<float>(const float*, const float*, const unsigned char*, size_t, float*, double);
template double depth_correlation_loss<double>(const double*, const double*, const unsigned char*, size_t, double*, double);

}  // namespace langsvr::loss
