// SPDX-License-Identifier: Apache-2.0
// libFuzzer target: the PNG, JPEG and EXR decoders behind read_image8 / read_image_float,
// fed from memory (decode_image8, decode_image_float).
#include <cstdint>

#include "fuzz_common.h"
#include "langsvr/image.h"

using namespace langsvr;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    const char* source = "fuzz-input.img";
    const std::initializer_list<Status> allowed = {Status::format_error, Status::unsupported};
    auto check = [](const auto& img) {
        if (img.data.size() != img.num_pixels() * size_t(img.channels)) fuzz::bug("decoded image size disagrees with its data");
        fuzz::touch(img.data.size());
    };
    fuzz::parses(source, allowed, [&] { check(decode_image_float(data, size, source)); });
    const bool exr = size >= 4 && data[0] == 0x76 && data[1] == 0x2F && data[2] == 0x31 && data[3] == 0x01;
    if (!exr) fuzz::parses(source, allowed, [&] { check(decode_image8(data, size, source)); });
    return 0;
}
