// SPDX-License-Identifier: Apache-2.0
/// @file ovs_labels.h
/// @brief LERF-OVS (and GAGS Mip-NeRF360-OVS) label files: reading, polygon rasterization and the
///        per-category ground truth of a frame (langsplat-protocol.md §4.1).
///
/// Label JSON (LabelMe-derived), fields used:
///   { "info": { "name": "frame_00041.jpg", "width": W, "height": H },
///     "objects": [ { "category": "...", "bbox": [x1, y1, x2, y2], "segmentation": [[x, y], ...] }, ... ] }
/// Other fields are ignored. read_ovs_label throws Error(Status::io_error) when the file cannot be
/// read and Error(Status::format_error) naming the file and the field for anything malformed:
/// invalid JSON, missing fields, wrong types, non-finite or out-of-range numbers, absurd sizes.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "langsvr/image.h"
#include "langsvr/query/relevancy.h"

namespace langsvr::query {

/// Largest accepted info.width / info.height.
inline constexpr int kOvsMaxSide = 65535;
/// Largest accepted info.width * info.height (64 Mpixel; LERF-OVS frames are about 1 Mpixel).
inline constexpr long long kOvsMaxPixels = 1LL << 26;
/// Largest accepted |coordinate| of a bbox or polygon point (pixels); keeps integer math exact.
inline constexpr double kOvsMaxCoordinate = 1e7;

/// One annotated object.
struct OvsObject {
    std::string category;  ///< the query string, exactly as written
    /// Inclusive pixel box of the bbox: x0 = ceil(min(x1, x2)), x1 = floor(max(x1, x2)), same for y.
    /// For integer bboxes this is min/max; for fractional ones it holds exactly the integer pixel
    /// positions p with min <= p <= max, i.e. the reference's float comparison.
    Box2i box;
    /// (x, y) points as written, may be empty. Each double is rounded to float, and nudged one float
    /// towards zero where rounding crossed an integer (123.99999999 -> 123.99999f, not 124.0f), so
    /// truncation gives the same integer as the reference's float64 -> int32 cast.
    std::vector<std::pair<float, float>> polygon;
};

/// One label file.
struct OvsFrame {
    std::string name;  ///< info.name, e.g. "frame_00041.jpg"
    int width = 0, height = 0;
    std::vector<OvsObject> objects;  ///< file order; may be empty
};

/// Reads one label file (see the file comment for the schema and errors).
OvsFrame read_ovs_label(const std::string& path);
/// Parses label JSON held in memory; `source` (a path or a name) starts every error message.
/// Throws only format_error.
OvsFrame parse_ovs_label(const std::string& text, const std::string& source);

/// cv2.fillPoly rasterization of one polygon into a width x height x 1 mask (values 0/1).
/// Vertices are truncated toward zero to int (numpy astype(int32)). A pixel (x, y) is set iff its
/// integer position lies inside the polygon by the even-odd rule (crossings of row y with the
/// non-horizontal edges, half-open in y; pixels exactly on a crossing count as inside), or on an
/// edge's 8-connected line: one pixel per step of the major axis, the minor coordinate rounded to
/// nearest, exact halves rounding towards the smaller-x endpoint's y on shallow edges
/// (|dx| >= |dy|) and towards the smaller x on steep ones. So interior and boundary are filled: an
/// axis-aligned rectangle with corners (x0, y0), (x1, y1) fills (x1 - x0 + 1)(y1 - y0 + 1) pixels.
/// For polygons whose vertices lie inside the image this equals cv2.fillPoly (OpenCV 4.6, checked
/// black-box on random simple and self-intersecting polygons). Outside vertices: the unclipped
/// polygon is rasterized and the result clipped, whereas OpenCV clips the edges first, so pixels
/// along edges that cross the border may differ. One or two points draw a dot or a line; no
/// points give an empty mask.
/// Throws invalid_argument for width/height < 1, more than kOvsMaxPixels pixels, or a point that
/// is non-finite or beyond kOvsMaxCoordinate.
ImageT<uint8_t> fill_polygon(const std::vector<std::pair<float, float>>& polygon, int width, int height);

/// Ground truth of one category in one frame.
struct OvsCategory {
    std::string category;
    ImageT<uint8_t> mask;      ///< union (OR) of the polygons of all its objects, frame size, 0/1
    std::vector<Box2i> boxes;  ///< the boxes of all its objects, file order
};

/// The queries of a frame: one entry per distinct category (exact, case-sensitive string match), in
/// order of first appearance in the file. Throws invalid_argument for a frame with a bad size.
std::vector<OvsCategory> frame_categories(const OvsFrame& frame);

}  // namespace langsvr::query
