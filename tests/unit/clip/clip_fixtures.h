// SPDX-License-Identifier: Apache-2.0
// Shared pieces of the CLIP tests: the shared/clip folder (merges, reference towers and their
// OpenCLIP outputs), loaded once per process; every user skips with a message when it is absent.
#pragma once

#include <doctest/doctest.h>
#include <zlib.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "langsvr/language/clip_tokenizer.h"
#include "test_support.h"

namespace langsvr::test {

/// shared/clip, or empty when the shared folder or its CLIP data is absent.
inline std::filesystem::path clip_dir() {
    const std::filesystem::path s = shared_dir();
    std::error_code ec;
    if (s.empty() || !std::filesystem::exists(s / "clip" / "bpe_simple_vocab_16e6.txt.gz", ec)) return {};
    return s / "clip";
}

inline std::string clip_merges_path() { return (clip_dir() / "bpe_simple_vocab_16e6.txt.gz").string(); }

/// The header line and the first `merges` lines of the shared merge list, as text.
inline std::string clip_merges_text(int merges) {
    gzFile f = gzopen(clip_merges_path().c_str(), "rb");
    REQUIRE(f != nullptr);
    std::string text;
    char buf[1 << 16];
    for (int n; (n = gzread(f, buf, sizeof buf)) > 0;) text.append(buf, size_t(n));
    gzclose(f);
    size_t pos = 0;
    for (int line = 0; line <= merges; ++line) {
        const size_t end = text.find('\n', pos);
        REQUIRE(end != std::string::npos);
        pos = end + 1;
    }
    return text.substr(0, pos);
}

/// The real tokenizer, read once; nullptr (after a MESSAGE) when the data is absent.
inline const ClipTokenizer* clip_tokenizer_or_skip() {
    static const std::unique_ptr<ClipTokenizer> t = []() -> std::unique_ptr<ClipTokenizer> {
        if (clip_dir().empty()) return nullptr;
        return std::make_unique<ClipTokenizer>(ClipTokenizer::from_file(clip_merges_path()));
    }();
    if (!t) MESSAGE("skipped: no CLIP data (shared/clip/bpe_simple_vocab_16e6.txt.gz) under LANGSVR_SHARED_DIR");
    return t.get();
}

/// reference/reference_openclip.json; null (after a MESSAGE) when absent.
inline const nlohmann::json* clip_reference_or_skip() {
    static const nlohmann::json j = []() {
        const std::filesystem::path p = clip_dir() / "reference" / "reference_openclip.json";
        std::error_code ec;
        if (clip_dir().empty() || !std::filesystem::exists(p, ec)) return nlohmann::json();
        std::ifstream in(p);
        return nlohmann::json::parse(in);
    }();
    if (j.is_null()) MESSAGE("skipped: no CLIP reference data (shared/clip/reference/reference_openclip.json)");
    return j.is_null() ? nullptr : &j;
}

/// |a - b| / |b|.
inline double relative_error(const std::vector<float>& a, const std::vector<double>& b) {
    REQUIRE(a.size() == b.size());
    double d2 = 0, n2 = 0;
    for (size_t i = 0; i < a.size(); ++i) {
        d2 += (a[i] - b[i]) * (a[i] - b[i]);
        n2 += b[i] * b[i];
    }
    return std::sqrt(d2 / n2);
}

}  // namespace langsvr::test
