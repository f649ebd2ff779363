// SPDX-License-Identifier: Apache-2.0
/// @file lsvr_file.h
/// @brief Reading and writing `.lsvr` scene files (format 1.0, docs/lsvr-format.md; the byte
/// layout is in langsvr/langsvr_format.h).
///
/// Writing stores every array of the Scene bit for bit, so decode_scene(encode_scene(s)) equals s
/// exactly and encode_scene(decode_scene(bytes)) reproduces a file this library wrote byte for
/// byte. It throws Error(invalid_argument) for a scene that cannot be stored faithfully
/// (non-finite extents, cameras or codec values, metadata that JSON cannot hold), Error(internal)
/// if the scene's arrays disagree (Scene::check_invariants), and Error(io_error) naming the path
/// if the file cannot be written.
///
/// Reading validates the whole file before building the scene: magic, version, header and table
/// checksums, file size, section bounds, alignment and overlap, every section's checksum, dtypes
/// and counts, the JSON sections, the grid and finally Scene::check_invariants. Any problem is an
/// Error(format_error), or Error(version_mismatch) for another major version, whose message
/// starts with the file name and names the problem. A corrupt file never crashes the reader,
/// never makes it read out of bounds, and no allocation exceeds a small multiple of the file size.
/// Sections with unknown tags are checked (bounds, checksum) and skipped; files of a newer minor
/// version are read.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "langsvr/scene.h"

namespace langsvr {

/// The whole `.lsvr` file of `scene`, in memory.
std::vector<uint8_t> encode_scene(const Scene& scene);

/// Parses a `.lsvr` file held in memory; `source` names it in error messages.
Scene decode_scene(const uint8_t* data, size_t size, const std::string& source);

/// Writes `scene` to `path` through write_file_atomically: on failure an existing file is left as
/// it was and no temporary file remains. Streams the arrays, so no second copy is made in memory.
void write_scene_file(const std::string& path, const Scene& scene);

/// Reads and validates a `.lsvr` file. Error(io_error) if it cannot be read.
Scene read_scene_file(const std::string& path);

/// One entry of a file's section table.
struct LsvrSectionInfo {
    std::string tag;
    uint32_t dtype = 0;   ///< LANGSVR_DTYPE_*
    uint64_t offset = 0;  ///< byte offset of the data in the file
    uint64_t size = 0;    ///< bytes
    uint64_t count = 0;   ///< elements
    uint32_t crc32 = 0;
};

/// The section table of a `.lsvr` file, in table order, after checking the header, the table
/// checksum and each entry's bounds. Reads only the header and the table, so the sections'
/// own checksums are not verified (read_scene_file does that). Errors as for read_scene_file.
std::vector<LsvrSectionInfo> list_sections(const std::string& path);

/// Readable name of a LANGSVR_DTYPE_* code ("u8", "f32", "json", ...; "dtype 9" if unknown).
std::string lsvr_dtype_name(uint32_t dtype);

}  // namespace langsvr
