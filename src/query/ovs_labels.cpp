// SPDX-License-Identifier: Apache-2.0
// LERF-OVS label files: a strict reader, polygon rasterization and per-category ground truth.
#include "langsvr/query/ovs_labels.h"

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <map>

#include "langsvr/common.h"
#include "langsvr/util/files.h"

namespace langsvr::query {

using nlohmann::json;

namespace {

[[noreturn]] void fail(const std::string& where, const std::string& what) {
    throw Error(Status::format_error, fmt::format("{}: {}", where, what));
}

const json& member(const json& obj, const char* key, const std::string& where) {
    const auto it = obj.find(key);
    if (it == obj.end()) fail(where, fmt::format("missing '{}'", key));
    return *it;
}

// A finite coordinate within kOvsMaxCoordinate.
double coordinate(const json& v, const std::string& where) {
    if (!v.is_number()) fail(where, fmt::format("expected a number, got {}", v.type_name()));
    const double d = v.get<double>();
    if (!std::isfinite(d) || std::abs(d) > kOvsMaxCoordinate)
        fail(where, fmt::format("coordinate {} is not finite or beyond {}", d, kOvsMaxCoordinate));
    return d;
}

// The float nearest to d whose truncation toward zero equals d's (see OvsObject::polygon).
float float_keeping_trunc(double d) {
    float f = float(d);
    if (std::trunc(double(f)) != std::trunc(d)) f = std::nextafter(f, 0.0f);
    return f;
}

int image_side(const json& info, const char* key, const std::string& where) {
    const json& v = member(info, key, where);
    const std::string field = fmt::format("{}.{}", where, key);
    if (!v.is_number()) fail(field, fmt::format("expected an integer, got {}", v.type_name()));
    const double d = v.get<double>();
    if (!std::isfinite(d) || d != std::floor(d) || d < 1 || d > kOvsMaxSide)
        fail(field, fmt::format("{} is not an image size in [1, {}]", d, kOvsMaxSide));
    return int(d);
}

void check_frame_size(const char* fn, int width, int height) {
    if (width < 1 || height < 1 || (long long)width * height > kOvsMaxPixels)
        throw Error(Status::invalid_argument,
                    fmt::format("{}: image size {}x{} is empty or above {} pixels", fn, width, height, kOvsMaxPixels));
}

// num / den rounded to the nearest integer (den > 0); `tie_up` picks the upper neighbour on ties.
long long round_div(long long num, long long den, bool tie_up) {
    long long q = num / den, r = num % den;
    if (r < 0) --q, r += den;  // floor division
    if (2 * r > den || (2 * r == den && tie_up)) ++q;
    return q;
}

struct Pt {
    long long x, y;
};

// 8-connected line from a to b: one pixel per step of the major axis, the minor coordinate
// rounded to nearest. Exact halves: on a shallow edge y rounds towards the y of the endpoint with
// the smaller x, on a steep edge x rounds down. These tie rules were chosen because they reproduce
// cv2.fillPoly (checked black-box on random polygons inside the image). Both orientations of an
// edge give the same pixels.
void draw_edge(Pt a, Pt b, ImageT<uint8_t>& mask) {
    const long long w = mask.width, h = mask.height;
    auto set = [&](long long x, long long y) {
        if (x >= 0 && x < w && y >= 0 && y < h) mask.at(int(x), int(y), 0) = 1;
    };
    if (std::abs(b.x - a.x) >= std::abs(b.y - a.y)) {
        if (b.x < a.x || (b.x == a.x && b.y < a.y)) std::swap(a, b);
        const long long dx = b.x - a.x, dy = b.y - a.y;
        if (dx == 0) {
            set(a.x, a.y);
            return;
        }
        // Only the columns inside the image can set pixels. A tie rounds towards a.y.
        for (long long x = std::max(a.x, 0LL); x <= std::min(b.x, w - 1); ++x)
            set(x, a.y + round_div((x - a.x) * dy, dx, dy < 0));
    } else {
        if (b.y < a.y) std::swap(a, b);
        const long long dx = b.x - a.x, dy = b.y - a.y;
        for (long long y = std::max(a.y, 0LL); y <= std::min(b.y, h - 1); ++y)
            set(a.x + round_div((y - a.y) * dx, dy, false), y);
    }
}

}  // namespace

ImageT<uint8_t> fill_polygon(const std::vector<std::pair<float, float>>& polygon, int width, int height) {
    check_frame_size("fill_polygon", width, height);
    ImageT<uint8_t> mask(width, height, 1);
    if (polygon.empty()) return mask;
    std::vector<Pt> pts;
    pts.reserve(polygon.size());
    long long ymin = 0, ymax = 0;
    for (size_t k = 0; k < polygon.size(); ++k) {
        const auto [fx, fy] = polygon[k];
        if (!std::isfinite(fx) || !std::isfinite(fy) || std::abs(fx) > kOvsMaxCoordinate ||
            std::abs(fy) > kOvsMaxCoordinate)
            throw Error(Status::invalid_argument,
                        fmt::format("fill_polygon: point {} ({}, {}) is not finite or beyond {}", k, fx, fy,
                                    kOvsMaxCoordinate));
        // Truncation toward zero, like numpy's astype(int32).
        const Pt p{(long long)std::trunc(fx), (long long)std::trunc(fy)};
        ymin = k == 0 ? p.y : std::min(ymin, p.y);
        ymax = k == 0 ? p.y : std::max(ymax, p.y);
        pts.push_back(p);
    }
    const size_t n = pts.size();

    // Interior, even-odd: crossings of each row with the non-horizontal edges, half-open in y so a
    // vertex shared by two edges is counted once; spans include pixels exactly on a crossing.
    std::vector<double> xs;
    for (long long y = std::max(ymin, 0LL); y <= std::min(ymax, (long long)height - 1); ++y) {
        xs.clear();
        for (size_t k = 0; k < n; ++k) {
            const Pt a = pts[k], b = pts[(k + 1) % n];
            if ((a.y <= y && y < b.y) || (b.y <= y && y < a.y))
                // Exact integer products (|coords| <= 1e7), one rounding in the division.
                xs.push_back(double(a.x) + double((y - a.y) * (b.x - a.x)) / double(b.y - a.y));
        }
        std::sort(xs.begin(), xs.end());
        for (size_t k = 0; k + 1 < xs.size(); k += 2) {
            const long long x0 = std::max((long long)std::ceil(xs[k]), 0LL);
            const long long x1 = std::min((long long)std::floor(xs[k + 1]), (long long)width - 1);
            for (long long x = x0; x <= x1; ++x) mask.at(int(x), int(y), 0) = 1;
        }
    }
    // Boundary: every edge, including the closing one (a single point draws itself).
    for (size_t k = 0; k < n; ++k) draw_edge(pts[k], pts[(k + 1) % n], mask);
    return mask;
}

OvsFrame read_ovs_label(const std::string& path) { return parse_ovs_label(read_file_text(path), path); }

OvsFrame parse_ovs_label(const std::string& text, const std::string& path) {
    json doc;
    try {
        doc = json::parse(text);
    } catch (const json::exception& e) {
        fail(path, fmt::format("invalid JSON: {}", e.what()));
    }
    if (!doc.is_object()) fail(path, "expected a JSON object at the top level");

    OvsFrame frame;
    const json& info = member(doc, "info", path);
    const std::string info_where = fmt::format("{}: info", path);
    if (!info.is_object()) fail(info_where, fmt::format("expected an object, got {}", info.type_name()));
    const json& name = member(info, "name", info_where);
    if (!name.is_string()) fail(info_where + ".name", fmt::format("expected a string, got {}", name.type_name()));
    frame.name = name.get<std::string>();
    frame.width = image_side(info, "width", info_where);
    frame.height = image_side(info, "height", info_where);
    if ((long long)frame.width * frame.height > kOvsMaxPixels)
        fail(info_where, fmt::format("image size {}x{} is above {} pixels", frame.width, frame.height, kOvsMaxPixels));

    const json& objects = member(doc, "objects", path);
    if (!objects.is_array()) fail(path + ": objects", fmt::format("expected an array, got {}", objects.type_name()));
    frame.objects.reserve(objects.size());
    for (size_t i = 0; i < objects.size(); ++i) {
        const json& o = objects[i];
        const std::string where = fmt::format("{}: objects[{}]", path, i);
        if (!o.is_object()) fail(where, fmt::format("expected an object, got {}", o.type_name()));
        OvsObject obj;

        const json& category = member(o, "category", where);
        if (!category.is_string() || category.get_ref<const std::string&>().empty())
            fail(where + ".category", "expected a non-empty string");
        obj.category = category.get<std::string>();

        const json& bbox = member(o, "bbox", where);
        if (!bbox.is_array() || bbox.size() != 4)
            fail(where + ".bbox", "expected an array of 4 numbers [x1, y1, x2, y2]");
        double b[4];
        for (int k = 0; k < 4; ++k) b[k] = coordinate(bbox[size_t(k)], fmt::format("{}.bbox[{}]", where, k));
        // Inclusive integer box holding exactly the pixels p with min <= p <= max.
        obj.box.x0 = int(std::ceil(std::min(b[0], b[2])));
        obj.box.x1 = int(std::floor(std::max(b[0], b[2])));
        obj.box.y0 = int(std::ceil(std::min(b[1], b[3])));
        obj.box.y1 = int(std::floor(std::max(b[1], b[3])));

        const json& seg = member(o, "segmentation", where);
        if (!seg.is_array())
            fail(where + ".segmentation", fmt::format("expected an array of [x, y], got {}", seg.type_name()));
        obj.polygon.reserve(seg.size());
        for (size_t k = 0; k < seg.size(); ++k) {
            const json& p = seg[k];
            const std::string pw = fmt::format("{}.segmentation[{}]", where, k);
            if (!p.is_array() || p.size() != 2) fail(pw, "expected a point [x, y]");
            obj.polygon.emplace_back(float_keeping_trunc(coordinate(p[0], pw + "[0]")),
                                     float_keeping_trunc(coordinate(p[1], pw + "[1]")));
        }
        frame.objects.push_back(std::move(obj));
    }
    return frame;
}

std::vector<OvsCategory> frame_categories(const OvsFrame& frame) {
    check_frame_size("frame_categories", frame.width, frame.height);
    std::vector<OvsCategory> out;
    std::map<std::string, size_t> index;
    for (const OvsObject& obj : frame.objects) {
        auto [it, inserted] = index.emplace(obj.category, out.size());
        if (inserted) out.push_back({obj.category, ImageT<uint8_t>(frame.width, frame.height, 1), {}});
        OvsCategory& cat = out[it->second];
        const ImageT<uint8_t> m = fill_polygon(obj.polygon, frame.width, frame.height);
        for (size_t p = 0; p < m.data.size(); ++p) cat.mask.data[p] |= m.data[p];
        cat.boxes.push_back(obj.box);
    }
    return out;
}

}  // namespace langsvr::query
