// SPDX-License-Identifier: Apache-2.0
// Depth / normal map errors, surface sampling and exact point-set distances (k-d tree).
#include "langsvr/mesh/geometry_metrics.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>
#include <unordered_set>

#include <fmt/format.h>

#include "langsvr/common.h"
#include "langsvr/synth/procedural_scene.h"
#include "langsvr/synth/random.h"
#include "langsvr/util/parallel.h"

namespace langsvr {
namespace {

template <class T>
std::string shape(const ImageT<T>& image) {
    return fmt::format("{}x{}x{}", image.width, image.height, image.channels);
}

template <class T>
bool consistent(const ImageT<T>& image) {
    return image.width >= 0 && image.height >= 0 && image.channels >= 0 &&
           image.data.size() == image.num_pixels() * size_t(image.channels);
}

// Shared checks of the per-pixel metrics: same size, the expected channel count, a one-channel
// mask of that size, and data arrays that match their shapes.
void check_maps(const char* fn, const ImageF& predicted, const ImageF& truth, int channels,
                const ImageT<uint8_t>* valid) {
    if (predicted.width != truth.width || predicted.height != truth.height || predicted.channels != truth.channels)
        throw Error(Status::invalid_argument, fmt::format("{}: predicted map is {} but truth is {}", fn,
                                                          shape(predicted), shape(truth)));
    if (truth.channels != channels)
        throw Error(Status::invalid_argument,
                    fmt::format("{}: maps must have {} channel(s), got {}", fn, channels, shape(truth)));
    if (!consistent(predicted) || !consistent(truth))
        throw Error(Status::invalid_argument,
                    fmt::format("{}: data sizes {} and {} do not match shape {}", fn, predicted.data.size(),
                                truth.data.size(), shape(truth)));
    if (valid && (valid->width != truth.width || valid->height != truth.height || valid->channels != 1 ||
                  !consistent(*valid)))
        throw Error(Status::invalid_argument, fmt::format("{}: valid mask is {} but the maps are {}x{} (one channel)",
                                                          fn, shape(*valid), truth.width, truth.height));
}

[[noreturn]] void no_valid_pixel(const char* fn, const ImageF& truth) {
    throw Error(Status::invalid_argument, fmt::format("{}: no valid pixel in the {} maps", fn, shape(truth)));
}

// Exact nearest-neighbour search. Median splits on the widest axis of each node's points; leaves
// hold up to kLeafSize points. Points are stored in tree order so leaves are contiguous. Each node
// keeps the tight box of its points and the search prunes on the distance to that box: it bounds
// all three axes at once, where the splitting plane alone does not see that a query hovers 1 m
// off a flat wall (all splits of the wall's points are along the wall) and searches a wide disc.
class KdTree {
public:
    explicit KdTree(const std::vector<Vec3f>& points) : m_source(&points) {
        std::vector<uint32_t> order(points.size());
        std::iota(order.begin(), order.end(), 0u);
        m_nodes.reserve(2 * points.size() / kLeafSize + 1);
        build(order, 0, uint32_t(order.size()));
        m_points.reserve(order.size());
        for (uint32_t i : order) m_points.push_back(points[i]);
        m_source = nullptr;
    }

    /// Squared distance from q to its nearest point.
    double nearest_squared(const Vec3f& q) const {
        const std::array<double, 3> qd{double(q.x), double(q.y), double(q.z)};
        double best = INFINITY;
        search(0, qd, best);
        return best;
    }

private:
    static constexpr uint32_t kLeafSize = 8;

    struct Node {
        std::array<float, 3> lo{}, hi{};  ///< tight bounds of the node's points
        uint32_t begin = 0, end = 0;      ///< leaf: its points; inner: unused
        int32_t left = -1, right = -1;
    };

    static float coord(const Vec3f& p, int axis) { return axis == 0 ? p.x : (axis == 1 ? p.y : p.z); }

    // Builds the node for order[begin, end) and returns its index.
    int32_t build(std::vector<uint32_t>& order, uint32_t begin, uint32_t end) {
        const int32_t index = int32_t(m_nodes.size());
        m_nodes.push_back(Node{});
        Node node;
        for (int k = 0; k < 3; ++k) node.lo[size_t(k)] = node.hi[size_t(k)] = coord((*m_source)[order[begin]], k);
        for (uint32_t i = begin; i < end; ++i)
            for (int k = 0; k < 3; ++k) {
                const float c = coord((*m_source)[order[i]], k);
                node.lo[size_t(k)] = std::min(node.lo[size_t(k)], c);
                node.hi[size_t(k)] = std::max(node.hi[size_t(k)], c);
            }
        int axis = 0;
        for (int k = 1; k < 3; ++k)
            if (double(node.hi[size_t(k)]) - node.lo[size_t(k)] > double(node.hi[size_t(axis)]) - node.lo[size_t(axis)])
                axis = k;
        if (node.hi[size_t(axis)] == node.lo[size_t(axis)]) {
            // All points equal: one of them gives the same distance as all, so keep one. This also
            // keeps a pile of duplicates from becoming one huge leaf.
            node.begin = begin;
            node.end = begin + 1;
        } else if (end - begin <= kLeafSize) {
            node.begin = begin;
            node.end = end;
        } else {
            // The index breaks ties, so the two halves are the same sets on every standard library.
            const uint32_t mid = begin + (end - begin) / 2;
            std::nth_element(order.begin() + begin, order.begin() + mid, order.begin() + end,
                             [&](uint32_t a, uint32_t b) {
                                 const float ca = coord((*m_source)[a], axis), cb = coord((*m_source)[b], axis);
                                 return ca < cb || (ca == cb && a < b);
                             });
            node.left = build(order, begin, mid);
            node.right = build(order, mid, end);
        }
        m_nodes[size_t(index)] = node;
        return index;
    }

    // Squared distance from q to a node's box. Rounding is monotone, so it never exceeds the
    // computed distance to a point inside: pruning on it is exact.
    static double box_distance_squared(const Node& node, const std::array<double, 3>& q) {
        double d2 = 0;
        for (size_t k = 0; k < 3; ++k) {
            const double d = std::max({double(node.lo[k]) - q[k], 0.0, q[k] - double(node.hi[k])});
            d2 += d * d;
        }
        return d2;
    }

    void search(int32_t index, const std::array<double, 3>& q, double& best) const {
        const Node& node = m_nodes[size_t(index)];
        if (node.left < 0) {
            for (uint32_t i = node.begin; i < node.end; ++i) {
                const Vec3f& p = m_points[i];
                const double dx = double(p.x) - q[0], dy = double(p.y) - q[1], dz = double(p.z) - q[2];
                best = std::min(best, dx * dx + dy * dy + dz * dz);
            }
            return;
        }
        // Nearer box first, so that the bound on the other one is usually tight already.
        const double dl = box_distance_squared(m_nodes[size_t(node.left)], q);
        const double dr = box_distance_squared(m_nodes[size_t(node.right)], q);
        const int32_t first = dl <= dr ? node.left : node.right, second = dl <= dr ? node.right : node.left;
        if (std::min(dl, dr) < best) search(first, q, best);
        if (std::max(dl, dr) < best) search(second, q, best);
    }

    const std::vector<Vec3f>* m_source;  ///< the input, during the build only
    std::vector<Vec3f> m_points;         ///< tree order
    std::vector<Node> m_nodes;
};

void check_finite(const char* fn, const char* what, const std::vector<Vec3f>& points) {
    for (size_t i = 0; i < points.size(); ++i) {
        const Vec3f& p = points[i];
        if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z))
            throw Error(Status::invalid_argument, fmt::format("{}: {} point {} is not finite", fn, what, i));
    }
}

struct CellHash {
    size_t operator()(const std::array<int64_t, 3>& c) const {
        const uint64_t h = synth::splitmix64(uint64_t(c[1]) ^ synth::splitmix64(uint64_t(c[2])));
        return size_t(synth::splitmix64(uint64_t(c[0]) ^ h));
    }
};

}  // namespace

// ---- per-pixel metrics -------------------------------------------------------------------------

double depth_abs_rel(const ImageF& predicted, const ImageF& truth, const ImageT<uint8_t>* valid) {
    check_maps("depth_abs_rel", predicted, truth, 1, valid);
    double sum = 0.0;
    size_t count = 0;
    for (size_t i = 0; i < truth.data.size(); ++i) {
        const double t = truth.data[i], p = predicted.data[i];
        if ((valid && valid->data[i] == 0) || !std::isfinite(t) || !(t > 0) || !std::isfinite(p)) continue;
        sum += std::abs(p - t) / t;
        ++count;
    }
    if (count == 0) no_valid_pixel("depth_abs_rel", truth);
    return sum / double(count);
}

double normal_angle_error_degrees(const ImageF& predicted, const ImageF& truth, const ImageT<uint8_t>* valid) {
    check_maps("normal_angle_error_degrees", predicted, truth, 3, valid);
    constexpr double kDegrees = 57.29577951308232;  // 180 / pi
    double sum = 0.0;
    size_t count = 0;
    for (size_t i = 0; i < truth.num_pixels(); ++i) {
        const Vec3d t{truth.data[3 * i], truth.data[3 * i + 1], truth.data[3 * i + 2]};
        const Vec3d p{predicted.data[3 * i], predicted.data[3 * i + 1], predicted.data[3 * i + 2]};
        const bool t_finite = std::isfinite(t.x) && std::isfinite(t.y) && std::isfinite(t.z);
        const bool p_finite = std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z);
        if ((valid && valid->data[i] == 0) || !t_finite || !p_finite || dot(t, t) == 0.0) continue;
        // atan2(|a x b|, a . b) stays accurate for small angles, where acos of the dot loses digits.
        sum += dot(p, p) == 0.0 ? 90.0 : kDegrees * std::atan2(norm(cross(p, t)), dot(p, t));
        ++count;
    }
    if (count == 0) no_valid_pixel("normal_angle_error_degrees", truth);
    return sum / double(count);
}

// ---- point sets --------------------------------------------------------------------------------

std::vector<Vec3f> sample_mesh_surface(const TriangleMesh& mesh, size_t count, uint64_t seed) {
    if (mesh.indices.size() % 3 != 0)
        throw Error(Status::invalid_argument,
                    fmt::format("sample_mesh_surface: {} indices is not a multiple of 3", mesh.indices.size()));
    const size_t n = mesh.num_triangles();
    for (size_t i = 0; i < mesh.indices.size(); ++i)
        if (mesh.indices[i] >= mesh.positions.size())
            throw Error(Status::invalid_argument,
                        fmt::format("sample_mesh_surface: triangle {} uses vertex {} of {}", i / 3, mesh.indices[i],
                                    mesh.positions.size()));
    auto vertex = [&](size_t tri, int k) { return Vec3d(mesh.positions[mesh.indices[3 * tri + size_t(k)]]); };
    // Running sum of the areas: a uniform value in [0, total) picks a triangle by its area.
    std::vector<double> cumulative(n);
    double total = 0.0;
    for (size_t t = 0; t < n; ++t) {
        const Vec3d a = vertex(t, 0);
        total += 0.5 * norm(cross(vertex(t, 1) - a, vertex(t, 2) - a));
        cumulative[t] = total;
    }
    if (!std::isfinite(total))
        throw Error(Status::invalid_argument, "sample_mesh_surface: the mesh area is not finite");
    if (count == 0) return {};
    if (!(total > 0))
        throw Error(Status::invalid_argument,
                    fmt::format("sample_mesh_surface: no triangle of positive area among {}", n));
    // The last triangle of positive area, for the rare u that rounds up to the total.
    size_t last = n - 1;
    while (last > 0 && cumulative[last] == cumulative[last - 1]) --last;

    synth::Rng rng(seed);
    std::vector<Vec3f> samples(count);
    for (size_t i = 0; i < count; ++i) {
        const double u = rng.uniform() * total;
        // First running sum above u: its triangle has positive area (a zero-area one repeats the sum).
        size_t t = size_t(std::upper_bound(cumulative.begin(), cumulative.end(), u) - cumulative.begin());
        t = std::min(t, last);
        // sqrt of one uniform makes the barycentric density uniform over the triangle.
        const double s = std::sqrt(rng.uniform()), r = rng.uniform();
        const Vec3d p = (1.0 - s) * vertex(t, 0) + (s * (1.0 - r)) * vertex(t, 1) + (s * r) * vertex(t, 2);
        samples[i] = Vec3f(p);
    }
    return samples;
}

std::vector<double> nearest_distances(const std::vector<Vec3f>& queries, const std::vector<Vec3f>& reference) {
    if (reference.empty()) throw Error(Status::invalid_argument, "nearest_distances: the reference set is empty");
    if (reference.size() >= (size_t(1) << 32))  // the tree indexes points with 32 bits
        throw Error(Status::invalid_argument,
                    fmt::format("nearest_distances: {} reference points, at most 2^32 - 1", reference.size()));
    check_finite("nearest_distances", "reference", reference);
    check_finite("nearest_distances", "query", queries);
    const KdTree tree(reference);
    std::vector<double> out(queries.size());
    parallel_for(queries.size(), [&](size_t i, int) { out[i] = std::sqrt(tree.nearest_squared(queries[i])); }, 1024);
    return out;
}

SurfaceDistance surface_distance(const std::vector<Vec3f>& predicted, const std::vector<Vec3f>& truth,
                                 double threshold) {
    if (!(threshold > 0) || !std::isfinite(threshold))
        throw Error(Status::invalid_argument,
                    fmt::format("surface_distance: threshold must be positive and finite, got {}", threshold));
    if (predicted.empty() || truth.empty())
        throw Error(Status::invalid_argument, fmt::format("surface_distance: empty point set ({} predicted, {} truth)",
                                                          predicted.size(), truth.size()));
    const std::vector<double> to_truth = nearest_distances(predicted, truth);
    const std::vector<double> to_predicted = nearest_distances(truth, predicted);
    // Sums in index order: the same result for any thread count.
    auto summarize = [&](const std::vector<double>& d, double& mean, double& within) {
        double sum = 0.0;
        size_t close = 0;
        for (double v : d) {
            sum += v;
            close += v < threshold ? 1 : 0;
        }
        mean = sum / double(d.size());
        within = double(close) / double(d.size());
    };
    SurfaceDistance out;
    out.threshold = threshold;
    summarize(to_truth, out.accuracy, out.precision);
    summarize(to_predicted, out.completeness, out.recall);
    out.chamfer = 0.5 * (out.accuracy + out.completeness);
    const double pr = out.precision + out.recall;
    out.fscore = pr > 0 ? 2.0 * out.precision * out.recall / pr : 0.0;
    return out;
}

std::vector<Vec3f> sample_visible_surface(const synth::ProceduralScene& scene, const std::vector<Camera>& cameras,
                                          int stride, double min_spacing) {
    if (stride < 1)
        throw Error(Status::invalid_argument,
                    fmt::format("sample_visible_surface: stride must be >= 1, got {}", stride));
    if (!(min_spacing >= 0) || !std::isfinite(min_spacing))
        throw Error(Status::invalid_argument,
                    fmt::format("sample_visible_surface: min_spacing must be >= 0 and finite, got {}", min_spacing));
    for (size_t c = 0; c < cameras.size(); ++c)
        validate_camera(cameras[c], fmt::format("sample_visible_surface: camera {}", c));

    std::vector<Vec3f> samples;
    std::vector<Vec3f> slots;
    std::vector<uint8_t> hit;
    for (const Camera& camera : cameras) {
        const int nx = (camera.width + stride - 1) / stride, ny = (camera.height + stride - 1) / stride;
        slots.assign(size_t(nx) * ny, Vec3f{});
        hit.assign(slots.size(), 0);
        parallel_for(size_t(ny), [&](size_t row, int) {
            const int y = int(row) * stride;
            for (int i = 0; i < nx; ++i) {
                const int x = i * stride;
                const Vec3d dir = camera.to_world_direction(camera.camera_direction(x + 0.5, y + 0.5));
                if (const auto h = scene.trace(camera.position, dir)) {
                    slots[row * size_t(nx) + size_t(i)] = Vec3f(h->position);
                    hit[row * size_t(nx) + size_t(i)] = 1;
                }
            }
        });
        for (size_t i = 0; i < slots.size(); ++i)
            if (hit[i]) samples.push_back(slots[i]);
    }
    if (min_spacing == 0.0) return samples;

    // Keep the first sample of each cell, in the order above.
    std::unordered_set<std::array<int64_t, 3>, CellHash> seen;
    seen.reserve(samples.size());
    std::vector<Vec3f> thinned;
    for (const Vec3f& p : samples) {
        const std::array<int64_t, 3> cell{int64_t(std::floor(p.x / min_spacing)),
                                          int64_t(std::floor(p.y / min_spacing)),
                                          int64_t(std::floor(p.z / min_spacing))};
        if (seen.insert(cell).second) thinned.push_back(p);
    }
    return thinned;
}

}  // namespace langsvr
