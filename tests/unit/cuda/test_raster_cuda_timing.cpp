// SPDX-License-Identifier: Apache-2.0
// GPU forward and backward time on a random ~200k-voxel scene at 800x800 (a dense level-6 block,
// 1% subdivided, ~29% removed, densities forming an opaque spherical shell like a trained
// surface). Prints the median of 10 runs of each pass; no CPU reference (that is the parity
// tests' job). Run alone with: test_cuda -tc="*timing*"
#include <algorithm>
#include <chrono>
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "cuda_test_util.h"
#include "langsvr/grid/voxel_scene.h"

using namespace langsvr;
using namespace langsvr::raster;
using namespace langsvr::test::cuda;

namespace {

struct TimingScene {
    Grid grid;
    FloatParams params;
};

TimingScene make_timing_scene(int k) {
    std::mt19937_64 rng(2024);
    VoxelScene scene;
    scene.grid = Grid::dense({0, 0, 0}, 1.0, 6);
    reset_fields(scene, 0);
    std::bernoulli_distribution split(0.01);
    std::vector<uint8_t> mask(scene.num_voxels());
    for (auto& m : mask) m = split(rng);
    subdivide_voxels(scene, mask);
    std::bernoulli_distribution keep(200000.0 / double(scene.num_voxels()));
    std::vector<uint8_t> kept(scene.num_voxels());
    for (auto& m : kept) m = keep(rng);
    prune_voxels(scene, kept);
    TimingScene t;
    t.grid = scene.grid;
    const size_t N = t.grid.num_voxels(), M = t.grid.num_points();
    std::uniform_real_distribution<float> noise(-0.5f, 0.5f), small(-0.1f, 0.1f), unit(-1.f, 1.f);
    t.params.density.resize(M);
    for (size_t p = 0; p < M; ++p) {
        const Vec3d x = t.grid.point_position(p);
        const double r = std::sqrt(x.x * x.x + x.y * x.y + x.z * x.z);
        t.params.density[p] = (std::abs(r - 0.3) < 0.03 ? 4.f : -6.f) + noise(rng);
    }
    t.params.sh.resize(N * 48);
    for (auto& s : t.params.sh) s = small(rng);
    t.params.feature_dim = k;
    t.params.feature.resize(N * size_t(k));
    for (auto& f : t.params.feature) f = unit(rng);
    t.params.confidence.resize(N);
    for (auto& c : t.params.confidence) c = unit(rng);
    return t;
}

double median(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v.empty() ? 0.0 : v[v.size() / 2];
}

}  // namespace

TEST_CASE("cuda: timing of forward and backward, ~200k voxels at 800x800") {
    if (!gpu_or_skip()) return;
    MESSAGE(cuda_device_description(0));
    for (int k : {0, 32}) {
        const TimingScene ts = make_timing_scene(k);
        CudaRasterizer gpu;
        gpu.upload(ts.grid, ts.params.view());
        const Camera cam = Camera::look_at({0.9, -1.2, 0.7}, {0, 0, 0}, {0, 0, 1}, 800, 800, 0.9);
        RenderSettings s;  // training defaults: density_scale 100, K = 1, SH degree 3, early stop 1e-4
        const uint32_t ch = k > 0 ? kAllChannels : uint32_t(channel_rgb | channel_depth | channel_normal);
        using clock = std::chrono::steady_clock;
        std::vector<double> fwd_ms, bwd_ms;
        for (int it = 0; it < 12; ++it) {
            const auto t0 = clock::now();
            gpu.render_forward(cam, s, ch);
            gpu.synchronize();
            const auto t1 = clock::now();
            // dL/d(output) = the outputs themselves (an L2 pull towards zero), already on the device.
            const CudaOutputView out = gpu.device_outputs();
            OutputGradients<float> dl;
            dl.rgb = out.rgb;
            dl.depth = out.depth;
            dl.normal = out.normal;
            dl.feature = out.feature;
            dl.confidence = out.confidence;
            dl.transmittance = out.transmittance;
            gpu.render_backward_device(s, dl);
            gpu.synchronize();
            const auto t2 = clock::now();
            if (it >= 2) {  // two warm-up iterations (allocation, first launches)
                fwd_ms.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
                bwd_ms.push_back(std::chrono::duration<double, std::milli>(t2 - t1).count());
            }
        }
        const CudaFrameStats st = gpu.stats();
        RenderResult<float> r;
        gpu.download(r);
        size_t covered = 0;
        for (float t : r.transmittance) covered += t < 0.5f;
        MESSAGE("timing: " << ts.grid.num_voxels() << " voxels, 800x800, channels " << ch << ", k=" << k << ": forward "
                           << median(fwd_ms) << " ms, backward " << median(bwd_ms) << " ms (median of 10); entries "
                           << st.entries << ", hits " << st.hits << ", pixels with alpha > 0.5: " << covered);
        CHECK(st.entries > 0);
        CHECK(st.hits > 0);
        CHECK(covered > 10000);  // the shell is in view
    }
}
