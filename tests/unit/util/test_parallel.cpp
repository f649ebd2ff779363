// SPDX-License-Identifier: Apache-2.0
// parallel_for: every item runs once, and an exception on a worker thread reaches the caller.
#include <doctest/doctest.h>

#include <atomic>
#include <stdexcept>
#include <vector>

#include "langsvr/util/parallel.h"

using namespace langsvr;

TEST_CASE("parallel_for: every item once, thread indices below num_threads()") {
    std::vector<std::atomic<int>> hits(1000);
    std::atomic<bool> bad_thread{false};
    parallel_for(hits.size(), [&](size_t i, int t) {
        hits[i]++;
        if (t < 0 || t >= num_threads()) bad_thread = true;
    }, 7);
    for (auto& h : hits) CHECK(h.load() == 1);
    CHECK_FALSE(bad_thread.load());
}

TEST_CASE("parallel_for: an exception thrown on any thread is rethrown to the caller") {
    for (size_t bad : {size_t(0), size_t(500), size_t(999)}) {
        std::atomic<int> after{0};
        CHECK_THROWS_WITH_AS(parallel_for(1000, [&](size_t i, int) {
                                 if (i == bad) throw std::runtime_error("item failed");
                                 after++;
                             }),
                             "item failed", std::runtime_error);
        CHECK(after.load() < 1000);
    }
}

TEST_CASE("set_num_threads: the count is fixed once read") {
    const int n = num_threads();
    CHECK(n >= 1);
    CHECK(set_num_threads(n));        // the same count is accepted
    CHECK_FALSE(set_num_threads(n + 1));
    CHECK_FALSE(set_num_threads(0));
    CHECK(num_threads() == n);
}
