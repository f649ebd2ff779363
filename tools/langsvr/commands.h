// SPDX-License-Identifier: Apache-2.0
// The langsvr tool's subcommands that live outside main.cpp.
#pragma once

#include <string>

#include "langsvr/scene.h"

namespace langsvr::cli {

/// A scene from a .lsvr file or a training checkpoint (told apart by their magic).
Scene load_scene(const std::string& path);

/// `langsvr demo`: the procedural room end to end (train, save, reload, render, query, score).
int cmd_demo(int argc, char** argv);
/// `langsvr synth`: the procedural room written to disk in the file loaders' layouts.
int cmd_synth(int argc, char** argv);
/// `langsvr eval-ovs`: the LERF-OVS protocol over trained scenes and label folders.
int cmd_eval_ovs(int argc, char** argv);
/// `langsvr doctor`: the build, CPU, memory and GPU, with a fix for each problem.
int cmd_doctor(int argc, char** argv);

}  // namespace langsvr::cli
