// SPDX-License-Identifier: Apache-2.0
// GPU time per named stage of a stream's work, from CUDA events, for benchmarks
// (CudaRasterizer::set_profiling). begin() starts a sequence; each mark(name) ends the stage
// `name` there, so a stage's time is the GPU time between the event before it and its own. The
// host's gaps between sequences are never counted; within a sequence a stage includes any host
// work the stream waited for (mark a read-back as a stage of its own). Events are folded into the
// totals when 128 are pending or totals() is called: one wait per 128 events, none per pass.
// Disabled (the default), every call returns at once. Internal to src/cuda.
#pragma once

#include <cuda_runtime_api.h>

#include <string>
#include <utility>
#include <vector>

#include "cuda_check.h"
#include "langsvr/render/rasterizer_cuda.h"

namespace langsvr::raster::gpu_detail {

class StageTimer {
public:
    StageTimer() = default;
    ~StageTimer() {
        for (cudaEvent_t e : m_pool) (void)cudaEventDestroy(e);
    }
    StageTimer(const StageTimer&) = delete;
    StageTimer& operator=(const StageTimer&) = delete;

    void enable(bool on) { m_on = on; }
    bool enabled() const { return m_on; }

    /// Starts a sequence: the time before this point belongs to no stage.
    void begin(cudaStream_t s) {
        if (m_on) record(nullptr, s);
    }
    /// Ends stage `name` (a string literal or other static string) here.
    void mark(const char* name, cudaStream_t s) {
        if (m_on) record(name, s);
    }
    /// Totals per stage in first-seen order (waits for the pending events).
    std::vector<CudaStageTime> totals() {
        fold();
        return m_totals;
    }
    void reset() {
        fold();
        m_totals.clear();
    }

private:
    struct Pending {
        cudaEvent_t event;
        const char* name;  ///< null: a sequence start
    };

    void record(const char* name, cudaStream_t s) {
        if (m_pending.size() >= kMaxPending) fold();
        if (m_used == m_pool.size()) {
            cudaEvent_t e = nullptr;
            LANGSVR_CUDA_CHECK(cudaEventCreate(&e));
            m_pool.push_back(e);
        }
        cudaEvent_t e = m_pool[m_used++];
        LANGSVR_CUDA_CHECK(cudaEventRecord(e, s));
        // The very first event has nothing before it: it starts a sequence. (After a fold the
        // last event stays pending, so a mark without begin() measures from it.)
        if (name && m_pending.empty()) name = nullptr;
        m_pending.push_back({e, name});
    }

    void fold() {
        if (m_pending.empty()) return;
        LANGSVR_CUDA_CHECK(cudaEventSynchronize(m_pending.back().event));
        for (size_t i = 1; i < m_pending.size(); ++i) {
            if (!m_pending[i].name) continue;
            float ms = 0;
            LANGSVR_CUDA_CHECK(cudaEventElapsedTime(&ms, m_pending[i - 1].event, m_pending[i].event));
            add_stage_time(m_totals, m_pending[i].name, ms);
        }
        // The last event stays, at the pool's front, as the start of what follows it in the
        // same sequence (pending[i] always uses m_pool[i]).
        std::swap(m_pool[0], m_pool[m_used - 1]);
        m_used = 1;
        m_pending.assign(1, {m_pool[0], nullptr});
    }

    static constexpr size_t kMaxPending = 128;
    bool m_on = false;
    std::vector<cudaEvent_t> m_pool;
    size_t m_used = 0;
    std::vector<Pending> m_pending;
    std::vector<CudaStageTime> m_totals;
};

}  // namespace langsvr::raster::gpu_detail
