// SPDX-License-Identifier: Apache-2.0
#include "langsvr/util/files.h"

#include <fmt/format.h>

#include <cctype>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fcntl.h>
#include <filesystem>
#include <fstream>
#include <random>
#include <unistd.h>

#include "langsvr/common.h"

namespace langsvr {

namespace {

std::string temp_path_for(const std::string& path) {
    static thread_local std::mt19937_64 rng{std::random_device{}()};
    return fmt::format("{}.tmp-{}-{:08x}", path, ::getpid(), uint32_t(rng()));
}

void fsync_path(const std::string& path) {
    const int fd = ::open(path.c_str(), O_RDONLY);
    if (fd >= 0) {
        ::fsync(fd);
        ::close(fd);
    }
}

}  // namespace

void write_file_atomically(const std::string& path, const std::function<void(const std::string&)>& write_to) {
    const std::string temp = temp_path_for(path);
    try {
        write_to(temp);
        if (!std::filesystem::exists(temp)) throw Error(Status::io_error, fmt::format("{}: nothing was written", path));
        fsync_path(temp);
        if (std::rename(temp.c_str(), path.c_str()) != 0)
            throw Error(Status::io_error, fmt::format("{}: cannot rename temporary file into place: {}", path, std::strerror(errno)));
        const std::string dir = std::filesystem::path(path).parent_path().string();
        fsync_path(dir.empty() ? "." : dir);
    } catch (...) {
        std::error_code ec;
        std::filesystem::remove(temp, ec);
        throw;
    }
}

void write_file_atomically(const std::string& path, const void* data, size_t size) {
    write_file_atomically(path, [&](const std::string& temp) {
        std::FILE* f = std::fopen(temp.c_str(), "wb");
        if (!f) throw Error(Status::io_error, fmt::format("{}: cannot open for writing: {}", path, std::strerror(errno)));
        const size_t written = size ? std::fwrite(data, 1, size, f) : 0;
        const bool ok = written == size && std::fflush(f) == 0;
        std::fclose(f);
        if (!ok) throw Error(Status::io_error, fmt::format("{}: write failed (disk full?)", path));
    });
}

std::vector<uint8_t> read_file_bytes(const std::string& path) {
    std::error_code ec;
    if (!std::filesystem::is_regular_file(path, ec))
        throw Error(Status::io_error, fmt::format("{}: file not found or not a regular file", path));
    std::ifstream in(path, std::ios::binary);
    if (!in) throw Error(Status::io_error, fmt::format("{}: cannot open: {}", path, std::strerror(errno)));
    std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (in.bad()) throw Error(Status::io_error, fmt::format("{}: read failed", path));
    return bytes;
}

std::string read_file_text(const std::string& path) {
    const auto bytes = read_file_bytes(path);
    return std::string(bytes.begin(), bytes.end());
}

std::string lower_extension(const std::string& path) {
    std::string e = std::filesystem::path(path).extension().string();
    for (char& c : e) c = char(std::tolower(static_cast<unsigned char>(c)));
    return e;
}

}  // namespace langsvr
