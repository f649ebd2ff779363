// SPDX-License-Identifier: Apache-2.0
/// @file stage_time.h
/// @brief Time per named stage of a computation, for benchmarks (Trainer::stage_times,
/// CudaRasterizer::stage_times).
#pragma once

#include <cstddef>
#include <string>
#include <vector>

namespace langsvr {

/// Time spent in one stage, summed over its calls.
struct StageTime {
    std::string stage;  ///< e.g. "host: structure change", "gpu: forward: tile walk"
    double milliseconds = 0;
    size_t calls = 0;
};

/// Adds one call of `milliseconds` to stage `name` in `totals` (appended if new: first-seen order).
inline void add_stage_time(std::vector<StageTime>& totals, const std::string& name, double milliseconds) {
    for (StageTime& t : totals)
        if (t.stage == name) {
            t.milliseconds += milliseconds;
            t.calls += 1;
            return;
        }
    totals.push_back({name, milliseconds, 1});
}

}  // namespace langsvr
