// SPDX-License-Identifier: Apache-2.0
// radix_sort_pairs against std::stable_sort on fresh random keys of several widths, with
// duplicates (stability), and the degenerate sizes.
#include <doctest/doctest.h>

#include <algorithm>
#include <cstdint>
#include <numeric>
#include <random>
#include <utility>
#include <vector>

#include "langsvr/util/radix_sort.h"

using namespace langsvr;

namespace {

/// The reference: indices stably sorted by key.
void check_against_stable_sort(const std::vector<uint64_t>& keys) {
    std::vector<uint32_t> expected(keys.size());
    std::iota(expected.begin(), expected.end(), 0u);
    std::stable_sort(expected.begin(), expected.end(), [&](uint32_t a, uint32_t b) { return keys[a] < keys[b]; });
    std::vector<uint64_t> sorted = keys;
    std::vector<uint32_t> values(keys.size());
    std::iota(values.begin(), values.end(), 0u);
    radix_sort_pairs(sorted, values);
    REQUIRE(values.size() == expected.size());
    CHECK(values == expected);  // the same permutation: sorted and stable
    for (size_t i = 0; i < sorted.size(); ++i) CHECK(sorted[i] == keys[values[i]]);
}

}  // namespace

TEST_CASE("radix_sort_pairs sorts like std::stable_sort for keys of 1 to 64 bits") {
    std::random_device rd;
    const uint32_t seed = rd();
    INFO("seed " << seed);
    std::mt19937_64 rng(seed);
    for (int bits : {1, 7, 11, 12, 22, 33, 51, 63, 64}) {
        CAPTURE(bits);
        const uint64_t mask = bits == 64 ? ~uint64_t(0) : (uint64_t(1) << bits) - 1;
        for (size_t n : {size_t(2), size_t(3), size_t(1000), size_t(50000)}) {
            CAPTURE(n);
            std::vector<uint64_t> keys(n);
            for (uint64_t& k : keys) k = rng() & mask;
            // Repeat some keys so that stability matters.
            for (size_t i = 1; i < n; i += 3) keys[i] = keys[rng() % i];
            check_against_stable_sort(keys);
        }
    }
}

TEST_CASE("radix_sort_pairs: empty, single, all-equal and already sorted inputs") {
    std::vector<uint64_t> none;
    std::vector<int> no_values;
    radix_sort_pairs(none, no_values);
    CHECK(none.empty());
    check_against_stable_sort({42});
    check_against_stable_sort(std::vector<uint64_t>(100, 7));
    check_against_stable_sort(std::vector<uint64_t>(100, 0));
    std::vector<uint64_t> ascending(1000);
    std::iota(ascending.begin(), ascending.end(), uint64_t(1) << 40);
    check_against_stable_sort(ascending);
    std::vector<uint64_t> descending(ascending.rbegin(), ascending.rend());
    check_against_stable_sort(descending);
}

TEST_CASE("radix_sort_pairs carries move-only values and rejects mismatched lengths") {
    std::vector<uint64_t> keys = {3, 1, 2};
    std::vector<std::vector<int>> values = {{3}, {1}, {2}};
    radix_sort_pairs(keys, values);
    CHECK(keys == std::vector<uint64_t>{1, 2, 3});
    CHECK(values == std::vector<std::vector<int>>{{1}, {2}, {3}});
    std::vector<uint64_t> two = {1, 2};
    std::vector<int> one = {1};
    CHECK_THROWS_AS(radix_sort_pairs(two, one), Error);
}
