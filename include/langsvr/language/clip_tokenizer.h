// SPDX-License-Identifier: Apache-2.0
/// @file clip_tokenizer.h
/// @brief CLIP's byte-level BPE tokenizer (OpenCLIP's SimpleTokenizer with its default cleaning).
///
/// text -> clean (HTML entities unescaped twice, white space collapsed and stripped, lower case)
///      -> pre-tokenize (<|startoftext|>, <|endoftext|>, 's 't 're 've 'm 'll 'd, runs of letters,
///         single digits, runs of other non-space characters)
///      -> UTF-8 bytes of each piece, byte-pair merged by the merge list's ranks -> token ids.
/// tokenize() frames the ids with 49406 ... 49407 in CLIP's 77-token context. docs/clip.md lists
/// what differs from OpenCLIP (ftfy is not applied, a subset of named HTML entities).
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

namespace langsvr {

class ClipTokenizer {
public:
    static constexpr int kNumMerges = 48894;  ///< CLIP uses the first 48894 merges of its list
    static constexpr int kVocabSize = 49408;  ///< 256 bytes + 256 bytes with </w> + merges + 2
    static constexpr int32_t kStartToken = 49406;
    static constexpr int32_t kEndToken = 49407;
    static constexpr int kContextLength = 77;

    /// Reads a merge list: gzip (bpe_simple_vocab_16e6.txt.gz) or plain text, detected by its
    /// first bytes. Error(io_error) if unreadable, Error(format_error) if malformed or holding
    /// fewer than kNumMerges merges.
    static ClipTokenizer from_file(const std::string& path);
    /// The same from the list's text, whose first line (a version header) is skipped as CLIP
    /// does. `source` names it in messages (e.g. the model file that carries it).
    static ClipTokenizer from_text(std::string_view merges_text, const std::string& source);

    /// BPE ids of `text` after cleaning, without start/end tokens and without truncation.
    std::vector<int32_t> encode(const std::string& text) const;
    /// kStartToken, the ids, kEndToken; longer than `context_length` is cut to it with the last
    /// id replaced by kEndToken (OpenCLIP's truncation). Not padded.
    std::vector<int32_t> tokenize(const std::string& text, int context_length = kContextLength) const;
    /// The text of `ids` ("</w>" as a space, special tokens spelled out); for messages and tests.
    /// Bytes that do not form UTF-8 come back as they are. Error(invalid_argument) for ids out of range.
    std::string decode(const std::vector<int32_t>& ids) const;

private:
    ClipTokenizer() = default;
    // Appends the ids of one pre-tokenized piece (UTF-8 bytes).
    void bpe(std::string_view piece, std::vector<int32_t>& out) const;
    // `max_ids` >= 0 stops once that many ids exist: truncation never needs the rest.
    std::vector<int32_t> encode_ids(const std::string& text, size_t max_ids) const;

    std::vector<std::string> m_vocab;  ///< id -> symbol (byte-level characters, UTF-8)
    int32_t m_byte_id[256] = {};       ///< byte -> id of its one-byte symbol; +256 for the "</w>" form
    struct Merge {
        int32_t rank;
        int32_t merged;
    };
    std::unordered_map<uint64_t, Merge> m_merges;  ///< (left id << 32 | right id) -> rank and result
};

/// OpenCLIP's text cleaning as used before tokenizing: HTML unescaped twice, runs of white space
/// to one space, stripped, lower-cased (Unicode, as Python's str.lower). Invalid UTF-8 bytes
/// become U+FFFD.
std::string clip_clean_text(const std::string& text);
/// The pre-tokenizer's pieces of already cleaned text, in order.
std::vector<std::string> clip_pre_tokenize(const std::string& cleaned);

}  // namespace langsvr
