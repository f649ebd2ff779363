// SPDX-License-Identifier: Apache-2.0
// Host side of the CUDA rasterizer (include/langsvr/render/rasterizer_cuda.h): device buffers,
// validation, and the order of the launches of raster_kernels.cu / raster_sort.cu. Mirrors
// render_forward / render_backward of src/render/rasterizer_cpu.cpp.
#include "langsvr/render/rasterizer_cuda.h"

#include <cuda_runtime.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "cuda_check.h"
#include "device_buffer.h"
#include "stage_timer.h"
#include "raster_kernels.h"

#ifndef LANGSVR_CUDA_ARCHS
#define LANGSVR_CUDA_ARCHS "unknown"
#endif

namespace langsvr::raster {

using namespace gpu_detail;

namespace {

DevCamera to_device(const Camera& c) {
    DevCamera d;
    d.width = c.width;
    d.height = c.height;
    d.fx = c.fx;
    d.fy = c.fy;
    d.cx = c.cx;
    d.cy = c.cy;
    for (int i = 0; i < 9; ++i) d.rot[i] = c.rotation[size_t(i)];
    d.pos[0] = c.position.x;
    d.pos[1] = c.position.y;
    d.pos[2] = c.position.z;
    return d;
}

/// The forward pass's settings as the CPU converts them for T = float.
DevSettings to_device(const RenderSettings& s) {
    DevSettings d;
    d.sh_degree = s.sh_degree;
    d.samples = s.samples_per_voxel;
    d.density_scale = float(s.density_scale);
    d.min_alpha = float(s.min_alpha);
    d.max_alpha = float(s.max_alpha);
    d.early_stop = float(stop_transmittance(s));
    d.near_plane = s.near_plane;
    d.use_background = s.use_background ? 1 : 0;
    for (int c = 0; c < 3; ++c) d.background[c] = s.background[size_t(c)];
    return d;
}

/// Names the first forward-pass field in which two settings differ, or returns nullptr.
const char* forward_setting_difference(const RenderSettings& a, const RenderSettings& b) {
    if (a.sh_degree != b.sh_degree) return "sh_degree";
    if (a.samples_per_voxel != b.samples_per_voxel) return "samples_per_voxel";
    if (a.density_scale != b.density_scale) return "density_scale";
    if (a.near_plane != b.near_plane) return "near_plane";
    if (a.min_alpha != b.min_alpha) return "min_alpha";
    if (a.max_alpha != b.max_alpha) return "max_alpha";
    if (a.early_stop_transmittance != b.early_stop_transmittance) return "early_stop_transmittance";
    if (a.use_background != b.use_background) return "use_background";
    if (a.use_background && a.background != b.background) return "background";
    if (a.track_max_weight != b.track_max_weight) return "track_max_weight";
    return nullptr;
}

template <class T>
void download_vector(const DeviceBuffer<T>& buf, std::vector<T>& out, size_t count, cudaStream_t s) {
    out.resize(count);
    buf.download(out.data(), count, s);
}

}  // namespace

// ---- device queries -------------------------------------------------------------------------------

bool cuda_device_available(std::string* reason, int device) {
    auto fail = [&](const std::string& why) {
        if (reason) *reason = why;
        (void)cudaGetLastError();
        return false;
    };
    int count = 0;
    cudaError_t e = cudaGetDeviceCount(&count);
    if (e != cudaSuccess) return fail("cudaGetDeviceCount failed: " + cuda_error_text(e));
    if (count <= 0) return fail("no CUDA device is visible");
    if (device < 0 || device >= count)
        return fail("CUDA device " + std::to_string(device) + " does not exist (" + std::to_string(count) + " visible)");
    e = cudaSetDevice(device);
    if (e != cudaSuccess) return fail("cudaSetDevice(" + std::to_string(device) + ") failed: " + cuda_error_text(e));
    e = cudaFree(nullptr);  // creates the context
    if (e != cudaSuccess) return fail("creating a CUDA context failed: " + cuda_error_text(e));
    e = probe_kernel_image();
    if (e != cudaSuccess) {
        cudaDeviceProp prop{};
        (void)cudaGetDeviceProperties(&prop, device);
        return fail(std::string("no kernel image of langsvr (built for CUDA architectures ") + LANGSVR_CUDA_ARCHS +
                    ") runs on " + prop.name + " (compute capability " + std::to_string(prop.major) + "." +
                    std::to_string(prop.minor) + "): " + cuda_error_text(e) +
                    "; rebuild with -DCMAKE_CUDA_ARCHITECTURES=<this GPU>");
    }
    if (reason) *reason = cuda_device_description(device);
    return true;
}

std::string cuda_device_description(int device) {
    int count = 0;
    cudaError_t e = cudaGetDeviceCount(&count);
    if (e != cudaSuccess) {
        (void)cudaGetLastError();
        return "no usable CUDA driver/device: " + cuda_error_text(e);
    }
    if (device < 0 || device >= count) return "CUDA device " + std::to_string(device) + " does not exist";
    cudaDeviceProp prop{};
    e = cudaGetDeviceProperties(&prop, device);
    if (e != cudaSuccess) {
        (void)cudaGetLastError();
        return "cudaGetDeviceProperties failed: " + cuda_error_text(e);
    }
    int driver = 0, runtime = 0;
    (void)cudaDriverGetVersion(&driver);
    (void)cudaRuntimeGetVersion(&runtime);
    return std::string("CUDA device ") + std::to_string(device) + ": " + prop.name + ", compute capability " +
           std::to_string(prop.major) + "." + std::to_string(prop.minor) + ", " +
           std::to_string(prop.totalGlobalMem >> 20) + " MiB, " + std::to_string(prop.multiProcessorCount) +
           " SMs, driver " + std::to_string(driver) + ", runtime " + std::to_string(runtime) +
           ", built for architectures " + LANGSVR_CUDA_ARCHS;
}

double cuda_device_memory_in_use_mb(int device) {
    int previous = 0;
    if (cudaGetDevice(&previous) != cudaSuccess || cudaSetDevice(device) != cudaSuccess) {
        (void)cudaGetLastError();
        return -1;
    }
    size_t free_bytes = 0, total_bytes = 0;
    const cudaError_t e = cudaMemGetInfo(&free_bytes, &total_bytes);
    (void)cudaSetDevice(previous);
    if (e != cudaSuccess) {
        (void)cudaGetLastError();
        return -1;
    }
    return double(total_bytes - free_bytes) / (1024.0 * 1024.0);
}

// ---- the context ---------------------------------------------------------------------------------

struct CudaRasterizer::Impl {
    int device = 0;
    cudaStream_t stream = nullptr;
    StageTimer timer;  // set_profiling

    // scene
    bool has_scene = false;
    size_t N = 0, M = 0;
    int k = 0;
    double center[3] = {0, 0, 0};
    double extent = 1;
    DeviceBuffer<uint64_t> paths;
    DeviceBuffer<uint8_t> levels;
    DeviceBuffer<uint32_t> corners;
    DeviceBuffer<float4> geom;
    DeviceBuffer<float> density, sh, feature, confidence;
    DeviceBuffer<float> grad_density, grad_sh, grad_feature, grad_conf;
    DeviceBuffer<double> grad_priority;

    // the last forward pass
    bool has_frame = false;
    Camera camera;
    RenderSettings settings;
    uint32_t channels = 0;
    int W = 0, H = 0, tiles_x = 0, tiles_y = 0;
    size_t entries = 0;
    bool backward_ran = false;  // since the last forward pass: hit_count holds its hits
    int sorted = 0;  // which of keys/values[2] holds the sorted list
    DeviceBuffer<int4> rect;
    DeviceBuffer<uint8_t> octants, rgb_active;
    DeviceBuffer<uint64_t> dup_counts, dup_incl;
    DeviceBuffer<float> voxel_rgb;
    DeviceBuffer<uint64_t> keys[2];
    DeviceBuffer<uint32_t> values[2];
    DeviceBuffer<unsigned char> temp;
    DeviceBuffer<uint32_t> tile_offsets;
    DeviceBuffer<float> out_rgb, out_depth, out_median, out_normal, out_feature, out_conf, out_trans;
    DeviceBuffer<int> max_weight;
    // per pixel, for the backward pass
    DeviceBuffer<uint32_t> pixel_hits, pixel_last;
    DeviceBuffer<float> pixel_last_trans;
    DeviceBuffer<float2> pixel_dist;

    // backward
    DeviceBuffer<float> acc_corner, acc_rgb, acc_normal;
    DeviceBuffer<unsigned long long> hit_count;
    DeviceBuffer<float> dl_rgb, dl_depth, dl_normal, dl_feature, dl_conf, dl_trans, dl_target;
    DeviceBuffer<int> error_flag;

    Impl() = default;
    Impl(const Impl&) = delete;
    Impl& operator=(const Impl&) = delete;
    /// Waits for queued work before the buffers (members, destroyed after this) are freed.
    ~Impl() {
        if (!stream) return;
        (void)cudaSetDevice(device);
        (void)cudaStreamSynchronize(stream);
        (void)cudaStreamDestroy(stream);
    }

    void activate() const { LANGSVR_CUDA_CHECK(cudaSetDevice(device)); }
    void sync() const { LANGSVR_CUDA_CHECK(cudaStreamSynchronize(stream)); }
    int tiles() const { return tiles_x * tiles_y; }
    size_t npix() const { return size_t(W) * size_t(H); }

    DevScene scene_view() const {
        DevScene s;
        s.num_voxels = int(N);
        s.feature_dim = k;
        for (int i = 0; i < 3; ++i) s.center[i] = center[i];
        s.extent = extent;
        s.paths = paths.data();
        s.levels = levels.data();
        s.corners = corners.data();
        s.geom = geom.data();
        s.density = density.data();
        s.sh = sh.data();
        s.feature = k > 0 ? feature.data() : nullptr;
        s.confidence = confidence.data();
        return s;
    }
    DevFrame frame_view() const {
        DevFrame f;
        f.tiles_x = tiles_x;
        f.tiles_y = tiles_y;
        f.rect = rect.data();
        f.voxel_rgb = voxel_rgb.empty() ? nullptr : voxel_rgb.data();
        f.entries = values[sorted].data();
        f.tile_offsets = tile_offsets.data();
        return f;
    }
    /// temp grown to `bytes`.
    void* temp_storage(size_t bytes) {
        temp.resize(std::max<size_t>(bytes, 1));
        return temp.data();
    }
    template <class T>
    T read_back(const T* device_ptr) const {
        T v{};
        LANGSVR_CUDA_CHECK(cudaMemcpyAsync(&v, device_ptr, sizeof(T), cudaMemcpyDeviceToHost, stream));
        sync();
        return v;
    }
    void require_scene(const char* what) const {
        if (!has_scene) throw Error(Status::invalid_argument, std::string(what) + " (CUDA): no scene uploaded (call upload first)");
    }

    void upload_group(DeviceBuffer<float>& buf, const float* host, size_t count) {
        buf.resize(count);
        if (host)
            buf.upload(host, count, stream);
        else
            buf.zero(stream);
    }

    void forward(const Camera& cam, const RenderSettings& s, uint32_t ch);
    void backward(const RenderSettings& s, const OutputGradients<float>& dl, uint32_t groups);
};

CudaRasterizer::CudaRasterizer(int device) : m(std::make_unique<Impl>()) {
    std::string why;
    if (!cuda_device_available(&why, device))
        throw Error(Status::unsupported, "CudaRasterizer: no usable CUDA device: " + why);
    m->device = device;
    m->activate();
    LANGSVR_CUDA_CHECK(cudaStreamCreateWithFlags(&m->stream, cudaStreamNonBlocking));
    m->error_flag.resize(1);
}

CudaRasterizer::~CudaRasterizer() = default;

CudaRasterizer::CudaRasterizer(CudaRasterizer&&) noexcept = default;
CudaRasterizer& CudaRasterizer::operator=(CudaRasterizer&&) noexcept = default;

int CudaRasterizer::device() const { return m->device; }
void* CudaRasterizer::stream() const { return m->stream; }

void CudaRasterizer::set_profiling(bool on) {
    m->activate();
    m->timer.reset();
    m->timer.enable(on);
}
std::vector<CudaStageTime> CudaRasterizer::stage_times() const {
    m->activate();
    return m->timer.totals();
}
void CudaRasterizer::reset_stage_times() {
    m->activate();
    m->timer.reset();
}
void CudaRasterizer::begin_stages() {
    m->activate();
    m->timer.begin(m->stream);
}
void CudaRasterizer::mark_stage(const char* name) {
    m->activate();
    m->timer.mark(name, m->stream);
}

void CudaRasterizer::synchronize() const {
    m->activate();
    m->sync();
}

void CudaRasterizer::upload(const Grid& grid, const SceneParams<float>& p) {
    m->activate();
    const size_t N = grid.num_voxels(), M = grid.num_points();
    if (N > size_t(kVoxelMask))
        throw Error(Status::invalid_argument, "CudaRasterizer::upload: " + std::to_string(N) +
                                                  " voxels; the list entries hold at most 2^29 - 1 voxel indices");
    if (grid.levels.size() != N || grid.corners.size() != N * 8)
        throw Error(Status::invalid_argument, "CudaRasterizer::upload: grid tables are inconsistent (levels/corners sizes)");
    if (p.feature_dim < 0) throw Error(Status::invalid_argument, "CudaRasterizer::upload: negative feature_dim");
    m->has_scene = false;
    m->has_frame = false;
    m->N = N;
    m->M = M;
    m->k = p.feature_dim;
    m->center[0] = grid.center.x;
    m->center[1] = grid.center.y;
    m->center[2] = grid.center.z;
    m->extent = grid.extent;
    m->paths.upload(grid.paths.data(), N, m->stream);
    m->levels.upload(grid.levels.data(), N, m->stream);
    m->corners.upload(grid.corners.data(), N * 8, m->stream);
    m->geom.resize(N);
    m->upload_group(m->density, p.density, M);
    m->upload_group(m->sh, p.sh, N * kShCoeffStride);
    m->upload_group(m->feature, p.feature_dim > 0 ? p.feature : nullptr, N * size_t(p.feature_dim));
    m->upload_group(m->confidence, p.confidence, N);
    launch_voxel_geometry(m->scene_view(), m->geom.data(), m->stream);
    m->grad_density.resize(M);
    m->grad_sh.resize(N * kShCoeffStride);
    m->grad_feature.resize(N * size_t(m->k));
    m->grad_conf.resize(N);
    m->grad_priority.resize(N);
    m->has_scene = true;
    zero_gradients();
    m->sync();  // host arrays may be freed by the caller after return
}

void CudaRasterizer::update_params(const SceneParams<float>& p) {
    m->activate();
    m->require_scene("update_params");
    if (p.feature && p.feature_dim != m->k)
        throw Error(Status::invalid_argument, "CudaRasterizer::update_params: feature_dim " + std::to_string(p.feature_dim) +
                                                  " differs from the uploaded scene's " + std::to_string(m->k));
    if (p.density) m->density.upload(p.density, m->M, m->stream);
    if (p.sh) m->sh.upload(p.sh, m->N * kShCoeffStride, m->stream);
    if (p.feature && m->k > 0) m->feature.upload(p.feature, m->N * size_t(m->k), m->stream);
    if (p.confidence) m->confidence.upload(p.confidence, m->N, m->stream);
}

void CudaRasterizer::zero_gradients() {
    m->activate();
    m->grad_density.zero(m->stream);
    m->grad_sh.zero(m->stream);
    m->grad_feature.zero(m->stream);
    m->grad_conf.zero(m->stream);
    m->grad_priority.zero(m->stream);
}

void CudaRasterizer::Impl::forward(const Camera& cam, const RenderSettings& s, uint32_t ch) {
    require_scene("render_forward");
    validate_render_call(cam, s, ch, k);
    const int tx = (cam.width + kTileSize - 1) / kTileSize, ty = (cam.height + kTileSize - 1) / kTileSize;
    if (size_t(tx) * size_t(ty) > size_t(kMaxTiles))
        throw Error(Status::unsupported, "render_forward (CUDA): " + std::to_string(cam.width) + "x" +
                                             std::to_string(cam.height) + " needs " + std::to_string(tx * ty) +
                                             " tiles; the sort key holds at most 65536 (e.g. 4096x4096)");
    has_frame = false;
    W = cam.width;
    H = cam.height;
    tiles_x = tx;
    tiles_y = ty;
    camera = cam;
    settings = s;
    channels = ch;
    backward_ran = false;
    const DevCamera dc = to_device(cam);
    const DevSettings ds = to_device(s);
    const DevScene scene = scene_view();
    const bool want_rgb = (ch & channel_rgb) != 0;
    timer.begin(stream);

    // 1. projection, culling, octants, colours; duplicates per voxel and their prefix sum
    rect.resize(N);
    octants.resize(N);
    dup_counts.resize(N);
    dup_incl.resize(N);
    voxel_rgb.resize(want_rgb ? N * 3 : 0);
    rgb_active.resize(want_rgb ? N : 0);
    uint64_t total = 0;
    if (N > 0) {
        launch_preprocess(scene, dc, s.near_plane, tiles_x, want_rgb, s.sh_degree, rect.data(), octants.data(),
                          dup_counts.data(), want_rgb ? voxel_rgb.data() : nullptr,
                          want_rgb ? rgb_active.data() : nullptr, stream);
        const size_t bytes = inclusive_sum_temp_bytes(int(N));
        inclusive_sum(temp_storage(bytes), bytes, dup_counts.data(), dup_incl.data(), int(N), stream);
        timer.mark("forward: project and count", stream);
        total = read_back(dup_incl.data() + (N - 1));
        timer.mark("forward: list-length read-back (host round trip)", stream);
    }
    if (total > uint64_t(std::numeric_limits<int32_t>::max()))
        throw Error(Status::out_of_memory, "render_forward (CUDA): " + std::to_string(total) +
                                               " list entries (voxel x tile x octant) exceed the 2^31 the sort handles");
    entries = size_t(total);

    // 2. keys and values, 3. radix sort, per-tile ranges
    for (int b = 0; b < 2; ++b) {
        keys[b].resize(entries);
        values[b].resize(entries);
    }
    sorted = 0;
    if (entries > 0) {
        launch_duplicate(scene, rect.data(), octants.data(), dup_incl.data(), tiles_x, keys[0].data(), values[0].data(), stream);
        int tile_bits = 0;
        while ((uint64_t(1) << tile_bits) < uint64_t(tiles())) ++tile_bits;
        const int end_bit = 48 + tile_bits;
        const size_t bytes = sort_pairs_temp_bytes(int(entries), end_bit);
        sorted = sort_pairs(temp_storage(bytes), bytes, keys[0].data(), keys[1].data(), values[0].data(), values[1].data(),
                            int(entries), end_bit, stream);
    }
    tile_offsets.resize(size_t(tiles()) + 1);
    launch_tile_offsets(entries ? keys[sorted].data() : nullptr, uint32_t(entries), tiles(), tile_offsets.data(), stream);
    timer.mark("forward: duplicate and sort", stream);

    // 4. the tile walk
    const size_t np = npix();
    const int kr = (ch & channel_feature) ? k : 0;
    out_rgb.resize(want_rgb ? np * 3 : 0);
    out_depth.resize((ch & channel_depth) ? np : 0);
    out_median.resize((ch & channel_median_depth) ? np : 0);
    out_normal.resize((ch & channel_normal) ? np * 3 : 0);
    out_feature.resize(np * size_t(kr));
    out_conf.resize((ch & channel_confidence) ? np : 0);
    out_trans.resize(np);
    pixel_hits.resize(np);
    pixel_last.resize(np);
    pixel_last_trans.resize(np);
    const bool dist = s.lambda_distortion > 0;  // the backward pass's distortion needs per-pixel totals
    pixel_dist.resize(dist ? np : 0);
    max_weight.resize(s.track_max_weight ? N : 0);
    max_weight.zero(stream);

    ForwardArgs a;
    a.scene = scene;
    a.cam = dc;
    a.set = ds;
    a.frame = frame_view();
    a.channels = ch;
    a.feature_dim = kr;
    a.rgb = out_rgb.empty() ? nullptr : out_rgb.data();
    a.depth = out_depth.empty() ? nullptr : out_depth.data();
    a.median_depth = out_median.empty() ? nullptr : out_median.data();
    a.normal = out_normal.empty() ? nullptr : out_normal.data();
    a.feature = out_feature.empty() ? nullptr : out_feature.data();
    a.confidence = out_conf.empty() ? nullptr : out_conf.data();
    a.transmittance = out_trans.data();
    a.pixel_hits = pixel_hits.data();
    a.pixel_last = pixel_last.data();
    a.pixel_last_trans = pixel_last_trans.data();
    a.pixel_dist_total = dist ? pixel_dist.data() : nullptr;
    a.dist_unit = float(s.distortion_unit);
    a.max_weight_bits = (s.track_max_weight && N > 0) ? max_weight.data() : nullptr;
    launch_forward(a, tiles(), stream);
    timer.mark("forward: tile walk", stream);
    has_frame = true;
}

void CudaRasterizer::render_forward(const Camera& camera, const RenderSettings& settings, uint32_t channels) {
    m->activate();
    m->forward(camera, settings, channels);
}

void CudaRasterizer::download(RenderResult<float>& out, bool with_binning) const {
    m->activate();
    if (!m->has_frame) throw Error(Status::invalid_argument, "CudaRasterizer::download: no forward pass to download");
    const Impl& f = *m;
    const size_t np = f.npix();
    const uint32_t ch = f.channels;
    const int kr = (ch & channel_feature) ? f.k : 0;
    out.width = f.W;
    out.height = f.H;
    out.channels = ch;
    out.feature_dim = kr;
    download_vector(f.out_rgb, out.rgb, (ch & channel_rgb) ? np * 3 : 0, f.stream);
    download_vector(f.out_depth, out.depth, (ch & channel_depth) ? np : 0, f.stream);
    download_vector(f.out_median, out.median_depth, (ch & channel_median_depth) ? np : 0, f.stream);
    download_vector(f.out_normal, out.normal, (ch & channel_normal) ? np * 3 : 0, f.stream);
    download_vector(f.out_feature, out.feature, np * size_t(kr), f.stream);
    download_vector(f.out_conf, out.confidence, (ch & channel_confidence) ? np : 0, f.stream);
    download_vector(f.out_trans, out.transmittance, np, f.stream);
    std::vector<int> mw_bits;
    if (f.settings.track_max_weight) download_vector(f.max_weight, mw_bits, f.N, f.stream);
    out.tile_hits.clear();
    std::vector<int4> rects;
    std::vector<uint8_t> active_bits;
    if (with_binning) {
        download_vector(f.tile_offsets, out.binned.tile_offsets, size_t(f.tiles()) + 1, f.stream);
        download_vector(f.values[f.sorted], out.binned.entries, f.entries, f.stream);
        download_vector(f.rect, rects, f.N, f.stream);
        if (ch & channel_rgb) {
            download_vector(f.voxel_rgb, out.voxel_rgb, f.N * 3, f.stream);
            download_vector(f.rgb_active, active_bits, f.N, f.stream);
        }
    }
    f.sync();
    out.max_weight.assign(f.settings.track_max_weight ? f.N : 0, 0.0f);
    for (size_t v = 0; v < mw_bits.size(); ++v) {
        float w;
        static_assert(sizeof(float) == sizeof(int));
        std::memcpy(&w, &mw_bits[v], sizeof w);
        out.max_weight[v] = w;
    }
    if (with_binning) {
        out.binned.pixel_rect.resize(f.N * 4);
        for (size_t v = 0; v < f.N; ++v) {
            out.binned.pixel_rect[v * 4] = rects[v].x;
            out.binned.pixel_rect[v * 4 + 1] = rects[v].y;
            out.binned.pixel_rect[v * 4 + 2] = rects[v].z;
            out.binned.pixel_rect[v * 4 + 3] = rects[v].w;
        }
        if (ch & channel_rgb) {
            out.voxel_rgb_active.resize(f.N * 3);
            for (size_t v = 0; v < f.N; ++v)
                for (int c = 0; c < 3; ++c) out.voxel_rgb_active[v * 3 + c] = uint8_t((active_bits[v] >> c) & 1u);
        } else {
            out.voxel_rgb.clear();
            out.voxel_rgb_active.clear();
        }
    }
}

void CudaRasterizer::Impl::backward(const RenderSettings& s, const OutputGradients<float>& dl, uint32_t groups) {
    if (!has_frame)
        throw Error(Status::invalid_argument, "render_backward (CUDA): no forward pass for the current scene (call render_forward first)");
    if (const char* field = forward_setting_difference(settings, s))
        throw Error(Status::invalid_argument, std::string("render_backward (CUDA): settings.") + field +
                                                  " differs from the forward pass; use the forward pass's settings");
    const uint32_t ch = channels;
    const int kr = (ch & channel_feature) ? k : 0;
    const size_t np = npix();
    const bool g_rgb = (ch & channel_rgb) && dl.rgb, g_depth = (ch & channel_depth) && dl.depth,
               g_normal = (ch & channel_normal) && dl.normal, g_feat = (ch & channel_feature) && dl.feature && kr > 0,
               g_conf = (ch & channel_confidence) && dl.confidence;
    const float dist_scale = float(s.lambda_distortion / (double(W) * H));
    const float concentrate = dl.target_rgb ? float(s.lambda_color_concentration / (double(W) * H)) : 0.f;
    const bool dist = dist_scale > 0.f, has_target = concentrate > 0.f && g_rgb;

    if (dist && (settings.lambda_distortion <= 0 || settings.distortion_unit != s.distortion_unit))
        throw Error(Status::invalid_argument,
                    "render_backward (CUDA): settings.lambda_distortion / distortion_unit differ from the forward pass; "
                    "the forward pass sums the distortion's per-pixel totals, so use its settings");
    timer.begin(stream);
    hit_count.resize(1);
    hit_count.zero(stream);
    error_flag.resize(1);
    error_flag.zero(stream);
    backward_ran = true;

    // Accumulators of this call.
    const bool want_density = (groups & raster::grad_density) != 0, want_sh = (groups & raster::grad_sh) && g_rgb;
    acc_corner.resize(want_density ? N * 8 : 0);
    acc_normal.resize(want_density && g_normal ? N * 3 : 0);
    acc_rgb.resize(want_sh ? N * 3 : 0);
    acc_corner.zero(stream);
    acc_normal.zero(stream);
    acc_rgb.zero(stream);

    BackwardArgs b;
    b.scene = scene_view();
    b.cam = to_device(camera);
    b.set = to_device(settings);
    b.frame = frame_view();
    b.g_rgb = g_rgb ? dl.rgb : nullptr;
    b.g_depth = g_depth ? dl.depth : nullptr;
    b.g_normal = g_normal ? dl.normal : nullptr;
    b.g_feature = g_feat ? dl.feature : nullptr;
    b.g_conf = g_conf ? dl.confidence : nullptr;
    b.g_trans = dl.transmittance;
    b.target_rgb = has_target ? dl.target_rgb : nullptr;
    b.concentrate = has_target ? concentrate : 0.f;
    b.dist_scale = dist ? dist_scale : 0.f;
    b.dist_unit = float(s.distortion_unit);
    b.language_geometry = s.language_moves_geometry ? 1 : 0;
    b.pixel_hits = pixel_hits.data();
    b.pixel_last = pixel_last.data();
    b.pixel_last_trans = pixel_last_trans.data();
    b.pixel_dist_total = dist ? pixel_dist.data() : nullptr;
    b.acc_corner = acc_corner.empty() ? nullptr : acc_corner.data();
    b.acc_rgb = acc_rgb.empty() ? nullptr : acc_rgb.data();
    b.acc_normal = acc_normal.empty() ? nullptr : acc_normal.data();
    b.grad_feature = (groups & raster::grad_feature) && g_feat ? grad_feature.data() : nullptr;
    b.grad_conf = (groups & raster::grad_confidence) && g_conf ? grad_conf.data() : nullptr;
    b.grad_priority = (groups & raster::grad_priority) ? grad_priority.data() : nullptr;
    b.hit_count = hit_count.data();
    b.error_flag = error_flag.data();
    launch_backward(b, tiles(), stream);
    timer.mark("backward: tile walk", stream);

    if (b.acc_corner || b.acc_rgb) {
        ChainArgs c;
        c.scene = b.scene;
        c.cam = b.cam;
        c.sh_degree = settings.sh_degree;
        c.rect = rect.data();
        c.rgb_active = rgb_active.empty() || s.color_clamp_straight_through ? nullptr : rgb_active.data();
        c.acc_corner = b.acc_corner;
        c.acc_normal = b.acc_normal;
        c.acc_rgb = b.acc_rgb;
        c.grad_density = b.acc_corner ? grad_density.data() : nullptr;
        c.grad_sh = b.acc_rgb ? grad_sh.data() : nullptr;
        launch_chain(c, stream);
        timer.mark("backward: chain to corners and SH", stream);
    }
    if (read_back(error_flag.data()) != 0)
        throw Error(Status::internal, "render_backward (CUDA): the backward pass found other hits than the forward pass "
                                      "(the scene or its parameters changed between render_forward and render_backward?)");
}

void CudaRasterizer::render_backward(const RenderSettings& settings, const OutputGradients<float>& dl, uint32_t groups) {
    m->activate();
    if (!m->has_frame)
        throw Error(Status::invalid_argument, "render_backward (CUDA): no forward pass for the current scene (call render_forward first)");
    Impl& f = *m;
    const size_t np = f.npix();
    const uint32_t ch = f.channels;
    const int kr = (ch & channel_feature) ? f.k : 0;
    OutputGradients<float> d;
    auto up = [&](DeviceBuffer<float>& buf, const float* host, size_t count) -> const float* {
        if (!host || count == 0) return nullptr;
        buf.upload(host, count, f.stream);
        return buf.data();
    };
    d.rgb = (ch & channel_rgb) ? up(f.dl_rgb, dl.rgb, np * 3) : nullptr;
    d.depth = (ch & channel_depth) ? up(f.dl_depth, dl.depth, np) : nullptr;
    d.normal = (ch & channel_normal) ? up(f.dl_normal, dl.normal, np * 3) : nullptr;
    d.feature = kr > 0 ? up(f.dl_feature, dl.feature, np * size_t(kr)) : nullptr;
    d.confidence = (ch & channel_confidence) ? up(f.dl_conf, dl.confidence, np) : nullptr;
    d.transmittance = up(f.dl_trans, dl.transmittance, np);
    d.target_rgb = (ch & channel_rgb) && settings.lambda_color_concentration != 0 ? up(f.dl_target, dl.target_rgb, np * 3)
                                                                                    : nullptr;
    f.backward(settings, d, groups);
}

void CudaRasterizer::render_backward_device(const RenderSettings& settings, const OutputGradients<float>& dl,
                                            uint32_t groups) {
    m->activate();
    m->backward(settings, dl, groups);
}

void CudaRasterizer::download_gradients(const ParamGradients<float>& add_to) const {
    m->activate();
    m->require_scene("download_gradients");
    const Impl& f = *m;
    std::vector<float> density, sh, feature, conf;
    std::vector<double> prio;
    if (add_to.density) download_vector(f.grad_density, density, f.M, f.stream);
    if (add_to.sh) download_vector(f.grad_sh, sh, f.N * kShCoeffStride, f.stream);
    if (add_to.feature) download_vector(f.grad_feature, feature, f.N * size_t(f.k), f.stream);
    if (add_to.confidence) download_vector(f.grad_conf, conf, f.N, f.stream);
    if (add_to.priority) download_vector(f.grad_priority, prio, f.N, f.stream);
    f.sync();
    for (size_t i = 0; i < density.size(); ++i) add_to.density[i] += density[i];
    for (size_t i = 0; i < sh.size(); ++i) add_to.sh[i] += sh[i];
    for (size_t i = 0; i < feature.size(); ++i) add_to.feature[i] += feature[i];
    for (size_t i = 0; i < conf.size(); ++i) add_to.confidence[i] += conf[i];
    for (size_t i = 0; i < prio.size(); ++i) add_to.priority[i] += prio[i];
}

CudaSceneView CudaRasterizer::device_scene() {
    CudaSceneView v;
    if (!m->has_scene) return v;
    v.num_voxels = m->N;
    v.num_points = m->M;
    v.feature_dim = m->k;
    v.density = m->density.data();
    v.sh = m->sh.data();
    v.feature = m->k > 0 ? m->feature.data() : nullptr;
    v.confidence = m->confidence.data();
    v.paths = m->paths.data();
    v.levels = m->levels.data();
    v.corners = m->corners.data();
    return v;
}

CudaOutputView CudaRasterizer::device_outputs() const {
    CudaOutputView v;
    if (!m->has_frame) return v;
    v.width = m->W;
    v.height = m->H;
    v.channels = m->channels;
    v.feature_dim = (m->channels & channel_feature) ? m->k : 0;
    v.rgb = m->out_rgb.empty() ? nullptr : m->out_rgb.data();
    v.depth = m->out_depth.empty() ? nullptr : m->out_depth.data();
    v.median_depth = m->out_median.empty() ? nullptr : m->out_median.data();
    v.normal = m->out_normal.empty() ? nullptr : m->out_normal.data();
    v.feature = m->out_feature.empty() ? nullptr : m->out_feature.data();
    v.confidence = m->out_conf.empty() ? nullptr : m->out_conf.data();
    v.transmittance = m->out_trans.data();
    v.max_weight = m->max_weight.empty() ? nullptr : reinterpret_cast<const float*>(m->max_weight.data());
    return v;
}

CudaGradientView CudaRasterizer::device_gradients() {
    CudaGradientView v;
    if (!m->has_scene) return v;
    v.density = m->grad_density.data();
    v.sh = m->grad_sh.data();
    v.feature = m->k > 0 ? m->grad_feature.data() : nullptr;
    v.confidence = m->grad_conf.data();
    v.priority = m->grad_priority.data();
    return v;
}

CudaFrameStats CudaRasterizer::stats() const {
    CudaFrameStats s;
    s.width = m->W;
    s.height = m->H;
    s.tiles = m->tiles();
    s.entries = m->entries;
    s.hits = m->backward_ran ? size_t(m->read_back(m->hit_count.data())) : 0;
    return s;
}

}  // namespace langsvr::raster
