// SPDX-License-Identifier: Apache-2.0
// The dense MLP's matrix products (dense_kernels.h): portable code and AVX2 + FMA kernels that
// perform the same fused multiply-adds in the same order.
#include "language/dense_kernels.h"

#include <atomic>
#include <cmath>
#include <cstdint>

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define LANGSVR_DENSE_X86 1
#include <immintrin.h>
#define LANGSVR_AVX2 __attribute__((target("avx2,fma")))
#endif

namespace langsvr::dense {

namespace {

template <class T>
void nt_portable(const T* A, size_t lda, const T* W, size_t ldw, T* C, size_t ldc, size_t m, size_t k, size_t n) {
    const size_t k8 = (k + 7) / 8 * 8;
    for (size_t r = 0; r < m; ++r) {
        const T* a = A + r * lda;
        for (size_t o = 0; o < n; ++o) {
            const T* w = W + o * ldw;
            T l[8] = {};
            // The padded tail multiplies zeros, as the SIMD kernel's masked loads do.
            for (size_t i = 0; i < k8; ++i) l[i & 7] = std::fma(i < k ? a[i] : T(0), i < k ? w[i] : T(0), l[i & 7]);
            C[r * ldc + o] = ((l[0] + l[4]) + (l[2] + l[6])) + ((l[1] + l[5]) + (l[3] + l[7]));
        }
    }
}

template <class T>
void nn_portable(const T* A, size_t lda, const T* B, size_t ldb, T* C, size_t ldc, size_t m, size_t k, size_t n) {
    for (size_t r = 0; r < m; ++r) {
        T* c = C + r * ldc;
        for (size_t o = 0; o < n; ++o) c[o] = T(0);
        for (size_t i = 0; i < k; ++i) {
            const T a = A[r * lda + i];
            const T* b = B + i * ldb;
            for (size_t o = 0; o < n; ++o) c[o] = std::fma(a, b[o], c[o]);
        }
    }
}

#ifdef LANGSVR_DENSE_X86

LANGSVR_AVX2 inline float hsum8(__m256 v) {
    // ((l0 + l4) + (l2 + l6)) + ((l1 + l5) + (l3 + l7)), as nt_portable combines its lanes.
    __m128 s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
    s = _mm_add_ps(s, _mm_movehl_ps(s, s));
    return _mm_cvtss_f32(_mm_add_ss(s, _mm_shuffle_ps(s, s, 1)));
}

/// R rows x O outputs of C = A W^T.
template <int R, int O>
LANGSVR_AVX2 void nt_tile(const float* A, size_t lda, const float* W, size_t ldw, float* C, size_t ldc, size_t k,
                          __m256i tail) {
    __m256 acc[R][O];
    for (int a = 0; a < R; ++a)
        for (int b = 0; b < O; ++b) acc[a][b] = _mm256_setzero_ps();
    size_t i = 0;
    for (; i + 8 <= k; i += 8) {
        __m256 w[O];
        for (int b = 0; b < O; ++b) w[b] = _mm256_loadu_ps(W + size_t(b) * ldw + i);
        for (int a = 0; a < R; ++a) {
            const __m256 x = _mm256_loadu_ps(A + size_t(a) * lda + i);
            for (int b = 0; b < O; ++b) acc[a][b] = _mm256_fmadd_ps(x, w[b], acc[a][b]);
        }
    }
    if (i < k) {
        __m256 w[O];
        for (int b = 0; b < O; ++b) w[b] = _mm256_maskload_ps(W + size_t(b) * ldw + i, tail);
        for (int a = 0; a < R; ++a) {
            const __m256 x = _mm256_maskload_ps(A + size_t(a) * lda + i, tail);
            for (int b = 0; b < O; ++b) acc[a][b] = _mm256_fmadd_ps(x, w[b], acc[a][b]);
        }
    }
    for (int a = 0; a < R; ++a)
        for (int b = 0; b < O; ++b) C[size_t(a) * ldc + size_t(b)] = hsum8(acc[a][b]);
}

template <int O>
LANGSVR_AVX2 void nt_columns(const float* A, size_t lda, const float* W, size_t ldw, float* C, size_t ldc, size_t m,
                             size_t k, __m256i tail) {
    size_t r = 0;
    for (; r + 4 <= m; r += 4) nt_tile<4, O>(A + r * lda, lda, W, ldw, C + r * ldc, ldc, k, tail);
    for (; r < m; ++r) nt_tile<1, O>(A + r * lda, lda, W, ldw, C + r * ldc, ldc, k, tail);
}

LANGSVR_AVX2 void nt_avx2(const float* A, size_t lda, const float* W, size_t ldw, float* C, size_t ldc, size_t m,
                          size_t k, size_t n) {
    alignas(32) int32_t mask[8];
    for (int j = 0; j < 8; ++j) mask[j] = size_t(j) < k % 8 ? -1 : 0;
    const __m256i tail = _mm256_load_si256(reinterpret_cast<const __m256i*>(mask));
    // Output columns outermost: three rows of W stay in L1 while the rows of A stream by.
    size_t o = 0;
    for (; o + 3 <= n; o += 3) nt_columns<3>(A, lda, W + o * ldw, ldw, C + o, ldc, m, k, tail);
    for (; o < n; ++o) nt_columns<1>(A, lda, W + o * ldw, ldw, C + o, ldc, m, k, tail);
}

/// R rows x 8V columns of C = A B.
template <int R, int V>
LANGSVR_AVX2 void nn_tile(const float* A, size_t lda, const float* B, size_t ldb, float* C, size_t ldc, size_t k) {
    __m256 acc[R][V];
    for (int a = 0; a < R; ++a)
        for (int v = 0; v < V; ++v) acc[a][v] = _mm256_setzero_ps();
    for (size_t i = 0; i < k; ++i) {
        __m256 b[V];
        for (int v = 0; v < V; ++v) b[v] = _mm256_loadu_ps(B + i * ldb + size_t(8 * v));
        for (int a = 0; a < R; ++a) {
            const __m256 x = _mm256_broadcast_ss(A + size_t(a) * lda + i);
            for (int v = 0; v < V; ++v) acc[a][v] = _mm256_fmadd_ps(x, b[v], acc[a][v]);
        }
    }
    for (int a = 0; a < R; ++a)
        for (int v = 0; v < V; ++v) _mm256_storeu_ps(C + size_t(a) * ldc + size_t(8 * v), acc[a][v]);
}

template <int V>
LANGSVR_AVX2 void nn_columns(const float* A, size_t lda, const float* B, size_t ldb, float* C, size_t ldc, size_t m,
                             size_t k) {
    size_t r = 0;
    for (; r + 6 <= m; r += 6) nn_tile<6, V>(A + r * lda, lda, B, ldb, C + r * ldc, ldc, k);
    for (; r < m; ++r) nn_tile<1, V>(A + r * lda, lda, B, ldb, C + r * ldc, ldc, k);
}

LANGSVR_AVX2 void nn_avx2(const float* A, size_t lda, const float* B, size_t ldb, float* C, size_t ldc, size_t m,
                          size_t k, size_t n) {
    // Column panels of B (k x 16) stay in L1 while the rows of A stream by.
    size_t o = 0;
    for (; o + 16 <= n; o += 16) nn_columns<2>(A, lda, B + o, ldb, C + o, ldc, m, k);
    for (; o + 8 <= n; o += 8) nn_columns<1>(A, lda, B + o, ldb, C + o, ldc, m, k);
    for (; o < n; ++o)
        for (size_t r = 0; r < m; ++r) {
            float acc = 0.0f;
            for (size_t i = 0; i < k; ++i) acc = std::fma(A[r * lda + i], B[i * ldb + o], acc);
            C[r * ldc + o] = acc;
        }
}

bool cpu_has_avx2_fma() {
    __builtin_cpu_init();
    return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
}

#else

bool cpu_has_avx2_fma() { return false; }

#endif

std::atomic<int> g_simd{-1};  // -1: not decided yet

}  // namespace

bool simd_enabled() {
    int s = g_simd.load(std::memory_order_relaxed);
    if (s < 0) {
        s = cpu_has_avx2_fma() ? 1 : 0;
        g_simd.store(s, std::memory_order_relaxed);
    }
    return s != 0;
}

bool set_simd(bool enable) {
    g_simd.store(enable && cpu_has_avx2_fma() ? 1 : 0, std::memory_order_relaxed);
    return simd_enabled();
}

void gemm_nt(const float* A, size_t lda, const float* W, size_t ldw, float* C, size_t ldc, size_t m, size_t k,
                    size_t n) {
    if (m == 0 || n == 0) return;
#ifdef LANGSVR_DENSE_X86
    if (simd_enabled()) return nt_avx2(A, lda, W, ldw, C, ldc, m, k, n);
#endif
    nt_portable(A, lda, W, ldw, C, ldc, m, k, n);
}

void gemm_nt(const double* A, size_t lda, const double* W, size_t ldw, double* C, size_t ldc, size_t m,
                     size_t k, size_t n) {
    nt_portable(A, lda, W, ldw, C, ldc, m, k, n);
}

void gemm_nn(const float* A, size_t lda, const float* B, size_t ldb, float* C, size_t ldc, size_t m, size_t k,
                    size_t n) {
    if (m == 0 || n == 0) return;
#ifdef LANGSVR_DENSE_X86
    if (simd_enabled()) return nn_avx2(A, lda, B, ldb, C, ldc, m, k, n);
#endif
    nn_portable(A, lda, B, ldb, C, ldc, m, k, n);
}

void gemm_nn(const double* A, size_t lda, const double* B, size_t ldb, double* C, size_t ldc, size_t m,
                     size_t k, size_t n) {
    nn_portable(A, lda, B, ldb, C, ldc, m, k, n);
}

}  // namespace langsvr::dense
