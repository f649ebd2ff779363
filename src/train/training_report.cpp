// SPDX-License-Identifier: Apache-2.0
#include "langsvr/train/training_report.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <sstream>

#include "langsvr/common.h"
#include "langsvr/util/files.h"

namespace langsvr {

namespace {

constexpr double kWidth = 720, kPanelHeight = 220, kLeft = 70, kRight = 20, kTop = 36, kGap = 46, kBottom = 40;

/// About `count` round tick values covering [lo, hi] (steps of 1, 2 or 5 times a power of ten).
std::vector<double> nice_ticks(double lo, double hi, int count) {
    if (!(hi > lo)) return {lo};
    const double raw = (hi - lo) / count;
    const double mag = std::pow(10.0, std::floor(std::log10(raw)));
    const double step = raw / mag < 1.5 ? mag : raw / mag < 3.5 ? 2 * mag : raw / mag < 7.5 ? 5 * mag : 10 * mag;
    std::vector<double> ticks;
    for (double t = std::ceil(lo / step) * step; t <= hi + 1e-9 * step; t += step) ticks.push_back(std::abs(t) < 1e-12 * step ? 0.0 : t);
    return ticks;
}

std::string escape_xml(const std::string& s) {
    std::string out;
    for (char c : s) {
        switch (c) {
            case '&': out += "&amp;"; break;
            case '<': out += "&lt;"; break;
            case '>': out += "&gt;"; break;
            case '"': out += "&quot;"; break;
            default: out += c;
        }
    }
    return out;
}

/// One panel: a polyline of (iteration, value) with axes, ticks and a label. `log_scale` plots
/// log10(value) with ticks at powers of ten. Points whose value is not finite (or not positive
/// on a log scale) are skipped.
void draw_panel(std::ostringstream& svg, const std::vector<TrainingRecord>& records, double top, const char* label,
                const char* color, bool log_scale, double (*value_of)(const TrainingRecord&)) {
    const double x0 = kLeft, x1 = kWidth - kRight, y0 = top, y1 = top + kPanelHeight;
    std::vector<std::pair<double, double>> points;
    for (const TrainingRecord& r : records) {
        double v = value_of(r);
        if (!std::isfinite(v) || (log_scale && v <= 0)) continue;
        points.emplace_back(double(r.iteration), log_scale ? std::log10(v) : v);
    }
    svg << fmt::format(R"(<rect x="{}" y="{}" width="{}" height="{}" fill="#fafafa" stroke="#999"/>)"
                       "\n",
                       x0, y0, x1 - x0, y1 - y0);
    svg << fmt::format(R"(<text x="{}" y="{}" font-size="13" fill="{}">{}</text>)"
                       "\n",
                       x0, y0 - 6, color, label);
    if (points.empty()) {
        svg << fmt::format(R"(<text x="{}" y="{}" font-size="12" fill="#777" text-anchor="middle">no data yet</text>)"
                           "\n",
                           0.5 * (x0 + x1), 0.5 * (y0 + y1));
        return;
    }
    double it_lo = points.front().first, it_hi = points.front().first, v_lo = points.front().second, v_hi = v_lo;
    for (const auto& [it, v] : points) {
        it_lo = std::min(it_lo, it), it_hi = std::max(it_hi, it);
        v_lo = std::min(v_lo, v), v_hi = std::max(v_hi, v);
    }
    it_lo = std::min(it_lo, 0.0);
    if (it_hi <= it_lo) it_hi = it_lo + 1;
    if (log_scale) {
        v_lo = std::floor(v_lo), v_hi = std::max(std::ceil(v_hi), v_lo + 1);
    } else {
        const double pad = std::max(0.05 * (v_hi - v_lo), 0.5);
        v_lo -= pad, v_hi += pad;
    }
    auto sx = [&](double it) { return x0 + (it - it_lo) / (it_hi - it_lo) * (x1 - x0); };
    auto sy = [&](double v) { return y1 - (v - v_lo) / (v_hi - v_lo) * (y1 - y0); };
    const std::vector<double> yticks = log_scale ? nice_ticks(v_lo, v_hi, int(std::min(6.0, v_hi - v_lo))) : nice_ticks(v_lo, v_hi, 5);
    for (double t : yticks) {
        if (log_scale && t != std::floor(t)) continue;
        const std::string text = log_scale ? fmt::format("1e{}", int(t)) : fmt::format("{:g}", t);
        svg << fmt::format(R"(<line x1="{:.1f}" y1="{:.1f}" x2="{:.1f}" y2="{:.1f}" stroke="#ddd"/>)"
                           R"(<text x="{:.1f}" y="{:.1f}" font-size="11" text-anchor="end" fill="#444">{}</text>)"
                           "\n",
                           x0, sy(t), x1, sy(t), x0 - 6, sy(t) + 4, text);
    }
    for (double t : nice_ticks(it_lo, it_hi, 6))
        svg << fmt::format(R"(<line x1="{:.1f}" y1="{:.1f}" x2="{:.1f}" y2="{:.1f}" stroke="#ddd"/>)"
                           R"(<text x="{:.1f}" y="{:.1f}" font-size="11" text-anchor="middle" fill="#444">{:g}</text>)"
                           "\n",
                           sx(t), y0, sx(t), y1, sx(t), y1 + 15, t);
    svg << R"(<polyline fill="none" stroke-width="1.5" stroke=")" << color << R"(" points=")";
    for (const auto& [it, v] : points) svg << fmt::format("{:.1f},{:.1f} ", sx(it), sy(v));
    svg << "\"/>\n";
}

}  // namespace

std::string training_plot_svg(const std::vector<TrainingRecord>& records, const std::string& title) {
    const double height = kTop + 2 * kPanelHeight + kGap + kBottom;
    std::ostringstream svg;
    svg << fmt::format(R"(<svg xmlns="http://www.w3.org/2000/svg" width="{0}" height="{1}" viewBox="0 0 {0} {1}" font-family="sans-serif">)"
                       "\n",
                       kWidth, height);
    svg << R"(<rect width="100%" height="100%" fill="white"/>)" << "\n";
    std::string subtitle;
    if (!records.empty()) {
        const TrainingRecord& last = records.back();
        subtitle = fmt::format(" (iteration {}, PSNR {:.2f} dB, {} voxels, {:.0f} s)", last.iteration, last.psnr, last.voxels,
                               last.elapsed_seconds);
    }
    svg << fmt::format(R"(<text x="{}" y="16" font-size="14" font-weight="bold">{}{}</text>)"
                       "\n",
                       kLeft, escape_xml(title), escape_xml(subtitle));
    draw_panel(svg, records, kTop + 8, "loss (log scale)", "#c0392b", true, [](const TrainingRecord& r) { return r.loss; });
    draw_panel(svg, records, kTop + kPanelHeight + kGap, "training-view PSNR (dB)", "#2471a3", false,
               [](const TrainingRecord& r) { return r.psnr; });
    svg << fmt::format(R"(<text x="{}" y="{}" font-size="12" text-anchor="middle" fill="#444">iteration</text>)"
                       "\n",
                       0.5 * (kLeft + kWidth - kRight), height - 8);
    svg << "</svg>\n";
    return svg.str();
}

void write_training_plot(const std::string& path, const std::vector<TrainingRecord>& records, const std::string& title) {
    const std::string svg = training_plot_svg(records, title);
    write_file_atomically(path, svg.data(), svg.size());
}

void write_training_log(const std::string& path, const std::vector<TrainingRecord>& records) {
    std::string csv = "iteration,loss,psnr,voxels,elapsed_seconds\n";
    for (const TrainingRecord& r : records)
        csv += fmt::format("{},{:.9g},{:.6f},{},{:.3f}\n", r.iteration, r.loss, r.psnr, r.voxels, r.elapsed_seconds);
    write_file_atomically(path, csv.data(), csv.size());
}

std::vector<TrainingRecord> read_training_log(const std::string& path) {
    std::istringstream in(read_file_text(path));
    std::string line;
    std::vector<TrainingRecord> records;
    int line_number = 0;
    while (std::getline(in, line)) {
        ++line_number;
        if (line_number == 1) {
            if (line.rfind("iteration,loss,psnr", 0) != 0)
                throw Error(Status::format_error, fmt::format("{}: not a training log (its header is '{}')", path, line.substr(0, 60)));
            continue;
        }
        if (line.empty()) continue;
        TrainingRecord r;
        unsigned long long voxels = 0;
        char tail = 0;
        if (std::sscanf(line.c_str(), "%d,%lf,%lf,%llu,%lf%c", &r.iteration, &r.loss, &r.psnr, &voxels, &r.elapsed_seconds, &tail) != 5 ||
            r.iteration < 0)
            throw Error(Status::format_error, fmt::format("{}:{}: malformed training log row '{}'", path, line_number, line.substr(0, 80)));
        r.voxels = size_t(voxels);
        records.push_back(r);
    }
    if (line_number == 0) throw Error(Status::format_error, path + ": the training log is empty (no header)");
    return records;
}

}  // namespace langsvr
