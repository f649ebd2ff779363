// SPDX-License-Identifier: Apache-2.0
// The progress callback can stop a run: run() throws Error(cancelled) and writes nothing.
#include <doctest/doctest.h>

#include <filesystem>

#include "test_support.h"
#include "train_fixtures.h"

using namespace langsvr;
using namespace langsvr::test;

TEST_CASE("a callback returning false makes run() throw Error(cancelled)") {
    const Dataset& data = tiny_dataset();
    TempDir dir;
    TrainOptions o = tiny_train_options(40);
    o.log_every = 4;
    o.checkpoint_path = dir.file("scene.ckpt");  // only written at the end (checkpoint_every 0)
    Trainer t(data, o);
    int calls = 0;
    bool threw = false;
    try {
        t.run([&](const TrainProgress& p) {
            ++calls;
            return p.iteration < 12;
        });
    } catch (const Error& e) {
        threw = true;
        CHECK(e.status() == Status::cancelled);
        CHECK(std::string(e.what()).find("cancel") != std::string::npos);
    }
    CHECK(threw);
    // Stopped at the first report at or after iteration 12, not at the end.
    CHECK(t.state().iteration >= 12);
    CHECK(t.state().iteration < 40);
    CHECK(calls >= 3);
    CHECK_FALSE(std::filesystem::exists(o.checkpoint_path));

    // The trainer is still usable: running again continues to the end.
    t.run([](const TrainProgress&) { return true; });
    CHECK(t.state().iteration == 40);
    CHECK(std::filesystem::exists(o.checkpoint_path));
}

TEST_CASE("a callback that cancels at the very first report stops after one report") {
    const Dataset& data = tiny_dataset();
    TrainOptions o = tiny_train_options(20);
    o.log_every = 1;
    Trainer t(data, o);
    int calls = 0;
    try {
        t.run([&](const TrainProgress&) {
            ++calls;
            return false;
        });
        FAIL("run() returned although the callback cancelled");
    } catch (const Error& e) {
        CHECK(e.status() == Status::cancelled);
    }
    CHECK(calls == 1);
    CHECK(t.state().iteration == 1);
}

TEST_CASE("run() without a callback runs to the end") {
    const Dataset& data = tiny_dataset();
    Trainer t(data, tiny_train_options(20));
    CHECK_NOTHROW(t.run());
    CHECK(t.state().iteration == 20);
    CHECK_FALSE(t.step());
}
