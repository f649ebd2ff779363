// SPDX-License-Identifier: Apache-2.0
#include <doctest/doctest.h>

#include <cmath>
#include <string>
#include <vector>

#include "langsvr/synth/lexicon_encoder.h"
#include "test_support.h"

using langsvr::synth::LexiconTextEncoder;

namespace {

double cosine(const std::vector<float>& a, const std::vector<float>& b) {
    double s = 0;
    for (size_t i = 0; i < a.size(); ++i) s += double(a[i]) * b[i];
    return s;
}

double norm2(const std::vector<float>& a) { return std::sqrt(cosine(a, a)); }

}  // namespace

TEST_CASE("lexicon encoder: unit norm, 512-d, deterministic across instances") {
    const LexiconTextEncoder a, b;
    CHECK(a.dim() == 512);
    for (const char* text : {"red ball", "blue mug", "glass of water", "x", "wooden table 2"}) {
        const auto va = a.encode(text), vb = b.encode(text);
        REQUIRE(va.size() == 512);
        CHECK(norm2(va) == doctest::Approx(1.0).epsilon(1e-5));
        CHECK(va == vb);  // bit-identical
    }
    // A different salt is a different lexicon.
    CHECK(LexiconTextEncoder(512, 7).encode("ball") != a.encode("ball"));
    CHECK(LexiconTextEncoder(64).encode("ball").size() == 64);
}

TEST_CASE("lexicon encoder: similarity follows shared words") {
    const LexiconTextEncoder enc;
    const auto red_ball = enc.encode("red ball"), ball = enc.encode("ball"), blue_mug = enc.encode("blue mug");
    const double c_ball = cosine(red_ball, ball), c_mug = cosine(red_ball, blue_mug);
    CHECK(c_ball > 0.6);  // ~ 1/sqrt(2) plus chance overlap
    CHECK(c_ball > c_mug + 0.4);
    CHECK(std::abs(c_mug) < 0.2);
    // Unrelated single words are near-orthogonal in 512-d (std of the cosine ~ 0.044).
    const std::vector<std::string> words = {"ball", "mug", "table", "vase", "book", "cone", "cube", "floor",
                                            "wall", "object", "things", "stuff", "texture", "water"};
    for (size_t i = 0; i < words.size(); ++i)
        for (size_t j = i + 1; j < words.size(); ++j) {
            INFO(words[i] << " vs " << words[j]);
            CHECK(std::abs(cosine(enc.encode(words[i]), enc.encode(words[j]))) < 0.2);
        }
}

TEST_CASE("lexicon encoder: normalization of the text") {
    const LexiconTextEncoder enc;
    CHECK(enc.encode("Red-Ball!") == enc.encode("red ball"));
    CHECK(enc.encode("  a red   ball ") == enc.encode("red ball"));           // filler word dropped
    CHECK(enc.encode("glass of water") == enc.encode("water, glass"));        // bag of words
    CHECK(LexiconTextEncoder::words("The Glass of WATER") == std::vector<std::string>{"glass", "water"});
    CHECK(LexiconTextEncoder::words("of the") == std::vector<std::string>{"of", "the"});  // only fillers: kept
    // A repeated word weighs twice: closer to "red" than "red ball" is.
    CHECK(cosine(enc.encode("red red ball"), enc.encode("red")) > cosine(enc.encode("red ball"), enc.encode("red")));
    LANGSVR_CHECK_ERROR_CONTAINS(enc.encode(" ,;- "), "no words");
    LANGSVR_CHECK_ERROR_CONTAINS(LexiconTextEncoder(0), "dimension");
}

TEST_CASE("lexicon encoder: word vectors are fixed (hash, splitmix64, Box-Muller)") {
    // Golden values guard against accidental changes of the lexicon: stored features and
    // queries of synthetic scenes must keep matching across versions and platforms.
    const LexiconTextEncoder enc;
    const auto v = enc.word_vector("ball");
    REQUIRE(v.size() == 512);
    CHECK(norm2(v) == doctest::Approx(1.0).epsilon(1e-6));
    CHECK(v[0] == doctest::Approx(0.0186684).epsilon(1e-4));
    CHECK(v[1] == doctest::Approx(-0.0293001).epsilon(1e-4));
    CHECK(v[2] == doctest::Approx(0.0948389).epsilon(1e-4));
}
