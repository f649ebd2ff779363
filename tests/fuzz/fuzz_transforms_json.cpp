// SPDX-License-Identifier: Apache-2.0
// libFuzzer target: transforms*.json text (parse_transforms_json), no image files involved.
#include <cmath>
#include <cstdint>
#include <string>

#include "fuzz_common.h"
#include "langsvr/io/transforms_json.h"

using namespace langsvr;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    const char* source = "fuzz-input/transforms.json";
    const std::string text(reinterpret_cast<const char*>(data), size);
    TransformsFile file;
    if (!fuzz::parses(source, {Status::format_error, Status::unsupported},
                      [&] { file = parse_transforms_json(text, source); }))
        return 0;
    if (file.frames.empty()) fuzz::bug("a parsed transforms file has no frames");
    for (const TransformsFrame& f : file.frames) {
        // What the loader relies on: a focal length of one kind, finite pose values.
        if (!f.fl_x && !f.camera_angle_x) fuzz::bug("a parsed frame has no focal length");
        for (double v : f.pose.rotation)
            if (!std::isfinite(v)) fuzz::bug("a parsed pose is not finite");
        fuzz::touch(f.file_path.size() + size_t(f.width) + size_t(f.height));
    }
    return 0;
}
