// SPDX-License-Identifier: Apache-2.0
// remove_stale_temp_files: only the leftovers of dead writers of that one path are removed.
#include <doctest/doctest.h>

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <string>
#include <vector>

#include "langsvr/util/files.h"
#include "test_support.h"

namespace fs = std::filesystem;
using namespace langsvr;
using langsvr::test::TempDir;

namespace {

std::vector<std::string> listing(const fs::path& dir) {
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
    std::sort(names.begin(), names.end());
    return names;
}

/// The pid of a child that has exited and been reaped: no process has it (unless reused since).
pid_t dead_pid() {
    const pid_t child = ::fork();
    REQUIRE(child >= 0);
    if (child == 0) ::_exit(0);
    int status = 0;
    REQUIRE(::waitpid(child, &status, 0) == child);
    return child;
}

}  // namespace

TEST_CASE("remove_stale_temp_files removes a dead writer's temporary files of the path, nothing else") {
    TempDir dir;
    const std::string dead = std::to_string(dead_pid());
    const std::string self = std::to_string(::getpid());
    const std::vector<std::string> stale = {"scene.ckpt.tmp-" + dead + "-0123abcd", "scene.ckpt.tmp-" + dead + "-ffffffff"};
    const std::vector<std::string> kept = {
        "scene.ckpt",                           // the real file
        "scene.ckpt.tmp-" + self + "-0123abcd",  // this process may still rename it into place
        "scene.ckpt.tmp-1-0123abcd",             // pid 1 is alive
        "scene.ckpt.tmp-" + dead + "-0123abc",   // not the temporary-name pattern
        "scene.ckpt.tmp-" + dead + "-0123abcg",
        "scene.ckpt.tmp--0123abcd",
        "scene.ckpt.tmp-" + dead + "-0123abcd.x",
        "other.ckpt.tmp-" + dead + "-0123abcd",  // another path's
        "scene.ckpt.bak",
    };
    for (const std::string& name : stale) langsvr::test::write_file(dir.file(name), "partial");
    for (const std::string& name : kept) langsvr::test::write_file(dir.file(name), "keep");

    CHECK(remove_stale_temp_files(dir.file("scene.ckpt")) == stale.size());
    std::vector<std::string> expected = kept;
    std::sort(expected.begin(), expected.end());
    CHECK(listing(dir.path()) == expected);
    CHECK(remove_stale_temp_files(dir.file("scene.ckpt")) == 0);
    // A missing folder is not an error.
    CHECK(remove_stale_temp_files(dir.file("missing/scene.ckpt")) == 0);
}
