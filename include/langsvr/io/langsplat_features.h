// SPDX-License-Identifier: Apache-2.0
/// @file langsplat_features.h
/// @brief LangSplat's per-image language feature files, read and written.
///
/// Layout (langsplat-protocol.md §1.6), one pair per image in a `language_features/` folder,
/// `stem` being the image file name without its extension:
///  - `<stem>_f.npy`: (N, D) feature rows (float32 in LangSplat's files; any float dtype is read),
///    the rows of levels default, s, m, l concatenated in that order; D = 512 for CLIP ViT-B/16.
///  - `<stem>_s.npy`: (4, H, W) mask-index maps for levels default, s, m, l. Values are global row
///    indices into `<stem>_f.npy`, or -1 where no mask of that level covers the pixel. LangSplat
///    stores them as float32; integer dtypes are accepted too. Every value must be an integer in
///    [-1, N - 1].
///  - `text_encoder.json` (optional, a langsvr addition): which text encoder shares the rows'
///    space, as {"kind": "clip" | "lexicon", "model": "...", "dim": D, "salt": S}. Without it the
///    rows are taken to be CLIP ViT-B/16 (LangSplat's OpenCLIP laion2b_s34b_b88k).
///
/// The maps are usually at the preprocessing resolution; a view loaded at another size gets its
/// maps resampled by nearest pixel centre.
#pragma once

#include <string>

#include "langsvr/dataset.h"
#include "langsvr/io/loading.h"

namespace langsvr {

/// The name of the feature folder inside a dataset's root folder.
inline constexpr const char* kLanguageFeaturesFolder = "language_features";
/// The CLIP model LangSplat's preprocessing uses (what rows are assumed to be without text_encoder.json).
inline constexpr const char* kLangSplatClipModel = "ViT-B-16/laion2b_s34b_b88k";

/// Reads `<dir>/<stem>_f.npy` and `<dir>/<stem>_s.npy` and resamples the maps to width x height.
/// Throws Error(io_error) naming a missing or unreadable file, Error(format_error) naming the file
/// and the problem (wrong rank or shape, non-finite rows, an index that is not an integer in
/// [-1, N - 1]).
LanguageFeatures read_langsplat_features(const std::string& dir, const std::string& stem, int width, int height);

/// Writes the pair for one view (rows as (N, D) float32, maps as (4, H, W) float32 like
/// LangSplat's), each through a temporary file and a rename.
void write_langsplat_features(const std::string& dir, const std::string& stem, const LanguageFeatures& features);

/// The text encoder of `<dir>/text_encoder.json`, or CLIP ViT-B/16 of width `dim` when the file is
/// absent. Throws Error(format_error) naming the file if it is malformed or its dim is not `dim`.
TextEncoderId read_language_encoder_id(const std::string& dir, int dim);
void write_language_encoder_id(const std::string& dir, const TextEncoderId& id);

/// Attaches the features in `dir` to the dataset's views: every training view must have its pair
/// (else Error(io_error) naming the missing file); held-out views get theirs when present. Sets
/// dataset.text_encoder. Files are read on the CPU threads. A load that would take the dataset
/// past `memory_budget_bytes` (0: no limit) fails early (io/loading.h LoadBudget).
void attach_langsplat_features(Dataset& dataset, const std::string& dir, const LoadProgress& progress = {},
                               uint64_t memory_budget_bytes = 0);

}  // namespace langsvr
