// SPDX-License-Identifier: Apache-2.0
// The CLIP tokenizer against OpenCLIP's ids for the shared reference strings (punctuation,
// digits, contractions, accents, CJK, emoji, HTML entities, case, white space, truncation), plus
// the cleaning and pre-tokenizer rules on their own and round trips on random words.
#include <doctest/doctest.h>

#include <random>
#include <string>
#include <vector>

#include "clip_fixtures.h"
#include "langsvr/common.h"
#include "langsvr/language/clip_tokenizer.h"

using namespace langsvr;

TEST_CASE("clip tokenizer: 'a photo of a cat' is 49406 320 1125 539 320 2368 49407") {
    const ClipTokenizer* t = test::clip_tokenizer_or_skip();
    if (!t) return;
    CHECK(t->tokenize("a photo of a cat") == std::vector<int32_t>{49406, 320, 1125, 539, 320, 2368, 49407});
    CHECK(t->encode("a photo of a cat") == std::vector<int32_t>{320, 1125, 539, 320, 2368});
    CHECK(t->decode(t->encode("A  Photo of a CAT")) == "a photo of a cat ");
}

TEST_CASE("clip tokenizer: every reference string gives OpenCLIP's ids") {
    const ClipTokenizer* t = test::clip_tokenizer_or_skip();
    const nlohmann::json* ref = test::clip_reference_or_skip();
    if (!t || !ref) return;
    REQUIRE((*ref)["strings"].size() == 25);
    for (const auto& s : (*ref)["strings"]) {
        const std::string text = s["text"];
        INFO("text: '" << text << "'");
        CHECK(t->tokenize(text) == s["ids"].get<std::vector<int32_t>>());
    }
}

TEST_CASE("clip tokenizer: truncation keeps the end token, empty text is start + end") {
    const ClipTokenizer* t = test::clip_tokenizer_or_skip();
    if (!t) return;
    std::string long_text;
    for (int i = 0; i < 200; ++i) long_text += "cat ";
    const std::vector<int32_t> ids = t->tokenize(long_text);
    REQUIRE(ids.size() == 77);
    CHECK(ids.front() == ClipTokenizer::kStartToken);
    CHECK(ids.back() == ClipTokenizer::kEndToken);
    CHECK(ids[75] == 2368);
    CHECK(t->tokenize(long_text, 5) == std::vector<int32_t>{49406, 2368, 2368, 2368, 49407});
    CHECK(t->tokenize("") == std::vector<int32_t>{49406, 49407});
    CHECK(t->tokenize(" \t\n ") == std::vector<int32_t>{49406, 49407});
    LANGSVR_CHECK_ERROR_CONTAINS(t->tokenize("cat", 1), "context length");
    // Special tokens written in the text are the special tokens, as in OpenCLIP.
    CHECK(t->tokenize("cat <|endoftext|>") == std::vector<int32_t>{49406, 2368, 49407, 49407});
    LANGSVR_CHECK_ERROR_CONTAINS(t->decode({49408}), "out of range");
}

TEST_CASE("clip tokenizer: cleaning unescapes HTML twice, collapses white space and lower-cases") {
    CHECK(clip_clean_text("  Hello \t\n  World  ") == "hello world");
    CHECK(clip_clean_text("&amp;lt;b&amp;gt;") == "<b>");              // unescaped twice
    CHECK(clip_clean_text("&amp;amp;amp;") == "&amp;");                 // but not three times
    CHECK(clip_clean_text("caf&eacute; &#233; &#xE9; &eacutex") == "café é é éx");
    CHECK(clip_clean_text("&notanentity; &hellip &hellip;") == "¬anentity; &hellip …");
    CHECK(clip_clean_text("&#128; &#0; &#1;x &#x110000;") == "€ \xEF\xBF\xBD x \xEF\xBF\xBD");
    CHECK(clip_clean_text("a&nbsp;b\xE3\x80\x80" "c") == "a b c");     // no-break and ideographic spaces
    CHECK(clip_clean_text("ÄÖÜ ÀÉÎ ĲŒ ΑΒΓ ДЖЯ Ǆ") == "äöü àéî ĳœ αβγ джя ǆ");
    CHECK(clip_clean_text("ΟΔΟΣ Σ") == "οδος σ");                        // final sigma
    CHECK(clip_clean_text("\xC4\xB0") == "i\xCC\x87");                   // U+0130 lower-cases to two code points
    CHECK(clip_clean_text("bad \xFF\xC0 utf8") == "bad \xEF\xBF\xBD\xEF\xBF\xBD utf8");
}

TEST_CASE("clip tokenizer: the pre-tokenizer's pieces") {
    using V = std::vector<std::string>;
    CHECK(clip_pre_tokenize("don't touch it's") == V{"don", "'t", "touch", "it", "'s"});
    CHECK(clip_pre_tokenize("we'll they're i'd") == V{"we", "'ll", "they", "'re", "i", "'d"});
    CHECK(clip_pre_tokenize("7.5 cm. 42") == V{"7", ".", "5", "cm", ".", "4", "2"});
    CHECK(clip_pre_tokenize("3d!?' x") == V{"3", "d", "!?'", "x"});
    CHECK(clip_pre_tokenize("!'s") == V{"!'", "s"});
    CHECK(clip_pre_tokenize("café 日本語のテキスト") == V{"café", "日本語のテキスト"});
    CHECK(clip_pre_tokenize("a\xF0\x9F\x99\x82\xF0\x9F\x99\x82" "b") == V{"a", "\xF0\x9F\x99\x82\xF0\x9F\x99\x82", "b"});
    CHECK(clip_pre_tokenize("x<|endoftext|>y") == V{"x", "<|endoftext|>", "y"});
    CHECK(clip_pre_tokenize("٣½") == V{"٣", "½"});  // Arabic-Indic digit, vulgar fraction: both \p{N}
}

TEST_CASE("clip tokenizer: random words decode back to themselves") {
    const ClipTokenizer* t = test::clip_tokenizer_or_skip();
    if (!t) return;
    std::mt19937_64 rng(7);
    const std::string alphabet = "abcdefghijklmnopqrstuvwxyz";
    for (int trial = 0; trial < 300; ++trial) {
        std::string word;
        const int len = 1 + int(rng() % 14);
        for (int i = 0; i < len; ++i) word += alphabet[rng() % alphabet.size()];
        const std::vector<int32_t> ids = t->encode(word);
        INFO("word: " << word);
        REQUIRE(!ids.empty());
        CHECK(ids.size() <= word.size());
        for (int32_t id : ids) CHECK((id >= 0 && id < ClipTokenizer::kStartToken));
        CHECK(t->decode(ids) == word + " ");
    }
}

TEST_CASE("clip tokenizer: malformed merge lists are errors naming the source") {
    LANGSVR_CHECK_ERROR_CONTAINS(ClipTokenizer::from_text("#version: 0.2\ni n\nt h\n", "tiny.txt"), "tiny.txt: merge list holds 2 merges");
    LANGSVR_CHECK_ERROR_CONTAINS(ClipTokenizer::from_text("#version: 0.2\ni n\nthree symbols here\n", "bad.txt"), "bad.txt: merge list line 3");
    LANGSVR_CHECK_ERROR_CONTAINS(ClipTokenizer::from_file("/nonexistent/bpe.txt.gz"), "/nonexistent/bpe.txt.gz");
    test::TempDir dir;
    const std::string bad_gz = dir.file("bad.txt.gz");
    test::write_file(bad_gz, std::string("\x1f\x8b\x08\x00garbage-after-the-gzip-magic", 32));
    bool threw = false;
    try {
        (void)ClipTokenizer::from_file(bad_gz);
    } catch (const Error& e) {
        threw = true;
        CHECK(std::string(e.what()).find(bad_gz) != std::string::npos);
    }
    CHECK(threw);
}
