// SPDX-License-Identifier: Apache-2.0
// Private: the two matrix products of the dense MLP (language/autoencoder.h).
//
// Each output element is one fixed sequence of fused multiply-adds, independent of where it
// falls in the blocking, so a row's result never depends on the batch it is computed in:
//  - gemm_nt: C = A W^T. The inner index i feeds lane i mod 8 of eight partial sums (each a
//    chain of fma in increasing i, the last partial step padded with zeros), combined as
//    ((l0 + l4) + (l2 + l6)) + ((l1 + l5) + (l3 + l7)): the order of an 8-wide SIMD reduction.
//  - gemm_nn: C = A B, one chain acc = fma(A[r][i], B[i][o], acc) for i = 0, 1, ..., k - 1.
// The AVX2 + FMA kernels (x86-64, chosen at run time) and the portable code perform exactly
// these operations, so they give the same bits.
#pragma once

#include <cstddef>

namespace langsvr::dense {

/// C [m, n] = A [m, k] W [n, k]^T. Row strides lda, ldw, ldc (in elements). C is overwritten
/// and must not overlap A or W. The double versions are always the portable code.
void gemm_nt(const float* A, size_t lda, const float* W, size_t ldw, float* C, size_t ldc, size_t m, size_t k, size_t n);
void gemm_nt(const double* A, size_t lda, const double* W, size_t ldw, double* C, size_t ldc, size_t m, size_t k,
             size_t n);

/// C [m, n] = A [m, k] B [k, n]. C is overwritten and must not overlap A or B.
void gemm_nn(const float* A, size_t lda, const float* B, size_t ldb, float* C, size_t ldc, size_t m, size_t k, size_t n);
void gemm_nn(const double* A, size_t lda, const double* B, size_t ldb, double* C, size_t ldc, size_t m, size_t k,
             size_t n);

/// Whether the float products use the AVX2 + FMA kernels. set_simd(false) forces the portable
/// code (tests compare the two); set_simd(true) returns to the CPU's best. Returns the new state.
bool simd_enabled();
bool set_simd(bool enable);

}  // namespace langsvr::dense
