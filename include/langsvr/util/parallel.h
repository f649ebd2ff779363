// SPDX-License-Identifier: Apache-2.0
/// @file parallel.h
/// @brief The CPU backend's only threading primitive: a blocking parallel-for.
#pragma once

#include <algorithm>
#include <atomic>
#include <cstddef>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace langsvr {

/// Number of worker threads the CPU backend uses: set_num_threads, else LANGSVR_NUM_THREADS,
/// else the hardware count. Fixed for the process once first read.
int num_threads();

/// Requests a thread count before any work has run. Returns false (and changes nothing) if the
/// count is already fixed at another value, or count < 1.
bool set_num_threads(int count);

/// Calls fn(i, thread_index) for i in [0, n). Items are handed out dynamically in chunks, so the
/// call order is not deterministic: use it only where each i writes its own outputs. An exception
/// thrown by fn on any thread stops the remaining items and is rethrown on the calling thread
/// (the first one, if several threads throw), so it reaches the caller instead of terminating.
template <class Fn>
void parallel_for(size_t n, Fn&& fn, size_t chunk = 1) {
    const int threads = int(std::min<size_t>(size_t(num_threads()), (n + chunk - 1) / std::max<size_t>(chunk, 1)));
    if (threads <= 1) {
        for (size_t i = 0; i < n; ++i) fn(i, 0);
        return;
    }
    std::atomic<size_t> next{0};
    std::atomic<bool> failed{false};
    std::exception_ptr first_error;
    std::mutex error_mutex;
    auto worker = [&](int t) {
        try {
            for (;;) {
                const size_t begin = next.fetch_add(chunk);
                if (begin >= n || failed.load(std::memory_order_relaxed)) break;
                const size_t end = std::min(n, begin + chunk);
                for (size_t i = begin; i < end; ++i) fn(i, t);
            }
        } catch (...) {
            std::lock_guard<std::mutex> lock(error_mutex);
            if (!first_error) first_error = std::current_exception();
            failed = true;
        }
    };
    std::vector<std::thread> pool;
    for (int t = 1; t < threads; ++t) pool.emplace_back(worker, t);
    worker(0);
    for (auto& th : pool) th.join();
    if (first_error) std::rethrow_exception(first_error);
}

/// Calls fn(i, thread_index) with a fixed assignment i -> thread (i % threads), so per-thread
/// accumulators give results that do not depend on timing. Returns the thread count used.
template <class Fn>
int parallel_for_static(size_t n, int threads, Fn&& fn) {
    threads = std::max(1, threads);
    if (threads == 1) {
        for (size_t i = 0; i < n; ++i) fn(i, 0);
        return 1;
    }
    auto worker = [&](int t) {
        for (size_t i = size_t(t); i < n; i += size_t(threads)) fn(i, t);
    };
    std::vector<std::thread> pool;
    for (int t = 1; t < threads; ++t) pool.emplace_back(worker, t);
    worker(0);
    for (auto& th : pool) th.join();
    return threads;
}

}  // namespace langsvr
