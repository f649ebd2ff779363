// SPDX-License-Identifier: Apache-2.0
// CUB from the CUDA toolkit: the inclusive scans (duplicates per voxel, hits per pixel) and the
// radix sort of the (tile | ordered path) keys. Kept apart from the kernels so the two heavy
// translation units compile in parallel; one instantiation each (uint64 scan, uint64/uint32 sort).
#include <cub/device/device_radix_sort.cuh>
#include <cub/device/device_scan.cuh>

#include "cuda_check.h"
#include "raster_kernels.h"

namespace langsvr::raster::gpu_detail {

size_t inclusive_sum_temp_bytes(int n) {
    size_t bytes = 0;
    LANGSVR_CUDA_CHECK(cub::DeviceScan::InclusiveSum(nullptr, bytes, static_cast<const uint64_t*>(nullptr),
                                                     static_cast<uint64_t*>(nullptr), n));
    return bytes;
}

void inclusive_sum(void* temp, size_t temp_bytes, const uint64_t* in, uint64_t* out, int n, cudaStream_t stream) {
    if (n <= 0) return;
    LANGSVR_CUDA_CHECK(cub::DeviceScan::InclusiveSum(temp, temp_bytes, in, out, n, stream));
}

size_t sort_pairs_temp_bytes(int n, int end_bit) {
    size_t bytes = 0;
    cub::DoubleBuffer<uint64_t> keys(nullptr, nullptr);
    cub::DoubleBuffer<uint32_t> values(nullptr, nullptr);
    LANGSVR_CUDA_CHECK(cub::DeviceRadixSort::SortPairs(nullptr, bytes, keys, values, n, 0, end_bit));
    return bytes;
}

int sort_pairs(void* temp, size_t temp_bytes, uint64_t* keys0, uint64_t* keys1, uint32_t* values0, uint32_t* values1,
               int n, int end_bit, cudaStream_t stream) {
    if (n <= 0) return 0;
    cub::DoubleBuffer<uint64_t> keys(keys0, keys1);
    cub::DoubleBuffer<uint32_t> values(values0, values1);
    LANGSVR_CUDA_CHECK(cub::DeviceRadixSort::SortPairs(temp, temp_bytes, keys, values, n, 0, end_bit, stream));
    if ((keys.Current() == keys0) != (values.Current() == values0))
        throw Error(Status::internal, "CUDA backend: radix sort left keys and values in different buffers");
    return keys.Current() == keys0 ? 0 : 1;
}

}  // namespace langsvr::raster::gpu_detail
