// SPDX-License-Identifier: Apache-2.0
// Training is a pure function of (dataset, options, seed): two runs agree bit for bit, across
// structure changes, and the seed really changes the run.
#include <doctest/doctest.h>

#include <algorithm>
#include <string>
#include <vector>

#include "train_fixtures.h"

using namespace langsvr;
using namespace langsvr::test;

namespace {

struct RunLog {
    std::vector<std::string> events;
    std::vector<size_t> voxels;
    std::vector<double> losses;
};

RunLog train(Trainer& t) {
    RunLog log;
    t.run([&](const TrainProgress& p) {
        if (!p.event.empty()) log.events.push_back(std::to_string(p.iteration) + ": " + p.event);
        log.voxels.push_back(p.voxels);
        log.losses.push_back(p.loss);
        return true;
    });
    return log;
}

}  // namespace

TEST_CASE("two trainers with the same dataset, options and seed agree bit for bit, adapt steps included") {
    const Dataset& data = tiny_dataset();
    const TrainOptions o = tiny_train_options(40, 7);
    Trainer a(data, o), b(data, o);
    check_same_scene(a.scene(), b.scene());
    const size_t initial = a.scene().num_voxels();

    const RunLog la = train(a);
    const RunLog lb = train(b);

    // The run did change the structure (otherwise this would not test the adapt step).
    bool pruned = false, subdivided = false;
    for (const std::string& e : la.events) {
        pruned |= e.find("pruned") != std::string::npos;
        subdivided |= e.find("subdivided") != std::string::npos;
    }
    CHECK((pruned || subdivided));
    CHECK(a.scene().num_voxels() != initial);
    CHECK(a.scene().active_sh_degree == 1);  // grew from 0, capped by sh_degree_max

    CHECK(la.events == lb.events);
    CHECK(la.voxels == lb.voxels);
    CHECK(same_bits(la.losses, lb.losses));
    CHECK(a.state().iteration == 40);
    check_same_scene(a.scene(), b.scene());
    check_same_state(a.state(), b.state());

    // The result does not depend on how the run is driven: step() by hand gives the same.
    Trainer c(data, o);
    int steps = 0;
    while (c.step()) ++steps;
    CHECK(steps == 40);
    CHECK_FALSE(c.step());  // stays finished
    check_same_scene(a.scene(), c.scene());
    check_same_state(a.state(), c.state());
}

TEST_CASE("a different seed gives a different run") {
    const Dataset& data = tiny_dataset();
    Trainer a(data, tiny_train_options(20, 7)), b(data, tiny_train_options(20, 8));
    // Same initialization: the seed only drives the schedule.
    check_same_scene(a.scene(), b.scene());
    a.run();
    b.run();
    CHECK(a.state().view_order != b.state().view_order);
    CHECK(scenes_differ(a.scene(), b.scene()));
}

TEST_CASE("each epoch visits every training view exactly once") {
    const Dataset& data = tiny_dataset();
    Trainer t(data, tiny_train_options(40, 3));
    const size_t n = data.train.size();
    REQUIRE(n == 8);
    std::vector<std::vector<uint32_t>> orders;
    for (int it = 0; it < 24; ++it) {
        REQUIRE(t.step());
        if (size_t(t.state().iteration) % n == 1) orders.push_back(t.state().view_order);
    }
    REQUIRE(orders.size() == 3);
    for (const auto& order : orders) {
        std::vector<uint32_t> sorted = order;
        std::sort(sorted.begin(), sorted.end());
        for (size_t i = 0; i < n; ++i) CHECK(sorted[i] == i);
    }
    // Fresh permutations per epoch (8! makes a repeat vanishingly unlikely for a good generator).
    CHECK((orders[0] != orders[1] || orders[1] != orders[2]));
}
