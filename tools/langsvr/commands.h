// SPDX-License-Identifier: Apache-2.0
// The langsvr tool's subcommands that live outside main.cpp.
#pragma once

namespace langsvr::cli {

/// `langsvr demo`: the procedural room end to end (train, save, reload, render, query, score).
int cmd_demo(int argc, char** argv);

}  // namespace langsvr::cli
