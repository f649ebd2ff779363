// SPDX-License-Identifier: Apache-2.0
// libFuzzer target: COLMAP text models. Each input is parsed as cameras.txt, images.txt and
// points3D.txt (the seeds hold one kind each); parsed cameras are converted to pinholes.
#include <cstdint>
#include <map>
#include <string>

#include "fuzz_colmap_common.h"
#include "langsvr/io/colmap.h"

using namespace langsvr;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    const char* source = "fuzz-input/sparse/0/model.txt";
    const std::string text(reinterpret_cast<const char*>(data), size);
    const std::initializer_list<Status> allowed = {Status::format_error, Status::unsupported};
    std::map<int, ColmapCamera> cameras;
    if (fuzz::parses(source, allowed, [&] { cameras = parse_colmap_cameras_txt(text, source); })) fuzz::convert_cameras(cameras, source, allowed);
    fuzz::parses(source, allowed, [&] { fuzz::touch(parse_colmap_images_txt(text, source).size()); });
    fuzz::parses(source, allowed, [&] { fuzz::touch(size_t(parse_colmap_points3d_txt(text, source))); });
    return 0;
}
