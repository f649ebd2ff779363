// SPDX-License-Identifier: Apache-2.0
/// @file files.h
/// @brief Crash-safe file writing and whole-file reading with clear errors.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace langsvr {

/// Writes through `write_to(temp_path)` into a temporary file beside `path`, flushes it to disk,
/// then renames it over `path`. A crash or an exception never leaves a half-written `path`; on
/// failure the temporary file is removed and Error(io_error) names `path`. A process killed
/// mid-write (SIGKILL, power loss) leaves its temporary file, named `path.tmp-PID-XXXXXXXX`,
/// which nothing reads; remove_stale_temp_files clears such leftovers.
void write_file_atomically(const std::string& path, const std::function<void(const std::string& temp_path)>& write_to);
/// Same, for an in-memory buffer.
void write_file_atomically(const std::string& path, const void* data, size_t size);
/// Removes the temporary files `path.tmp-PID-XXXXXXXX` that write_file_atomically(path) left
/// behind in processes that no longer run (killed mid-write). Files of live processes, of this
/// one, and every other name are kept. Returns how many were removed; never throws.
size_t remove_stale_temp_files(const std::string& path);
/// Reads a whole file; Error(io_error) naming the file if it cannot be read.
std::vector<uint8_t> read_file_bytes(const std::string& path);
std::string read_file_text(const std::string& path);
/// The extension of `path` with its dot, lower-cased ("scene.GLB" -> ".glb"; "" if none): what
/// format choices by file name compare against.
std::string lower_extension(const std::string& path);

}  // namespace langsvr
