// SPDX-License-Identifier: Apache-2.0
/// @file training_report.h
/// @brief Pictures of a training run: its loss and PSNR over iterations as an SVG plot, and the
/// history behind it as CSV, so that a resumed run continues the same curves.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

namespace langsvr {

/// One progress report of a training run.
struct TrainingRecord {
    int iteration = 0;
    double loss = 0;
    double psnr = 0;
    size_t voxels = 0;
    double elapsed_seconds = 0;
};

/// Two stacked panels over the iterations: the loss (log scale) and the PSNR (dB). A record
/// with a non-finite loss or PSNR is left out of its panel. Works for any number of records.
std::string training_plot_svg(const std::vector<TrainingRecord>& records, const std::string& title);

/// Writes the plot through a temporary file and a rename.
void write_training_plot(const std::string& path, const std::vector<TrainingRecord>& records, const std::string& title);

/// "iteration,loss,psnr,voxels,elapsed_seconds" with one row per record, written atomically.
void write_training_log(const std::string& path, const std::vector<TrainingRecord>& records);
/// Reads write_training_log's file. Error(format_error) naming the file and line for a
/// malformed row, Error(io_error) if it cannot be read.
std::vector<TrainingRecord> read_training_log(const std::string& path);

}  // namespace langsvr
