// SPDX-License-Identifier: Apache-2.0
/// @file lexicon_encoder.h
/// @brief A deterministic bag-of-words text encoder for synthetic scenes. It is NOT CLIP.
///
/// Each word maps to a fixed pseudo-random unit vector (a hash of its lower-case spelling seeds
/// a splitmix64 stream, Box-Muller turns it into Gaussians, the result is normalized); a text is
/// the normalized sum of its words. Two texts are similar exactly when they share words, so
/// "red ball" is close to "ball" (cos ~ 0.71) and unrelated to "blue mug" (|cos| ~ 0.05 in
/// 512-d). The synthetic scene uses it to produce "image" features per mask, and the same encoder
/// answers text queries on synthetic scenes, which makes the language pipeline testable without
/// model weights. It knows nothing about meaning: "cup" and "mug" are as unrelated as any pair.
#pragma once

#include <string>
#include <vector>

namespace langsvr::synth {

class LexiconTextEncoder {
public:
    /// `dim` defaults to 512, the CLIP ViT-B/16 width, so the rest of the pipeline sees the same
    /// shapes as with real features. `salt` changes every word vector (0 is the standard lexicon).
    explicit LexiconTextEncoder(int dim = 512, unsigned long long salt = 0);

    /// Unit vector of `text`: lower-cased, split into words on non-alphanumeric characters, the
    /// filler words "a an the of with and in on" dropped (unless nothing else remains), the word
    /// vectors summed (repeats count) and normalized. Throws Error(invalid_argument) if the text
    /// has no words at all.
    std::vector<float> encode(const std::string& text) const;

    /// The unit vector of one already lower-cased word.
    std::vector<float> word_vector(const std::string& word) const;

    /// The words `encode` sums for `text`, in order.
    static std::vector<std::string> words(const std::string& text);

    int dim() const { return m_dim; }

private:
    int m_dim;
    unsigned long long m_salt;
};

}  // namespace langsvr::synth
