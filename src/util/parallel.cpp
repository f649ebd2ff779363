// SPDX-License-Identifier: Apache-2.0
#include "langsvr/util/parallel.h"

#include <cstdlib>
#include <mutex>

namespace langsvr {

namespace {

// The count is fixed the first time it is read: callers size per-thread buffers with it, so it
// must not change while any work is in flight.
std::mutex g_mutex;
int g_requested = 0;
std::atomic<int> g_count{0};

int default_count() {
    if (g_requested > 0) return g_requested;
    if (const char* env = std::getenv("LANGSVR_NUM_THREADS")) {
        const int n = std::atoi(env);
        if (n > 0) return n;
    }
    const unsigned hw = std::thread::hardware_concurrency();
    return hw > 0 ? int(hw) : 1;
}

}  // namespace

int num_threads() {
    int n = g_count.load(std::memory_order_acquire);
    if (n > 0) return n;
    std::lock_guard<std::mutex> lock(g_mutex);
    if (g_count.load() == 0) g_count.store(default_count(), std::memory_order_release);
    return g_count.load();
}

bool set_num_threads(int count) {
    if (count < 1) return false;
    std::lock_guard<std::mutex> lock(g_mutex);
    const int fixed = g_count.load();
    if (fixed > 0) return fixed == count;
    g_requested = count;
    return true;
}

}  // namespace langsvr
