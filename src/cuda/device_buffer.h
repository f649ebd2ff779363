// SPDX-License-Identifier: Apache-2.0
// A grow-only device array: resize() keeps the allocation when it is large enough, so per-frame
// buffers are allocated once and reused. Internal to src/cuda.
#pragma once

#include <cuda_runtime_api.h>

#include <cstddef>
#include <utility>

#include "cuda_check.h"

namespace langsvr::raster::gpu_detail {

template <class T>
class DeviceBuffer {
public:
    DeviceBuffer() = default;
    ~DeviceBuffer() { release(); }
    DeviceBuffer(const DeviceBuffer&) = delete;
    DeviceBuffer& operator=(const DeviceBuffer&) = delete;
    DeviceBuffer(DeviceBuffer&& o) noexcept { swap(o); }
    DeviceBuffer& operator=(DeviceBuffer&& o) noexcept {
        if (this != &o) {
            release();
            swap(o);
        }
        return *this;
    }

    /// Sets the element count; reallocates (contents lost) only when the capacity is too small.
    /// Before freeing a buffer that queued work may still read, the device is synchronized
    /// (reallocation is rare: buffers only grow).
    void resize(size_t count) {
        if (count > m_capacity) {
            if (m_data) LANGSVR_CUDA_CHECK(cudaDeviceSynchronize());
            release();
            void* p = nullptr;
            LANGSVR_CUDA_CHECK(cudaMalloc(&p, count * sizeof(T)));
            m_data = static_cast<T*>(p);
            m_capacity = count;
        }
        m_size = count;
    }
    void release() {
        if (m_data) (void)cudaFree(m_data);  // never throws from destructors
        m_data = nullptr;
        m_size = m_capacity = 0;
    }
    void zero(cudaStream_t s) {
        if (m_size) LANGSVR_CUDA_CHECK(cudaMemsetAsync(m_data, 0, m_size * sizeof(T), s));
    }
    /// resize(count) and copy from host memory.
    void upload(const T* host, size_t count, cudaStream_t s) {
        resize(count);
        if (count) LANGSVR_CUDA_CHECK(cudaMemcpyAsync(m_data, host, count * sizeof(T), cudaMemcpyHostToDevice, s));
    }
    /// Copies the first `count` elements to host memory (the caller synchronizes the stream).
    void download(T* host, size_t count, cudaStream_t s) const {
        if (count) LANGSVR_CUDA_CHECK(cudaMemcpyAsync(host, m_data, count * sizeof(T), cudaMemcpyDeviceToHost, s));
    }

    T* data() { return m_data; }
    const T* data() const { return m_data; }
    size_t size() const { return m_size; }
    bool empty() const { return m_size == 0; }

private:
    void swap(DeviceBuffer& o) noexcept {
        std::swap(m_data, o.m_data);
        std::swap(m_size, o.m_size);
        std::swap(m_capacity, o.m_capacity);
    }
    T* m_data = nullptr;
    size_t m_size = 0, m_capacity = 0;
};

}  // namespace langsvr::raster::gpu_detail
