// SPDX-License-Identifier: Apache-2.0
// The CPU emulation behind include/cuda_runtime_api.h: host memory as device memory, and kernel
// blocks run as 'blockDim' cooperative fibers (ucontext) with exact barrier semantics:
//   __syncthreads[_count]  resolves when every thread of the block that has not exited waits there;
//   __ballot_sync/__syncwarp resolves when all 32 lanes of the warp wait there (an exited lane or a
//                          lane waiting at another barrier is reported as divergence).
// Deadlock (no barrier can resolve) aborts with the state of every thread.
#include <chrono>
#include <ucontext.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <vector>

#include "cuda_runtime_api.h"

namespace emu {
emu_dim3 thread_idx, block_idx, block_dim, grid_dim;

namespace {
enum class State { runnable, wait_block, wait_warp, done };
struct Fiber {
    ucontext_t ctx;
    std::vector<char> stack;
    State state = State::done;
    unsigned pred = 0, result = 0;
};
std::vector<Fiber> fibers;
ucontext_t scheduler;
int current = -1;
const std::function<void()>* kernel_fn = nullptr;
std::vector<unsigned char> dyn_smem;
constexpr size_t kStack = 256 * 1024;

void trampoline() {
    (*kernel_fn)();
    fibers[size_t(current)].state = State::done;
    swapcontext(&fibers[size_t(current)].ctx, &scheduler);
}

unsigned wait(State s, unsigned pred) {
    Fiber& f = fibers[size_t(current)];
    f.state = s;
    f.pred = pred;
    swapcontext(&f.ctx, &scheduler);
    return f.result;
}

[[noreturn]] void divergence(const char* what) {
    std::fprintf(stderr, "emulated CUDA: %s in block %u; thread states:", what, block_idx.x);
    for (size_t i = 0; i < fibers.size(); ++i) std::fprintf(stderr, " %zu:%d", i, int(fibers[i].state));
    std::fprintf(stderr, "\n");
    std::abort();
}
}  // namespace

int syncthreads_count(int pred) { return int(wait(State::wait_block, unsigned(pred))); }
unsigned warp_vote(unsigned pred) { return wait(State::wait_warp, pred); }
void* dynamic_shared() { return dyn_smem.data(); }

void launch(unsigned grid, unsigned block, size_t dynamic_smem, const std::function<void()>& fn) {
    if (block == 0 || grid == 0) {
        std::fprintf(stderr, "emulated CUDA: launch with an empty grid or block\n");
        std::abort();
    }
    fibers.resize(block);
    for (auto& f : fibers)
        if (f.stack.size() != kStack) f.stack.assign(kStack, 0);
    grid_dim = {grid, 1, 1};
    block_dim = {block, 1, 1};
    kernel_fn = &fn;
    for (unsigned b = 0; b < grid; ++b) {
        block_idx = {b, 0, 0};
        dyn_smem.assign(dynamic_smem, 0xff);  // NaN-like garbage: uninitialized shared memory shows
        for (unsigned t = 0; t < block; ++t) {
            Fiber& f = fibers[t];
            getcontext(&f.ctx);
            f.ctx.uc_stack.ss_sp = f.stack.data();
            f.ctx.uc_stack.ss_size = f.stack.size();
            f.ctx.uc_link = nullptr;
            makecontext(&f.ctx, trampoline, 0);
            f.state = State::runnable;
        }
        for (;;) {
            for (unsigned t = 0; t < block; ++t)
                if (fibers[t].state == State::runnable) {
                    current = int(t);
                    thread_idx = {t, 0, 0};
                    swapcontext(&scheduler, &fibers[t].ctx);
                }
            size_t alive = 0, at_block = 0;
            for (auto& f : fibers) {
                alive += f.state != State::done;
                at_block += f.state == State::wait_block;
            }
            if (alive == 0) break;
            bool resolved = false;
            for (unsigned w = 0; w * 32 < block; ++w) {
                const unsigned lo = w * 32, hi = lo + 32 < block ? lo + 32 : block;
                unsigned waiting = 0, mask = 0;
                for (unsigned t = lo; t < hi; ++t)
                    if (fibers[t].state == State::wait_warp) {
                        ++waiting;
                        mask |= (fibers[t].pred ? 1u : 0u) << (t - lo);
                    }
                if (waiting == 0) continue;
                if (waiting != hi - lo) divergence("warp vote/__syncwarp not reached by every lane of the warp");
                for (unsigned t = lo; t < hi; ++t) {
                    fibers[t].result = mask;
                    fibers[t].state = State::runnable;
                }
                resolved = true;
            }
            if (resolved) continue;
            if (at_block == alive) {
                unsigned count = 0;
                for (auto& f : fibers)
                    if (f.state == State::wait_block) count += f.pred;
                for (auto& f : fibers)
                    if (f.state == State::wait_block) {
                        f.result = count;
                        f.state = State::runnable;
                    }
                continue;
            }
            divergence("deadlock (barrier divergence)");
        }
    }
    kernel_fn = nullptr;
}
}  // namespace emu

// ---- runtime API ------------------------------------------------------------------------------------
const char* cudaGetErrorName(cudaError_t e) { return e == cudaSuccess ? "cudaSuccess" : "cudaErrorEmulated"; }
const char* cudaGetErrorString(cudaError_t e) { return e == cudaSuccess ? "no error" : "emulated error"; }
cudaError_t cudaGetLastError() { return cudaSuccess; }
cudaError_t cudaGetDeviceCount(int* n) {
    *n = 1;
    return cudaSuccess;
}
cudaError_t cudaSetDevice(int d) { return d == 0 ? cudaSuccess : cudaErrorInvalidDevice; }
cudaError_t cudaGetDevice(int* d) {
    *d = 0;
    return cudaSuccess;
}
cudaError_t cudaFree(void* p) {
    std::free(p);
    return cudaSuccess;
}
cudaError_t cudaMalloc(void** p, size_t bytes) {
    *p = std::malloc(bytes ? bytes : 1);
    if (*p) std::memset(*p, 0xa5, bytes);  // garbage, like fresh device memory
    return *p ? cudaSuccess : cudaErrorMemoryAllocation;
}
cudaError_t cudaMemcpyAsync(void* dst, const void* src, size_t bytes, cudaMemcpyKind, cudaStream_t) {
    std::memcpy(dst, src, bytes);
    return cudaSuccess;
}
cudaError_t cudaMemsetAsync(void* dst, int value, size_t bytes, cudaStream_t) {
    std::memset(dst, value, bytes);
    return cudaSuccess;
}
cudaError_t cudaStreamCreateWithFlags(cudaStream_t* s, unsigned) {
    static int dummy;
    *s = reinterpret_cast<cudaStream_t>(&dummy);
    return cudaSuccess;
}
cudaError_t cudaStreamDestroy(cudaStream_t) { return cudaSuccess; }
cudaError_t cudaStreamSynchronize(cudaStream_t) { return cudaSuccess; }
cudaError_t cudaDeviceSynchronize() { return cudaSuccess; }

struct emu_event {
    std::chrono::steady_clock::time_point at;
};
cudaError_t cudaEventCreate(cudaEvent_t* e) {
    *e = new emu_event{};
    return cudaSuccess;
}
cudaError_t cudaEventDestroy(cudaEvent_t e) {
    delete e;
    return cudaSuccess;
}
cudaError_t cudaEventRecord(cudaEvent_t e, cudaStream_t) {
    e->at = std::chrono::steady_clock::now();
    return cudaSuccess;
}
cudaError_t cudaEventSynchronize(cudaEvent_t) { return cudaSuccess; }
cudaError_t cudaEventElapsedTime(float* ms, cudaEvent_t start, cudaEvent_t end) {
    *ms = std::chrono::duration<float, std::milli>(end->at - start->at).count();
    return cudaSuccess;
}
cudaError_t cudaMemGetInfo(size_t* free_bytes, size_t* total_bytes) {
    *total_bytes = size_t(1) << 30;  // cudaGetDeviceProperties' totalGlobalMem
    *free_bytes = *total_bytes;
    return cudaSuccess;
}
cudaError_t cudaGetDeviceProperties(cudaDeviceProp* p, int) {
    std::memset(p, 0, sizeof *p);
    std::strcpy(p->name, "emulated CUDA device (CPU fibers)");
    p->major = 9;
    p->minor = 0;
    p->totalGlobalMem = size_t(1) << 30;
    p->multiProcessorCount = 1;
    return cudaSuccess;
}
cudaError_t cudaDriverGetVersion(int* v) {
    *v = 13000;
    return cudaSuccess;
}
cudaError_t cudaRuntimeGetVersion(int* v) {
    *v = 13000;
    return cudaSuccess;
}
cudaError_t cudaDeviceGetAttribute(int* v, cudaDeviceAttr, int) {
    *v = 232448;  // H100: 227 KiB per block with opt-in
    return cudaSuccess;
}
cudaError_t cudaFuncGetAttributes(cudaFuncAttributes* a, const void*) {
    a->sharedSizeBytes = 40016;  // the backward kernel's static shared memory (ptxas -v)
    return cudaSuccess;
}
cudaError_t cudaFuncSetAttribute(const void*, cudaFuncAttribute, int) { return cudaSuccess; }
