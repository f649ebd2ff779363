// SPDX-License-Identifier: Apache-2.0
#include "langsvr/util/files.h"

#include <fmt/format.h>

#include <cctype>
#include <cerrno>
#include <climits>
#include <cstdio>
#include <cstring>
#include <fcntl.h>
#include <filesystem>
#include <fstream>
#include <random>
#include <signal.h>
#include <unistd.h>

#include "langsvr/common.h"

namespace langsvr {

namespace {

// The temporary name is `path.tmp-PID-XXXXXXXX` (remove_stale_temp_files parses it back).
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

// The rename is atomic, so a killed process (SIGKILL included) leaves either the old `path` or
// the new one, never a mix; that needs no fsync. The fsyncs (file before the rename, folder
// after it) are for power loss or an OS crash, and best effort: their errors are ignored. They
// cost ~10-20 ms per file on the project's ext4 VM disk, which dominates small checkpoints.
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

size_t remove_stale_temp_files(const std::string& path) {
    const std::filesystem::path target(path);
    const std::filesystem::path dir = target.parent_path().empty() ? std::filesystem::path(".") : target.parent_path();
    const std::string prefix = target.filename().string() + ".tmp-";
    size_t removed = 0;
    std::error_code ec;
    std::filesystem::directory_iterator it(dir, ec), end;
    for (; !ec && it != end; it.increment(ec)) {
        const std::string name = it->path().filename().string();
        if (name.size() <= prefix.size() || name.compare(0, prefix.size(), prefix) != 0) continue;
        // What follows the prefix must be exactly "PID-XXXXXXXX" (decimal pid, 8 hex digits).
        const std::string rest = name.substr(prefix.size());
        const size_t dash = rest.find('-');
        if (dash == 0 || dash == std::string::npos || dash > 10 || rest.size() != dash + 9) continue;
        bool well_formed = true;
        for (size_t i = 0; i < dash; ++i) well_formed &= std::isdigit(static_cast<unsigned char>(rest[i])) != 0;
        for (size_t i = dash + 1; i < rest.size(); ++i) well_formed &= std::isxdigit(static_cast<unsigned char>(rest[i])) != 0;
        if (!well_formed) continue;
        const long long pid = std::stoll(rest.substr(0, dash));
        // A live writer (another process, or this one) may still rename its file into place.
        // ESRCH: no such process, so nobody will. A reused pid only keeps a leftover longer.
        if (pid <= 0 || pid > INT_MAX || pid == ::getpid() || ::kill(pid_t(pid), 0) == 0 || errno != ESRCH) continue;
        std::error_code remove_ec;
        if (std::filesystem::remove(it->path(), remove_ec)) ++removed;
    }
    return removed;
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
