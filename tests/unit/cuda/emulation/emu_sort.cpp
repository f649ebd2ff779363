// SPDX-License-Identifier: Apache-2.0
// Host stand-ins for raster_sort.cu (CUB) in the emulated build: the same functions, on host
// memory. The sort is stable like CUB's radix sort and, like it often does, leaves the result in
// the alternate buffers.
#include <algorithm>
#include <numeric>
#include <vector>

#include "raster_kernels.h"

namespace langsvr::raster::gpu_detail {

size_t inclusive_sum_temp_bytes(int) { return 16; }
void inclusive_sum(void*, size_t, const uint64_t* in, uint64_t* out, int n, cudaStream_t) {
    if (n > 0) std::inclusive_scan(in, in + n, out);
}
size_t sort_pairs_temp_bytes(int, int) { return 16; }
int sort_pairs(void*, size_t, uint64_t* keys0, uint64_t* keys1, uint32_t* values0, uint32_t* values1, int n, int end_bit,
               cudaStream_t) {
    if (n <= 0) return 0;
    const uint64_t mask = end_bit >= 64 ? ~uint64_t(0) : (uint64_t(1) << end_bit) - 1;
    std::vector<int> order(static_cast<size_t>(n));
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return (keys0[a] & mask) < (keys0[b] & mask); });
    for (int i = 0; i < n; ++i) {
        keys1[i] = keys0[order[size_t(i)]];
        values1[i] = values0[order[size_t(i)]];
    }
    return 1;
}

}  // namespace langsvr::raster::gpu_detail
