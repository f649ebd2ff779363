// SPDX-License-Identifier: Apache-2.0
/// @file train_options_io.h
/// @brief TrainOptions by name: one table of the tunable fields, used by the CLI and bench
/// (`--set name=value`), by scene metadata (the options a scene was trained with) and by the C ABI.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "langsvr/train/trainer.h"

namespace langsvr {

/// Names of the settable fields, in declaration order (e.g. "lr_density", "render.density_scale").
std::vector<std::string> train_option_names();

/// Sets one field from text. Throws Error(invalid_argument) for an unknown name (listing the
/// known ones) or a value that is not a number of the field's type.
void set_train_option(TrainOptions& options, const std::string& name, const std::string& value);

/// "name=value" form of set_train_option.
void set_train_option(TrainOptions& options, const std::string& assignment);

/// Every named field as a flat JSON object {name: value}.
nlohmann::json train_options_to_json(const TrainOptions& options);

}  // namespace langsvr
