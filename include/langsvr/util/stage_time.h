// SPDX-License-Identifier: Apache-2.0
/// @file stage_time.h
/// @brief Time per named stage of a computation, for benchmarks (Trainer::stage_times,
/// CudaRasterizer::stage_times).
#pragma once

#include <chrono>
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

/// Times the consecutive parts of one computation: each lap(name) adds the wall time since the
/// previous lap (or construction) to stage `name` in `*totals`. With null totals it does nothing.
class StageLaps {
public:
    explicit StageLaps(std::vector<StageTime>* totals) : m_totals(totals) {}
    void lap(const std::string& name) {
        if (!m_totals) return;
        const auto now = std::chrono::steady_clock::now();
        add_stage_time(*m_totals, name, std::chrono::duration<double, std::milli>(now - m_last).count());
        m_last = now;
    }

private:
    std::vector<StageTime>* m_totals;
    std::chrono::steady_clock::time_point m_last = std::chrono::steady_clock::now();
};

}  // namespace langsvr
