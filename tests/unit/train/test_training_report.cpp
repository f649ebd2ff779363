// SPDX-License-Identifier: Apache-2.0
// The training pictures (train/training_report.h): the SVG plot's curves follow the records,
// the CSV history round-trips, and malformed logs are refused naming the file and line.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <sstream>
#include <random>

#include "langsvr/train/training_report.h"
#include "langsvr/util/files.h"
#include "test_support.h"

using namespace langsvr;

namespace {

size_t count_of(const std::string& text, const std::string& what) {
    size_t n = 0;
    for (size_t p = text.find(what); p != std::string::npos; p = text.find(what, p + 1)) ++n;
    return n;
}

/// The points of the n-th polyline of an SVG as (x, y) pairs.
std::vector<std::pair<double, double>> polyline_points(const std::string& svg, int n) {
    size_t at = 0;
    for (int i = 0; i <= n; ++i) at = svg.find("<polyline", at + 1);
    REQUIRE(at != std::string::npos);
    const size_t begin = svg.find("points=\"", at) + 8, end = svg.find('"', begin);
    std::vector<std::pair<double, double>> pts;
    std::istringstream in(svg.substr(begin, end - begin));
    std::string pair;
    while (in >> pair) {
        const size_t comma = pair.find(',');
        pts.emplace_back(std::stod(pair.substr(0, comma)), std::stod(pair.substr(comma + 1)));
    }
    return pts;
}

}  // namespace

TEST_CASE("training report: the plot has one point per finite record, in iteration order, higher PSNR drawn higher") {
    std::mt19937 rng(7);
    std::uniform_real_distribution<double> u(0, 1);
    std::vector<TrainingRecord> records;
    for (int i = 0; i < 30; ++i) records.push_back({i * 100, 0.1 * std::exp(-0.1 * i) * (0.8 + 0.4 * u(rng)), 15 + 0.5 * i + u(rng), size_t(1000 + i), 1.5 * i});
    records[5].loss = std::nan("");  // left out of the loss panel only
    records[9].psnr = INFINITY;      // left out of the PSNR panel only
    const std::string svg = training_plot_svg(records, "run <a&b>");
    CHECK(svg.rfind("<svg", 0) == 0);
    CHECK(svg.find("run &lt;a&amp;b&gt;") != std::string::npos);
    CHECK(svg.find("iteration 2900") != std::string::npos);
    CHECK(count_of(svg, "<polyline") == 2);
    const auto loss = polyline_points(svg, 0), psnr = polyline_points(svg, 1);
    CHECK(loss.size() == 29);
    CHECK(psnr.size() == 29);
    for (size_t i = 1; i < psnr.size(); ++i) CHECK(psnr[i].first > psnr[i - 1].first);
    // SVG y grows downwards: a higher PSNR is a smaller y.
    std::vector<double> shown;
    for (const TrainingRecord& r : records)
        if (std::isfinite(r.psnr)) shown.push_back(r.psnr);
    const size_t lo = size_t(std::min_element(shown.begin(), shown.end()) - shown.begin());
    const size_t hi = size_t(std::max_element(shown.begin(), shown.end()) - shown.begin());
    CHECK(psnr[hi].second < psnr[lo].second);
}

TEST_CASE("training report: empty and single-record histories still give a valid picture") {
    const std::string empty = training_plot_svg({}, "t");
    CHECK(count_of(empty, "no data yet") == 2);
    CHECK(empty.find("</svg>") != std::string::npos);
    const std::string one = training_plot_svg({{10, 0.5, 20, 5, 1}}, "t");
    CHECK(count_of(one, "<polyline") == 2);
    CHECK(one.find("nan") == std::string::npos);
    CHECK(one.find("inf") == std::string::npos);
}

TEST_CASE("training report: the CSV history round-trips and malformed files are named") {
    const test::TempDir dir;
    std::vector<TrainingRecord> records{{0, 0.25, 6.02, 262144, 0}, {500, 0.0123456789, 24.5, 300000, 12.25}};
    const std::string path = dir.file("training_log.csv");
    write_training_log(path, records);
    const std::vector<TrainingRecord> back = read_training_log(path);
    REQUIRE(back.size() == 2);
    CHECK(back[1].iteration == 500);
    CHECK(back[1].loss == doctest::Approx(0.0123456789).epsilon(1e-8));
    CHECK(back[1].psnr == doctest::Approx(24.5));
    CHECK(back[1].voxels == 300000);
    CHECK(back[1].elapsed_seconds == doctest::Approx(12.25));
    write_training_plot(dir.file("training.svg"), records, "x");
    CHECK(read_file_text(dir.file("training.svg")).find("</svg>") != std::string::npos);

    test::write_file(path, "iteration,loss,psnr,voxels,elapsed_seconds\n1,0.5,20,10,1\n2,oops,20,10,1\n");
    LANGSVR_CHECK_ERROR_CONTAINS(read_training_log(path), "training_log.csv:3: malformed");
    test::write_file(path, "name,value\n");
    LANGSVR_CHECK_ERROR_CONTAINS(read_training_log(path), "not a training log");
    test::write_file(path, "");
    LANGSVR_CHECK_ERROR_CONTAINS(read_training_log(path), "empty");
    LANGSVR_CHECK_ERROR_STATUS(read_training_log(dir.file("missing.csv")), Status::io_error);
}
