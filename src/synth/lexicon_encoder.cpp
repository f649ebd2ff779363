// SPDX-License-Identifier: Apache-2.0
#include "langsvr/synth/lexicon_encoder.h"

#include <fmt/format.h>

#include <array>
#include <cmath>

#include "langsvr/common.h"
#include "langsvr/synth/random.h"

namespace langsvr::synth {

namespace {

bool is_filler(const std::string& w) {
    static const std::array<const char*, 8> fillers = {"a", "an", "the", "of", "with", "and", "in", "on"};
    for (const char* f : fillers)
        if (w == f) return true;
    return false;
}

}  // namespace

LexiconTextEncoder::LexiconTextEncoder(int dim, unsigned long long salt) : m_dim(dim), m_salt(salt) {
    if (dim <= 0 || dim > 65536)
        throw Error(Status::invalid_argument, fmt::format("LexiconTextEncoder: invalid dimension {}", dim));
}

std::vector<std::string> LexiconTextEncoder::words(const std::string& text) {
    std::vector<std::string> all;
    std::string cur;
    for (char ch : text) {
        const unsigned char c = static_cast<unsigned char>(ch);
        // ASCII-only classification: locale-independent, so every platform splits alike.
        const bool alnum = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9');
        if (alnum) {
            cur.push_back(char(c >= 'A' && c <= 'Z' ? c - 'A' + 'a' : c));
        } else if (!cur.empty()) {
            all.push_back(cur);
            cur.clear();
        }
    }
    if (!cur.empty()) all.push_back(cur);
    std::vector<std::string> kept;
    for (const auto& w : all)
        if (!is_filler(w)) kept.push_back(w);
    return kept.empty() ? all : kept;
}

std::vector<float> LexiconTextEncoder::word_vector(const std::string& word) const {
    // splitmix64 in counter mode: value i depends only on (word, salt, i), no engine state.
    const uint64_t key = splitmix64(fnv1a64(word) ^ splitmix64(m_salt));
    std::vector<double> v(static_cast<size_t>(m_dim));
    double sq = 0.0;
    for (int i = 0; i < m_dim; i += 2) {
        const double u1 = 1.0 - to_unit_double(splitmix64(key + 2 * uint64_t(i)));
        const double u2 = to_unit_double(splitmix64(key + 2 * uint64_t(i) + 1));
        const double r = std::sqrt(-2.0 * std::log(u1));
        const double a = 6.283185307179586 * u2;
        v[size_t(i)] = r * std::cos(a);
        if (i + 1 < m_dim) v[size_t(i) + 1] = r * std::sin(a);
    }
    for (double x : v) sq += x * x;
    const double inv = 1.0 / std::sqrt(sq);
    std::vector<float> out(static_cast<size_t>(m_dim));
    for (int i = 0; i < m_dim; ++i) out[size_t(i)] = float(v[size_t(i)] * inv);
    return out;
}

std::vector<float> LexiconTextEncoder::encode(const std::string& text) const {
    const auto ws = words(text);
    if (ws.empty())
        throw Error(Status::invalid_argument, fmt::format("LexiconTextEncoder: text '{}' has no words", text));
    std::vector<double> sum(size_t(m_dim), 0.0);
    for (const auto& w : ws) {
        const auto v = word_vector(w);
        for (int i = 0; i < m_dim; ++i) sum[size_t(i)] += v[size_t(i)];
    }
    double sq = 0.0;
    for (double x : sum) sq += x * x;
    // A sum of unit vectors cancels to zero only for pathological inputs; guard anyway.
    const double inv = sq > 0 ? 1.0 / std::sqrt(sq) : 0.0;
    std::vector<float> out(static_cast<size_t>(m_dim));
    for (int i = 0; i < m_dim; ++i) out[size_t(i)] = float(sum[size_t(i)] * inv);
    return out;
}

}  // namespace langsvr::synth
