// SPDX-License-Identifier: Apache-2.0
// The langsvr viewer's HTTP server (cpp-httplib): the page, frames and queries of a
// viewer::SceneViewer, and the live pictures of a training run. docs/viewer.md lists the routes.
#pragma once

#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "langsvr/train/training_report.h"
#include "langsvr/viewer/scene_viewer.h"

namespace langsvr::cli {

/// What `langsvr train --serve` shares with the server while it trains.
struct TrainingStatus {
    std::mutex mutex;
    std::string output_folder;            ///< holds training.svg and snapshots/
    std::vector<TrainingRecord> records;
    int total = 0;
    bool running = true;
    std::string latest_snapshot;          ///< file name inside output_folder/snapshots, or empty
    std::string message;                  ///< e.g. where the scene was written
};

class ViewerServer {
public:
    /// Binds host:port (port 0 picks a free one). Throws Error(io_error) naming the address if it
    /// cannot bind.
    ViewerServer(const std::string& host, int port);
    ~ViewerServer();
    ViewerServer(const ViewerServer&) = delete;
    ViewerServer& operator=(const ViewerServer&) = delete;

    int port() const;
    std::string url() const;
    /// The scene shown (may be set while serving; null shows "no scene yet").
    void set_viewer(std::shared_ptr<viewer::SceneViewer> viewer, std::string name);
    void set_training(std::shared_ptr<TrainingStatus> training);
    /// Serves on a background thread until stop() or destruction.
    void start();
    void stop();
    /// Blocks until the server stops (Ctrl-C ends the process).
    void wait();

private:
    struct Impl;
    std::unique_ptr<Impl> m;
};

/// `langsvr serve SCENE.lsvr`: the viewer for a trained scene.
int cmd_serve(int argc, char** argv);

}  // namespace langsvr::cli
