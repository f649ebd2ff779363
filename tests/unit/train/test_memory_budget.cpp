// SPDX-License-Identifier: Apache-2.0
// The trainer refuses, before any work, a run that could outgrow its memory budget.
#include <doctest/doctest.h>
#include <fmt/format.h>

#include <algorithm>
#include <string>

#include "langsvr/util/parallel.h"
#include "test_support.h"
#include "train_fixtures.h"

using namespace langsvr;
using namespace langsvr::test;

namespace {

/// The Error a Trainer constructor throws, or an empty message when it throws none.
std::string construction_error(const Dataset& data, const TrainOptions& o, Status& status) {
    try {
        Trainer t(data, o);
    } catch (const Error& e) {
        status = e.status();
        return e.what();
    }
    return "";
}

}  // namespace

TEST_CASE("training_memory_estimate grows with threads, feature channels and image size") {
    const TrainingMemoryEstimate base = training_memory_estimate(0, 1, 1000);
    CHECK(base.per_voxel > 500);   // 49 parameters x 16 B alone are 784 B
    CHECK(base.per_voxel < 4000);
    CHECK(training_memory_estimate(0, 8, 1000).per_voxel > base.per_voxel);
    CHECK(training_memory_estimate(32, 1, 1000).per_voxel >= base.per_voxel + 32 * 16);
    CHECK(training_memory_estimate(0, 1, 2000).fixed == 2 * base.fixed);
    CHECK(base.bytes(10) == base.per_voxel * 10 + base.fixed);
}

TEST_CASE("a run that could outgrow memory_budget_bytes fails at construction with what fits") {
    const Dataset data = tiny_dataset();
    TrainOptions o = tiny_train_options();
    size_t largest = 0;
    for (const View& v : data.train) largest = std::max(largest, size_t(v.camera.width) * size_t(v.camera.height));
    const TrainingMemoryEstimate e = training_memory_estimate(0, num_threads(), largest);

    SUBCASE("room for the initial grid but not for max_voxels: names the max_voxels that fits") {
        const size_t fits = 9000;
        o.max_voxels = 20000;
        o.memory_budget_bytes = e.bytes(fits);
        Status status = Status::ok;
        const std::string message = construction_error(data, o, status);
        INFO(message);
        CHECK(status == Status::out_of_memory);
        CHECK(message.find("max_voxels") != std::string::npos);
        CHECK(message.find(fmt::format("at most {}", fits)) != std::string::npos);
        CHECK(message.find(data.source) != std::string::npos);
        // The suggestion works.
        o.max_voxels = fits;
        status = Status::ok;
        CHECK(construction_error(data, o, status) == "");
    }
    SUBCASE("no room even for the initial grid") {
        o.memory_budget_bytes = e.fixed + 10 * e.per_voxel;
        Status status = Status::ok;
        const std::string message = construction_error(data, o, status);
        INFO(message);
        CHECK(status == Status::out_of_memory);
        CHECK(message.find("initial") != std::string::npos);
        CHECK(message.find("init_level") != std::string::npos);
    }
    SUBCASE("the automatic budget accepts a small run, and so does a huge explicit one") {
        Status status = Status::ok;
        o.memory_budget_bytes = 0;
        CHECK(construction_error(data, o, status) == "");
        o.memory_budget_bytes = uint64_t(1) << 62;
        CHECK(construction_error(data, o, status) == "");
    }
}
