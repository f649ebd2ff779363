// SPDX-License-Identifier: Apache-2.0
// libFuzzer target: the .lsvr reader (decode_scene).
//
// Every section carries a CRC-32, so almost every mutation of a real file stops at a checksum
// check. Each input is therefore decoded twice: as it is (the checksum, size and bounds checks)
// and with its header size and checksums recomputed, which lets the mutations reach the checks
// behind them (JSON sections, dtypes and counts, the grid, the codec, the cameras). A scene that
// decodes must encode again, and that file must decode.
#include <cstdint>
#include <cstring>
#include <vector>

#include "fuzz_common.h"
#include "langsvr/io/lsvr_file.h"
#include "langsvr/langsvr_format.h"
#include "langsvr/util/checksum.h"

using namespace langsvr;

namespace {

const char kSource[] = "fuzz-input.lsvr";

// The input with file_size and every checksum the header and table reach made to match; empty
// when the input does not start like a .lsvr file.
std::vector<uint8_t> with_checksums_fixed(const uint8_t* data, size_t size) {
    if (size < LANGSVR_FORMAT_HEADER_SIZE || std::memcmp(data, LANGSVR_FORMAT_MAGIC, LANGSVR_FORMAT_MAGIC_SIZE) != 0) return {};
    std::vector<uint8_t> b(data, data + size);
    LangsvrFileHeader h;
    std::memcpy(&h, b.data(), sizeof h);
    h.file_size = size;
    if (h.table_offset >= LANGSVR_FORMAT_HEADER_SIZE && h.table_offset <= size &&
        h.section_count <= (size - h.table_offset) / LANGSVR_FORMAT_ENTRY_SIZE) {
        uint8_t* table = b.data() + h.table_offset;
        for (uint32_t i = 0; i < h.section_count; ++i) {
            LangsvrSectionEntry e;
            std::memcpy(&e, table + size_t(i) * LANGSVR_FORMAT_ENTRY_SIZE, sizeof e);
            if (e.offset <= size && e.size <= size - e.offset) {
                e.crc32 = crc32(b.data() + e.offset, size_t(e.size));
                std::memcpy(table + size_t(i) * LANGSVR_FORMAT_ENTRY_SIZE, &e, sizeof e);
            }
        }
        h.table_crc32 = crc32(table, size_t(h.section_count) * LANGSVR_FORMAT_ENTRY_SIZE);
    }
    h.header_crc32 = 0;
    h.header_crc32 = crc32(&h, sizeof h);
    std::memcpy(b.data(), &h, sizeof h);
    return b;
}

void decode_and_reencode(const uint8_t* data, size_t size) {
    Scene scene;
    if (!fuzz::parses(kSource, {Status::format_error, Status::version_mismatch},
                      [&] { scene = decode_scene(data, size, kSource); }))
        return;
    fuzz::touch(scene.voxels.grid.num_voxels() + scene.cameras.size() + (scene.language ? 1 : 0));
    // What the reader accepted, the writer must store, and the reader read back.
    std::vector<uint8_t> again;
    try {
        again = encode_scene(scene);
    } catch (const Error& e) {
        std::fprintf(stderr, "fuzz: a decoded scene does not encode: %s\n", e.what());
        fuzz::bug("encode_scene refused a scene decode_scene accepted");
    }
    const Scene back = decode_scene(again.data(), again.size(), kSource);  // any Error here is a bug
    if (back.voxels.grid.num_voxels() != scene.voxels.grid.num_voxels() || back.cameras.size() != scene.cameras.size())
        fuzz::bug("the re-encoded scene differs");
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    decode_and_reencode(data, size);
    const std::vector<uint8_t> fixed = with_checksums_fixed(data, size);
    if (!fixed.empty() && std::memcmp(fixed.data(), data, size) != 0) decode_and_reencode(fixed.data(), fixed.size());
    return 0;
}
