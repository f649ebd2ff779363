// SPDX-License-Identifier: Apache-2.0
#include "langsvr/optim/adam.h"

#include <cmath>

#include "langsvr/common.h"
#include "langsvr/util/parallel.h"

namespace langsvr::optim {

void adam_step(float* params, const float* grads, size_t rows, size_t stride, size_t col_begin, size_t col_end,
               AdamState& state, const AdamSettings& s) {
    if (col_end > stride || col_begin >= col_end) throw Error(Status::internal, "adam_step: bad column range");
    const size_t cols = col_end - col_begin;
    if (state.m.size() != rows * cols) state.reset(rows * cols);
    state.step += 1;
    const double bc1 = 1.0 - std::pow(s.beta1, double(state.step));
    const double bc2 = 1.0 - std::pow(s.beta2, double(state.step));
    const float b1 = float(s.beta1), b2 = float(s.beta2);
    const float step_size = float(s.lr / bc1), inv_sqrt_bc2 = float(1.0 / std::sqrt(bc2)), eps = float(s.eps);
    parallel_for(rows, [&](size_t r, int) {
        for (size_t c = 0; c < cols; ++c) {
            const size_t p = r * stride + col_begin + c, q = r * cols + c;
            const float g = grads[p];
            const float m = b1 * state.m[q] + (1.0f - b1) * g;
            const float v = b2 * state.v[q] + (1.0f - b2) * g * g;
            state.m[q] = m;
            state.v[q] = v;
            params[p] -= step_size * m / (std::sqrt(v) * inv_sqrt_bc2 + eps);
        }
    }, 8192);
}

}  // namespace langsvr::optim
