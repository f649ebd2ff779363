// SPDX-License-Identifier: Apache-2.0
// libFuzzer target: LERF-OVS label JSON (parse_ovs_label), then the ground truth masks of small
// frames (frame_categories, fill_polygon) from what was parsed.
#include <cstdint>
#include <string>

#include "fuzz_common.h"
#include "langsvr/query/ovs_labels.h"

using namespace langsvr;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    const char* source = "fuzz-input.json";
    const std::string text(reinterpret_cast<const char*>(data), size);
    query::OvsFrame frame;
    if (!fuzz::parses(source, {Status::format_error}, [&] { frame = query::parse_ovs_label(text, source); })) return 0;
    fuzz::touch(frame.objects.size() + frame.name.size());
    // Masks cost width x height per category: rasterize only frames small enough to stay fast.
    // Whatever parse_ovs_label accepted must rasterize without an error.
    if ((long long)frame.width * frame.height <= 64 * 64 && frame.objects.size() <= 64)
        for (const query::OvsCategory& c : query::frame_categories(frame)) fuzz::touch(c.mask.data.size() + c.boxes.size());
    return 0;
}
