// SPDX-License-Identifier: Apache-2.0
/// @file image.h
/// @brief Interleaved images (row-major, channels innermost) and their file formats.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace langsvr {

/// Interleaved image with `channels` values per pixel, row-major, top row first.
template <class T>
struct ImageT {
    int width = 0;
    int height = 0;
    int channels = 0;
    std::vector<T> data;

    ImageT() = default;
    ImageT(int w, int h, int c, T fill = T{}) : width(w), height(h), channels(c), data(size_t(w) * h * c, fill) {}
    size_t num_pixels() const { return size_t(width) * height; }
    T& at(int x, int y, int c) { return data[(size_t(y) * width + x) * channels + c]; }
    const T& at(int x, int y, int c) const { return data[(size_t(y) * width + x) * channels + c]; }
    bool empty() const { return data.empty(); }
};

using Image8 = ImageT<uint8_t>;   ///< 8-bit images, the storage format of training photos
using ImageF = ImageT<float>;     ///< float images: renders, depth, features

/// Reads a PNG or JPEG (any bit depth the decoder supports) as 8-bit. Throws Error naming the file.
Image8 read_image8(const std::string& path);
/// Reads a PNG, JPEG or EXR as float. 8-bit values map to [0,1]; 16-bit PNG values keep their
/// integer value (so a 16-bit depth PNG gives millimetres or whatever unit it was written in).
ImageF read_image_float(const std::string& path);
/// read_image8 on an encoded file held in memory; `source` names it in error messages.
Image8 decode_image8(const uint8_t* data, size_t size, const std::string& source);
/// read_image_float on an encoded file held in memory; `source` names it in error messages.
ImageF decode_image_float(const uint8_t* data, size_t size, const std::string& source);
/// An 8-bit image (1 to 4 channels) encoded as PNG in memory; `what` names it in errors.
std::vector<uint8_t> encode_png(const Image8& image, const std::string& what = "image");
/// An 8-bit image (1 or 3 channels) encoded as baseline JPEG, quality 1..100, in memory.
std::vector<uint8_t> encode_jpeg(const Image8& image, int quality = 90, const std::string& what = "image");
/// Writes an 8-bit PNG (1, 3 or 4 channels) through a temporary file and a rename.
void write_png(const std::string& path, const Image8& image);
/// Writes a float image as an OpenEXR file (any channel count; 1 -> "Y", 3 -> "R,G,B",
/// otherwise "c000".."cNNN"), through a temporary file and a rename.
void write_exr(const std::string& path, const ImageF& image);

/// Float [0,1] -> 8-bit with rounding and clamping.
Image8 to_image8(const ImageF& image);
/// 8-bit -> float [0,1].
ImageF to_image_float(const Image8& image);
/// Area-averaging resize (exact box filter for any ratio), for downscaling training images.
Image8 resize_area(const Image8& image, int new_width, int new_height);
/// The same on float images, e.g. a supersampled render brought back to the view's size.
ImageF resize_area(const ImageF& image, int new_width, int new_height);
/// A one-channel map as a false-colour RGB image (dark blue -> cyan -> yellow -> red) for
/// values in [lo, hi] (clamped): relevancy, confidence, depth.
Image8 colorize(const ImageF& values, float lo, float hi);
/// `heat` (one channel, [0,1]) colorized and blended over `base` (RGB) with opacity
/// `max_opacity * heat`, so low values leave the photo visible.
Image8 overlay_heat(const Image8& base, const ImageF& heat, float max_opacity = 0.7f);
/// Composites RGBA onto a constant background colour; returns RGB.
Image8 composite_rgba(const Image8& rgba, float background);

}  // namespace langsvr
