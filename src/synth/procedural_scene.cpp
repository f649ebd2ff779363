// SPDX-License-Identifier: Apache-2.0
// The procedural room: layout, analytic intersections, textures, shading, rendering.
#include "langsvr/synth/procedural_scene.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "langsvr/common.h"
#include "langsvr/synth/random.h"
#include "langsvr/util/parallel.h"

namespace langsvr::synth {

namespace {

using Prim = ProceduralScene::Primitive;

constexpr double kTMin = 1e-6;
constexpr double kPi = 3.14159265358979323846;
// The room box; cameras live inside it.
constexpr double kRoomHalf = 2.0;
constexpr double kRoomHeight = 2.5;

// Instance-independent names for the texture functions of the room.
enum RoomFace { face_floor = 0, face_wall_xn, face_wall_xp, face_wall_yn, face_wall_yp, face_ceiling, num_faces };

double smoothstep(double e0, double e1, double x) {
    const double t = std::clamp((x - e0) / (e1 - e0), 0.0, 1.0);
    return t * t * (3 - 2 * t);
}

Vec3f scale(Vec3f c, double s) { return {float(c.x * s), float(c.y * s), float(c.z * s)}; }

// ---- analytic intersections (ray direction d is unit; return t > kTMin or a negative value) ----

double hit_sphere(Vec3d o, Vec3d d, Vec3d c, double r, double t_max, Vec3d& n) {
    const Vec3d oc = o - c;
    const double b = dot(oc, d);
    const double cc = dot(oc, oc) - r * r;
    const double h = b * b - cc;
    if (h < 0) return -1;
    const double t = -b - std::sqrt(h);
    if (t <= kTMin || t >= t_max) return -1;  // behind, or the origin is inside: no hit
    n = ((o + d * t) - c) / r;
    return t;
}

double hit_box(const Prim& p, Vec3d o, Vec3d d, double t_max, Vec3d& n) {
    // Into the box frame: rotate by -yaw about +z.
    const Vec3d q = o - p.a;
    const Vec3d lo{p.cos_yaw * q.x + p.sin_yaw * q.y, -p.sin_yaw * q.x + p.cos_yaw * q.y, q.z};
    const Vec3d ld{p.cos_yaw * d.x + p.sin_yaw * d.y, -p.sin_yaw * d.x + p.cos_yaw * d.y, d.z};
    double t_near = -1e300, t_far = 1e300;
    int axis = -1;
    double sign = 0;
    for (int i = 0; i < 3; ++i) {
        if (std::abs(ld[i]) < 1e-15) {
            if (std::abs(lo[i]) > p.half[i]) return -1;
            continue;
        }
        double t1 = (-p.half[i] - lo[i]) / ld[i], t2 = (p.half[i] - lo[i]) / ld[i];
        if (t1 > t2) std::swap(t1, t2);
        if (t1 > t_near) {
            t_near = t1;
            axis = i;
            sign = ld[i] > 0 ? -1.0 : 1.0;
        }
        t_far = std::min(t_far, t2);
    }
    if (axis < 0 || t_near > t_far || t_near <= kTMin || t_near >= t_max) return -1;
    Vec3d ln{};
    ln[axis] = sign;
    n = {p.cos_yaw * ln.x - p.sin_yaw * ln.y, p.sin_yaw * ln.x + p.cos_yaw * ln.y, ln.z};
    return t_near;
}

double hit_frustum(const Prim& p, Vec3d o, Vec3d d, double t_max, Vec3d& n) {
    // Local frame: base centre at the origin, axis +z; radius r(s) = r0 + k s for s in [0, h].
    const Vec3d lo = o - p.a;
    const double k = (p.r1 - p.r0) / p.height;
    const double rz0 = p.r0 + k * lo.z;
    const double A = d.x * d.x + d.y * d.y - k * k * d.z * d.z;
    const double B = lo.x * d.x + lo.y * d.y - k * rz0 * d.z;  // half of the linear coefficient
    const double C = lo.x * lo.x + lo.y * lo.y - rz0 * rz0;
    double best = t_max;
    bool found = false;
    auto try_lateral = [&](double t) {
        if (!(t > kTMin && t < best)) return;
        const double s = lo.z + t * d.z;
        if (s < 0 || s > p.height || p.r0 + k * s < 0) return;
        const Vec3d q = lo + d * t;
        best = t;
        found = true;
        n = normalized(Vec3d{q.x, q.y, -k * (p.r0 + k * s)});
    };
    if (std::abs(A) > 1e-12) {
        const double disc = B * B - A * C;
        if (disc >= 0) {
            const double sq = std::sqrt(disc);
            try_lateral((-B - sq) / A);
            try_lateral((-B + sq) / A);
        }
    } else if (std::abs(B) > 1e-12) {
        try_lateral(-C / (2 * B));
    }
    if (std::abs(d.z) > 1e-15) {
        auto try_cap = [&](double s, double r, double nz) {
            if (r <= 0) return;
            const double t = (s - lo.z) / d.z;
            if (!(t > kTMin && t < best)) return;
            const Vec3d q = lo + d * t;
            if (q.x * q.x + q.y * q.y > r * r) return;
            best = t;
            found = true;
            n = {0, 0, nz};
        };
        try_cap(0.0, p.r0, -1.0);
        try_cap(p.height, p.r1, 1.0);
    }
    return found ? best : -1;
}

double hit_capsule(const Prim& p, Vec3d o, Vec3d d, double t_max, Vec3d& n) {
    // Union of a finite cylinder's lateral surface and two end balls: the first entry into any of
    // them is the entry into the capsule (cylinder discs lie inside the balls).
    const Vec3d ba = p.b - p.a, oa = o - p.a;
    const double baba = dot(ba, ba), bard = dot(ba, d), baoa = dot(ba, oa);
    const double rdoa = dot(d, oa), oaoa = dot(oa, oa), r = p.r0;
    double best = t_max;
    bool found = false;
    const double qa = baba - bard * bard;
    if (qa > 1e-12) {
        const double qb = baba * rdoa - baoa * bard;
        const double qc = baba * oaoa - baoa * baoa - r * r * baba;
        const double h = qb * qb - qa * qc;
        if (h >= 0) {
            const double t = (-qb - std::sqrt(h)) / qa;
            const double y = baoa + t * bard;
            if (t > kTMin && t < best && y > 0 && y < baba) {
                best = t;
                found = true;
            }
        }
    }
    Vec3d unused;
    for (const Vec3d& c : {p.a, p.b}) {
        const double t = hit_sphere(o, d, c, r, best, unused);
        if (t > 0) {
            best = t;
            found = true;
        }
    }
    if (!found) return -1;
    const Vec3d x = o + d * best;
    const double u = std::clamp(dot(x - p.a, ba) / baba, 0.0, 1.0);
    n = normalized(x - (p.a + ba * u));
    return best;
}

double hit_primitive(const Prim& p, Vec3d o, Vec3d d, double t_max, Vec3d& n) {
    switch (p.kind) {
        case Prim::Kind::sphere: return hit_sphere(o, d, p.a, p.r0, t_max, n);
        case Prim::Kind::box: return hit_box(p, o, d, t_max, n);
        case Prim::Kind::frustum: return hit_frustum(p, o, d, t_max, n);
        case Prim::Kind::capsule: return hit_capsule(p, o, d, t_max, n);
    }
    return -1;
}

void primitive_bounds(const Prim& p, Vec3d& lo, Vec3d& hi) {
    switch (p.kind) {
        case Prim::Kind::sphere:
            lo = p.a - Vec3d{p.r0, p.r0, p.r0};
            hi = p.a + Vec3d{p.r0, p.r0, p.r0};
            return;
        case Prim::Kind::box: {
            const double ex = std::abs(p.cos_yaw) * p.half.x + std::abs(p.sin_yaw) * p.half.y;
            const double ey = std::abs(p.sin_yaw) * p.half.x + std::abs(p.cos_yaw) * p.half.y;
            lo = p.a - Vec3d{ex, ey, p.half.z};
            hi = p.a + Vec3d{ex, ey, p.half.z};
            return;
        }
        case Prim::Kind::frustum: {
            const double r = std::max(p.r0, p.r1);
            lo = p.a - Vec3d{r, r, 0};
            hi = p.a + Vec3d{r, r, p.height};
            return;
        }
        case Prim::Kind::capsule:
            lo = Vec3d{std::min(p.a.x, p.b.x), std::min(p.a.y, p.b.y), std::min(p.a.z, p.b.z)} - Vec3d{p.r0, p.r0, p.r0};
            hi = Vec3d{std::max(p.a.x, p.b.x), std::max(p.a.y, p.b.y), std::max(p.a.z, p.b.z)} + Vec3d{p.r0, p.r0, p.r0};
            return;
    }
}

// Exit of a ray that starts inside the room box; returns the face.
double hit_room(Vec3d o, Vec3d d, int& face, Vec3d& n) {
    const double lo[3] = {-kRoomHalf, -kRoomHalf, 0.0}, hi[3] = {kRoomHalf, kRoomHalf, kRoomHeight};
    const int neg_face[3] = {face_wall_xn, face_wall_yn, face_floor};
    const int pos_face[3] = {face_wall_xp, face_wall_yp, face_ceiling};
    double best = std::numeric_limits<double>::infinity();
    for (int i = 0; i < 3; ++i) {
        if (std::abs(d[i]) < 1e-15) continue;
        const double t = d[i] > 0 ? (hi[i] - o[i]) / d[i] : (lo[i] - o[i]) / d[i];
        if (t < best) {
            best = t;
            face = d[i] > 0 ? pos_face[i] : neg_face[i];
            n = Vec3d{};
            n[i] = d[i] > 0 ? -1.0 : 1.0;  // inward: towards the camera side
        }
    }
    return best;
}

Vec3d rotate_z(Vec3d v, double c, double s) { return {c * v.x - s * v.y, s * v.x + c * v.y, v.z}; }

// Per-object material ids (the albedo function switches on them).
enum Material {
    mat_table, mat_mug, mat_glass, mat_vase, mat_book, mat_tennis, mat_ball, mat_cube, mat_cone, mat_box,
    mat_pillow, mat_floor, mat_wall, mat_ceiling
};

}  // namespace

// ---- layout ------------------------------------------------------------------------------------

namespace {

struct Builder {
    std::vector<SynthObject>& objects;
    std::vector<Prim>& prims;
    std::vector<int>& materials;

    int object(const std::string& label, const std::string& shape, Vec3f color, int material,
               std::vector<std::string> parts = {}) {
        SynthObject o;
        o.label = label;
        o.instance_id = int(objects.size());
        o.shape = shape;
        o.color = color;
        o.group_id = o.instance_id;
        o.part_labels = parts.empty() ? std::vector<std::string>{label} : std::move(parts);
        objects.push_back(o);
        materials.push_back(material);
        return o.instance_id;
    }
    void sphere(int id, int part, Vec3d c, double r) {
        Prim p;
        p.kind = Prim::Kind::sphere;
        p.instance_id = id;
        p.part_id = part;
        p.a = c;
        p.r0 = r;
        prims.push_back(p);
    }
    void box(int id, int part, Vec3d c, Vec3d half, double yaw) {
        Prim p;
        p.kind = Prim::Kind::box;
        p.instance_id = id;
        p.part_id = part;
        p.a = c;
        p.half = half;
        p.cos_yaw = std::cos(yaw);
        p.sin_yaw = std::sin(yaw);
        prims.push_back(p);
    }
    void frustum(int id, int part, Vec3d base, double height, double r0, double r1) {
        Prim p;
        p.kind = Prim::Kind::frustum;
        p.instance_id = id;
        p.part_id = part;
        p.a = base;
        p.height = height;
        p.r0 = r0;
        p.r1 = r1;
        prims.push_back(p);
    }
    void capsule(int id, int part, Vec3d a, Vec3d b, double r) {
        Prim p;
        p.kind = Prim::Kind::capsule;
        p.instance_id = id;
        p.part_id = part;
        p.a = a;
        p.b = b;
        p.r0 = r;
        prims.push_back(p);
    }
};

}  // namespace

ProceduralScene::ProceduralScene(uint64_t seed, bool jitter_layout) {
    Rng rng(derive_seed(seed, "layout"));
    auto jit = [&](double amount) { return jitter_layout ? rng.uniform(-amount, amount) : 0.0; };
    std::vector<int> materials;
    Builder b{m_objects, m_prims, materials};

    // Table: top 1.1 m x 0.7 m at 0.75 m, four legs. Items stand on it (touching it).
    const Vec3d tc{0.15 + jit(0.04), 0.05 + jit(0.04), 0.0};
    const double tyaw = jit(0.1), tcs = std::cos(tyaw), tsn = std::sin(tyaw);
    const double z_top = 0.75;
    auto on_table = [&](double lx, double ly, double z) {
        const Vec3d r = rotate_z({lx, ly, 0}, tcs, tsn);
        return Vec3d{tc.x + r.x, tc.y + r.y, z};
    };
    const int table = b.object("wooden table", "table", {0.55f, 0.36f, 0.20f}, mat_table,
                               {"table top", "table leg", "table leg", "table leg", "table leg"});
    b.box(table, 0, on_table(0, 0, z_top - 0.02), {0.55, 0.35, 0.02}, tyaw);
    int leg = 1;
    for (double sx : {-1.0, 1.0})
        for (double sy : {-1.0, 1.0}) b.box(table, leg++, on_table(sx * 0.48, sy * 0.28, 0.355), {0.025, 0.025, 0.355}, tyaw);

    // Blue mug: slightly tapered cylinder with a C-shaped handle of three capsules, pointing away
    // from the glass so the two never intersect.
    const int mug = b.object("blue mug", "cylinder", {0.15f, 0.30f, 0.80f}, mat_mug, {"mug body", "mug handle"});
    const Vec3d mc = on_table(-0.15 + jit(0.015), 0.12 + jit(0.015), z_top);
    b.frustum(mug, 0, mc, 0.10, 0.045, 0.048);
    {
        const double phi = -0.5 * kPi + tyaw + jit(0.7);
        const Vec3d u{std::cos(phi), std::sin(phi), 0};
        const Vec3d p1 = mc + u * 0.040 + Vec3d{0, 0, 0.085}, p2 = mc + u * 0.082 + Vec3d{0, 0, 0.080};
        const Vec3d p3 = mc + u * 0.082 + Vec3d{0, 0, 0.030}, p4 = mc + u * 0.040 + Vec3d{0, 0, 0.025};
        b.capsule(mug, 1, p1, p2, 0.009);
        b.capsule(mug, 1, p2, p3, 0.009);
        b.capsule(mug, 1, p3, p4, 0.009);
    }
    // Glass of water: light-blue opaque cylinder, small (7 cm wide), next to the mug.
    const int glass = b.object("glass of water", "cylinder", {0.62f, 0.84f, 0.95f}, mat_glass);
    b.frustum(glass, 0, on_table(-0.30 + jit(0.015), 0.22 + jit(0.015), z_top), 0.12, 0.033, 0.037);
    // White vase: round body plus a flared neck.
    const int vase = b.object("white vase", "vase", {0.92f, 0.92f, 0.90f}, mat_vase, {"vase body", "vase neck"});
    const Vec3d vc = on_table(0.30 + jit(0.015), 0.15 + jit(0.015), z_top);
    b.sphere(vase, 0, vc + Vec3d{0, 0, 0.078}, 0.085);
    b.frustum(vase, 1, vc + Vec3d{0, 0, 0.14}, 0.11, 0.038, 0.052);
    // Purple book lying flat.
    const int book = b.object("purple book", "box", {0.42f, 0.16f, 0.58f}, mat_book);
    b.box(book, 0, on_table(0.18 + jit(0.015), -0.17 + jit(0.015), z_top + 0.018), {0.12, 0.085, 0.018}, tyaw + 0.35 + jit(0.2));
    // Tennis ball: the smallest object (6.6 cm).
    const int tennis = b.object("tennis ball", "sphere", {0.78f, 0.88f, 0.22f}, mat_tennis);
    b.sphere(tennis, 0, on_table(-0.05 + jit(0.02), -0.15 + jit(0.02), z_top + 0.033), 0.033);

    // Floor objects.
    const int ball = b.object("red ball", "sphere", {0.80f, 0.12f, 0.10f}, mat_ball);
    b.sphere(ball, 0, {-0.85 + jit(0.04), 0.75 + jit(0.04), 0.13}, 0.13);
    const int cube = b.object("green cube", "box", {0.15f, 0.62f, 0.22f}, mat_cube);
    b.box(cube, 0, {-0.75 + jit(0.04), -0.70 + jit(0.04), 0.16}, {0.16, 0.16, 0.16}, 0.4 + jit(0.3));
    const int cone = b.object("yellow cone", "cone", {0.95f, 0.80f, 0.12f}, mat_cone);
    b.frustum(cone, 0, {1.0 + jit(0.04), -0.75 + jit(0.04), 0.0}, 0.40, 0.16, 0.0);
    const int obox = b.object("orange box", "box", {0.95f, 0.50f, 0.12f}, mat_box);
    b.box(obox, 0, {0.35 + jit(0.04), 0.88 + jit(0.03), 0.14}, {0.24, 0.16, 0.14}, 0.15 + jit(0.1));
    const int pillow = b.object("gray pillow", "capsule", {0.55f, 0.55f, 0.58f}, mat_pillow);
    {
        const double dy = jit(0.04);
        b.capsule(pillow, 0, {-0.25 + jit(0.04), -1.00 + dy, 0.09}, {0.35 + jit(0.04), -1.08 + dy, 0.09}, 0.09);
    }
    for (int id : {mug, glass, vase, book, tennis}) m_objects[size_t(id)].group_id = table;
    m_num_objects = int(m_objects.size());

    // Room surfaces last: their ids follow the objects in RoomFace order.
    b.object("floor", "plane", {0.70f, 0.55f, 0.38f}, mat_floor);
    b.object("wall", "plane", {0.80f, 0.78f, 0.72f}, mat_wall);
    b.object("wall", "plane", {0.74f, 0.80f, 0.78f}, mat_wall);
    b.object("wall", "plane", {0.80f, 0.76f, 0.70f}, mat_wall);
    b.object("wall", "plane", {0.76f, 0.76f, 0.82f}, mat_wall);
    b.object("ceiling", "plane", {0.92f, 0.92f, 0.90f}, mat_ceiling);

    // Bounds, bounding spheres and primitive ranges (prims were appended object by object).
    m_object_prims.assign(size_t(m_num_objects), {0, 0});
    m_object_spheres.assign(size_t(m_num_objects), {Vec3d{}, 0.0});
    for (int i = 0; i < m_num_objects; ++i) {
        auto& obj = m_objects[size_t(i)];
        Vec3d lo{1e30, 1e30, 1e30}, hi{-1e30, -1e30, -1e30};
        int first = -1, end = -1;
        for (size_t k = 0; k < m_prims.size(); ++k) {
            if (m_prims[k].instance_id != i) continue;
            if (first < 0) first = int(k);
            end = int(k) + 1;
            Vec3d plo, phi;
            primitive_bounds(m_prims[k], plo, phi);
            for (int a = 0; a < 3; ++a) {
                lo[a] = std::min(lo[a], plo[a]);
                hi[a] = std::max(hi[a], phi[a]);
            }
        }
        obj.bbox_min = lo;
        obj.bbox_max = hi;
        m_object_prims[size_t(i)] = {first, end};
        m_object_spheres[size_t(i)] = {(lo + hi) * 0.5, 0.5 * norm(hi - lo) + 1e-6};
    }
    const double lo_room[3] = {-kRoomHalf, -kRoomHalf, 0.0}, hi_room[3] = {kRoomHalf, kRoomHalf, kRoomHeight};
    for (int f = 0; f < num_faces; ++f) {
        auto& obj = m_objects[size_t(m_num_objects + f)];
        obj.room_surface = true;
        obj.bbox_min = {lo_room[0], lo_room[1], lo_room[2]};
        obj.bbox_max = {hi_room[0], hi_room[1], hi_room[2]};
        switch (f) {
            case face_floor: obj.bbox_max.z = 0; break;
            case face_ceiling: obj.bbox_min.z = kRoomHeight; break;
            case face_wall_xn: obj.bbox_max.x = -kRoomHalf; break;
            case face_wall_xp: obj.bbox_min.x = kRoomHalf; break;
            case face_wall_yn: obj.bbox_max.y = -kRoomHalf; break;
            case face_wall_yp: obj.bbox_min.y = kRoomHalf; break;
            default: break;
        }
    }
    m_materials = std::move(materials);
    m_table_centre = tc;
    m_table_cos = tcs;
    m_table_sin = tsn;
    m_focus = {tc.x, tc.y, 0.45};
}

SceneBounds ProceduralScene::bounds() const {
    SceneBounds sb;
    sb.center = {0, 0, 0.5 * kRoomHeight};
    sb.radius = kRoomHalf * 1.05;  // half the largest side, padded 5%
    return sb;
}

Vec3d ProceduralScene::light_direction() { return normalized(Vec3d{0.5, -0.35, 0.9}); }

std::optional<Hit> ProceduralScene::trace_objects(Vec3d o, Vec3d d, double t_max, int only_instance, bool any) const {
    Hit best;
    best.t = t_max;
    bool found = false;
    const int first = only_instance >= 0 ? only_instance : 0;
    const int end = only_instance >= 0 ? only_instance + 1 : m_num_objects;
    for (int i = first; i < end; ++i) {
        // Bounding-sphere cull: skip objects the ray misses or that start beyond the best hit.
        const auto& [c, r] = m_object_spheres[size_t(i)];
        const Vec3d oc = o - c;
        const double bb = dot(oc, d), cc = dot(oc, oc) - r * r;
        if (cc > 0 && (bb > 0 || bb * bb < cc)) continue;
        if (cc > 0 && -bb - std::sqrt(bb * bb - cc) > best.t) continue;
        const auto [pf, pe] = m_object_prims[size_t(i)];
        for (int k = pf; k < pe; ++k) {
            Vec3d n;
            const double t = hit_primitive(m_prims[size_t(k)], o, d, best.t, n);
            if (t > 0) {
                best.t = t;
                best.normal = n;
                best.instance_id = i;
                best.part_id = m_prims[size_t(k)].part_id;
                found = true;
                if (any) return best;
            }
        }
    }
    if (!found) return std::nullopt;
    best.position = o + d * best.t;
    if (dot(best.normal, d) > 0) best.normal = -best.normal;
    return best;
}

std::optional<Hit> ProceduralScene::trace(Vec3d origin, Vec3d dir, double t_max) const {
    const double len = norm(dir);
    if (!(len > 0)) return std::nullopt;
    const Vec3d d = dir / len;
    int face = 0;
    Vec3d n_room;
    const double t_room = hit_room(origin, d, face, n_room);
    auto hit = trace_objects(origin, d, std::min(t_max, t_room), -1, false);
    if (hit) return hit;
    // The room only encloses rays that start inside it.
    const bool inside = std::abs(origin.x) < kRoomHalf && std::abs(origin.y) < kRoomHalf && origin.z > 0 &&
                        origin.z < kRoomHeight;
    if (!inside || !(t_room > kTMin) || t_room >= t_max) return std::nullopt;
    Hit h;
    h.t = t_room;
    h.position = origin + d * t_room;
    h.normal = n_room;
    h.instance_id = m_num_objects + face;
    h.part_id = 0;
    return h;
}

std::optional<Hit> ProceduralScene::trace_instance(int instance_id, Vec3d origin, Vec3d dir, double t_max) const {
    if (instance_id < 0 || instance_id >= int(m_objects.size()))
        throw Error(Status::invalid_argument, fmt::format("ProceduralScene: no instance {}", instance_id));
    const double len = norm(dir);
    if (!(len > 0)) return std::nullopt;
    const Vec3d d = dir / len;
    if (instance_id < m_num_objects) return trace_objects(origin, d, t_max, instance_id, false);
    // A room surface alone: the room hit, kept only when it is that face.
    int face = 0;
    Vec3d n;
    const double t = hit_room(origin, d, face, n);
    if (m_num_objects + face != instance_id || !(t > kTMin) || t >= t_max) return std::nullopt;
    Hit h;
    h.t = t;
    h.position = origin + d * t;
    h.normal = n;
    h.instance_id = instance_id;
    return h;
}

Vec3f ProceduralScene::albedo(const Hit& hit) const {
    const int id = hit.instance_id;
    if (id < 0 || id >= int(m_objects.size())) return {0, 0, 0};
    const Vec3f base = m_objects[size_t(id)].color;
    const Vec3d p = hit.position;
    switch (m_materials[size_t(id)]) {
        case mat_table: {
            // Low-contrast grain along the table's long side; legs get vertical grain.
            const Vec3d q = p - m_table_centre;
            const double lx = m_table_cos * q.x + m_table_sin * q.y, ly = -m_table_sin * q.x + m_table_cos * q.y;
            const double g = hit.part_id == 0 ? std::sin(2 * kPi * ly / 0.11 + 1.5 * std::sin(2 * kPi * lx / 0.7))
                                              : std::sin(2 * kPi * p.z / 0.15);
            return scale(base, 1.0 + 0.07 * g);
        }
        case mat_floor: {
            // Planks 40 cm wide along x, per-plank tint, soft dark grooves, faint grain.
            const double w = 0.4;
            const double j = std::floor(p.y / w);
            const double f = p.y / w - j;  // position across the plank, [0, 1)
            const double tint = 0.9 + 0.2 * to_unit_double(splitmix64(uint64_t(int64_t(j) + 1000)));
            const double edge = std::min(f, 1 - f) * w;  // metres to the nearest groove
            const double groove = 1.0 - 0.25 * (1.0 - smoothstep(0.0, 0.02, edge));
            const double grain = 1.0 + 0.05 * std::sin(2 * kPi * p.x / 0.9 + 1.3 * j + 0.4 * std::sin(3 * p.x));
            return scale(base, tint * groove * grain);
        }
        case mat_wall: {
            // Gentle vertical gradient and a large soft pattern, different along each wall.
            const double u = (id == m_num_objects + face_wall_xn || id == m_num_objects + face_wall_xp) ? p.y : p.x;
            const double s = (0.85 + 0.15 * p.z / kRoomHeight) *
                             (1.0 + 0.06 * std::sin(2 * kPi * u / 1.3 + id) * std::sin(2 * kPi * p.z / 1.1));
            return scale(base, s);
        }
        case mat_book: {
            // Pale page block on the sides: the normal is horizontal there.
            if (std::abs(hit.normal.z) < 0.5) return {0.88f, 0.86f, 0.78f};
            return base;
        }
        case mat_ball: {
            // A soft lighter band around the equator so the sphere's rotation is visible.
            const double band = std::exp(-std::pow((p.z - 0.13) / 0.03, 2.0));
            return scale(base, 1.0 + 0.15 * band);
        }
        default: return base;
    }
}

Vec3f ProceduralScene::shade(const Hit& hit) const {
    const Vec3f a = albedo(hit);
    const Vec3d L = light_direction();
    double diffuse = std::max(0.0, dot(hit.normal, L));
    if (diffuse > 0) {
        // Hard shadows from the objects only (the room is lit as if through a skylight).
        const Vec3d o = hit.position + hit.normal * 1e-5;
        if (trace_objects(o, L, 1e30, -1, true)) diffuse = 0;
    }
    return scale(a, ambient + (1.0 - ambient) * diffuse);
}

namespace {

uint8_t to_u8(float v) { return uint8_t(std::lround(std::clamp(v, 0.0f, 1.0f) * 255.0f)); }

SynthGroundTruth empty_truth(int w, int h) {
    SynthGroundTruth t;
    t.depth = ImageF(w, h, 1, 0.0f);
    t.normal = ImageF(w, h, 3, 0.0f);
    t.instance = ImageT<int32_t>(w, h, 1, -1);
    t.part = ImageT<int32_t>(w, h, 1, -1);
    return t;
}

void store_truth(SynthGroundTruth& t, int x, int y, const Hit& h, double z_per_t) {
    t.depth.at(x, y, 0) = float(h.t * z_per_t);
    t.normal.at(x, y, 0) = float(h.normal.x);
    t.normal.at(x, y, 1) = float(h.normal.y);
    t.normal.at(x, y, 2) = float(h.normal.z);
    t.instance.at(x, y, 0) = h.instance_id;
    t.part.at(x, y, 0) = h.part_id;
}

}  // namespace

std::pair<Image8, SynthGroundTruth> ProceduralScene::render(const Camera& camera, int supersample, bool parallel) const {
    validate_camera(camera, "ProceduralScene::render");
    if (supersample < 1 || supersample > 8)
        throw Error(Status::invalid_argument, fmt::format("ProceduralScene::render: supersample {} not in [1, 8]", supersample));
    const int w = camera.width, h = camera.height, ss = supersample;
    Image8 rgb(w, h, 3);
    SynthGroundTruth truth = empty_truth(w, h);
    auto render_row = [&](size_t row, int) {
        const int y = int(row);
        for (int x = 0; x < w; ++x) {
            // Centre ray: ground truth. z-depth = t * (unit dir . forward) = t / |camera dir|.
            const Vec3d dc = camera.to_world_direction(camera.camera_direction(x + 0.5, y + 0.5));
            const double inv_len = 1.0 / norm(dc);
            const auto centre = trace(camera.position, dc);
            if (centre) store_truth(truth, x, y, *centre, inv_len);
            double acc[3] = {0, 0, 0};
            for (int sy = 0; sy < ss; ++sy)
                for (int sx = 0; sx < ss; ++sx) {
                    std::optional<Hit> hit;
                    if (ss % 2 == 1 && sx == ss / 2 && sy == ss / 2) {
                        hit = centre;
                    } else {
                        const double u = x + (sx + 0.5) / ss, v = y + (sy + 0.5) / ss;
                        hit = trace(camera.position, camera.to_world_direction(camera.camera_direction(u, v)));
                    }
                    if (!hit) continue;
                    const Vec3f c = shade(*hit);
                    acc[0] += c.x;
                    acc[1] += c.y;
                    acc[2] += c.z;
                }
            const double inv = 1.0 / (ss * ss);
            for (int c = 0; c < 3; ++c) rgb.at(x, y, c) = to_u8(float(acc[c] * inv));
        }
    };
    if (parallel) {
        parallel_for(size_t(h), render_row);
    } else {
        for (int y = 0; y < h; ++y) render_row(size_t(y), 0);
    }
    return {std::move(rgb), std::move(truth)};
}

Image8 ProceduralScene::render_rgb(const Camera& camera, int supersample) const { return render(camera, supersample).first; }

SynthGroundTruth ProceduralScene::render_truth(const Camera& camera, int only_instance) const {
    validate_camera(camera, "ProceduralScene::render_truth");
    if (only_instance >= int(m_objects.size()))
        throw Error(Status::invalid_argument, fmt::format("ProceduralScene::render_truth: no instance {}", only_instance));
    const int w = camera.width, h = camera.height;
    SynthGroundTruth truth = empty_truth(w, h);
    parallel_for(size_t(h), [&](size_t row, int) {
        const int y = int(row);
        for (int x = 0; x < w; ++x) {
            const Vec3d dc = camera.to_world_direction(camera.camera_direction(x + 0.5, y + 0.5));
            const auto hit = only_instance >= 0 ? trace_instance(only_instance, camera.position, dc)
                                                : trace(camera.position, dc);
            if (hit) store_truth(truth, x, y, *hit, 1.0 / norm(dc));
        }
    });
    return truth;
}

// ---- mask outline ------------------------------------------------------------------------------

std::vector<std::pair<float, float>> trace_mask_outline(const ImageT<uint8_t>& mask) {
    const int w = mask.width, h = mask.height;
    auto inside = [&](int x, int y) { return x >= 0 && y >= 0 && x < w && y < h && mask.at(x, y, 0) != 0; };
    // Label 8-connected components; pick the largest (first in raster order on ties).
    std::vector<int> comp(size_t(w) * h, -1);
    std::vector<int> sizes, starts;
    std::vector<int> stack;
    for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x) {
            if (!inside(x, y) || comp[size_t(y) * w + x] >= 0) continue;
            const int c = int(sizes.size());
            sizes.push_back(0);
            starts.push_back(y * w + x);
            stack.assign(1, y * w + x);
            comp[size_t(y) * w + x] = c;
            while (!stack.empty()) {
                const int i = stack.back();
                stack.pop_back();
                ++sizes[size_t(c)];
                const int px = i % w, py = i / w;
                for (int dy = -1; dy <= 1; ++dy)
                    for (int dx = -1; dx <= 1; ++dx) {
                        const int qx = px + dx, qy = py + dy;
                        if (inside(qx, qy) && comp[size_t(qy) * w + qx] < 0) {
                            comp[size_t(qy) * w + qx] = c;
                            stack.push_back(qy * w + qx);
                        }
                    }
            }
        }
    if (sizes.empty()) return {};
    const int best = int(std::max_element(sizes.begin(), sizes.end()) - sizes.begin());
    auto in_comp = [&](int x, int y) { return x >= 0 && y >= 0 && x < w && y < h && comp[size_t(y) * w + x] == best; };

    // Moore neighbour tracing, clockwise on screen (y down). The start is the component's
    // raster-first pixel, so its west neighbour is outside: begin the scan there.
    static const int dxs[8] = {1, 1, 0, -1, -1, -1, 0, 1};
    static const int dys[8] = {0, 1, 1, 1, 0, -1, -1, -1};
    auto dir_of = [&](int dx, int dy) {
        for (int k = 0; k < 8; ++k)
            if (dxs[k] == dx && dys[k] == dy) return k;
        return 0;
    };
    const int sx = starts[size_t(best)] % w, sy = starts[size_t(best)] / w;
    std::vector<std::pair<int, int>> pts{{sx, sy}};
    int px = sx, py = sy, back = 4;  // back: direction from the current pixel to the last outside one
    auto step = [&](int& x, int& y, int& bdir) {
        for (int k = 1; k <= 8; ++k) {
            const int d = (bdir + k) % 8;
            const int qx = x + dxs[d], qy = y + dys[d];
            if (in_comp(qx, qy)) {
                const int pd = (bdir + k - 1) % 8;  // last outside neighbour checked
                const int bx = x + dxs[pd], by = y + dys[pd];
                x = qx;
                y = qy;
                bdir = dir_of(bx - x, by - y);
                return true;
            }
        }
        return false;  // isolated pixel
    };
    if (!step(px, py, back)) return {{float(sx), float(sy)}};
    const int fx = px, fy = py, fback = back;  // the first state after the start: on the cycle
    const size_t guard = 8 * size_t(w) * h + 16;
    for (size_t it = 0; it < guard; ++it) {
        pts.emplace_back(px, py);
        step(px, py, back);
        if (px == fx && py == fy && back == fback) break;
    }
    // The loop ends by re-entering the first state, so the last point is the start again.
    if (pts.size() > 1 && pts.back() == pts.front()) pts.pop_back();
    // Merge collinear runs (same step direction).
    std::vector<std::pair<float, float>> out;
    const size_t n = pts.size();
    for (size_t i = 0; i < n; ++i) {
        const auto& prev = pts[(i + n - 1) % n];
        const auto& cur = pts[i];
        const auto& next = pts[(i + 1) % n];
        const int ax = cur.first - prev.first, ay = cur.second - prev.second;
        const int bx = next.first - cur.first, by = next.second - cur.second;
        if (n > 2 && ax == bx && ay == by) continue;
        out.emplace_back(float(cur.first), float(cur.second));
    }
    return out;
}

}  // namespace langsvr::synth
