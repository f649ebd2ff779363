// SPDX-License-Identifier: Apache-2.0
// The safetensors reader and writer: round trips (F32, F16, BF16, metadata), the half and bfloat16
// conversions, and malformed files — hand-made mutations, every truncation and random byte
// changes — each of which must be a langsvr::Error naming the source, never a crash.
#include <doctest/doctest.h>

#include <bit>
#include <cmath>
#include <cstring>
#include <functional>
#include <limits>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <vector>

#include "clip_fixtures.h"
#include "langsvr/common.h"
#include "langsvr/io/safetensors.h"

using namespace langsvr;

namespace {

std::vector<SafetensorsWriteTensor> sample_tensors() {
    return {{"b.weight", {2, 3}, {1, -2, 3.5f, 0, 1e-3f, -7}, "F32"},
            {"a.half", {4}, {0.5f, -1.25f, 65504.0f, 1e-7f}, "F16"},
            {"c.bf16", {2, 1, 2}, {1.0f, -3.0f, 1e30f, 0.15625f}, "BF16"},
            {"d.scalar", {}, {42.0f}, "F32"},
            {"e.empty", {0, 5}, {}, "F32"}};
}

// A file built from a header given as JSON text and `data_size` data bytes.
std::vector<uint8_t> raw_file(const std::string& header, size_t data_size) {
    std::vector<uint8_t> out(8 + header.size() + data_size, 0);
    const uint64_t n = header.size();
    std::memcpy(out.data(), &n, 8);
    std::memcpy(out.data() + 8, header.data(), header.size());
    return out;
}

// from_bytes must throw langsvr::Error (format_error) whose message names the source and holds
// `fragment`; any other exception fails the test.
void check_malformed(const std::vector<uint8_t>& bytes, const std::string& fragment) {
    INFO("expected: " << fragment);
    bool threw = false;
    try {
        (void)SafetensorsFile::from_bytes(bytes, "bad.safetensors");
    } catch (const Error& e) {
        threw = true;
        INFO("message: " << e.what());
        CHECK(e.status() == Status::format_error);
        CHECK(std::string(e.what()).rfind("bad.safetensors: ", 0) == 0);
        CHECK(std::string(e.what()).find(fragment) != std::string::npos);
    }
    CHECK(threw);
}

// Parses or throws langsvr::Error: anything else (another exception, a crash) is a failure.
// Returns whether it parsed; a parsed file must read every tensor it lists.
bool parses_or_errors(const std::vector<uint8_t>& bytes) {
    try {
        const SafetensorsFile f = SafetensorsFile::from_bytes(bytes, "mutant.safetensors");
        for (const auto& t : f.tensors()) (void)f.read_bytes(t.name);
        return true;
    } catch (const Error&) {
        return false;
    }
}

}  // namespace

TEST_CASE("safetensors: written tensors and metadata read back, from memory and from a file") {
    const std::map<std::string, std::string> meta = {{"heads", "8"}, {"note", "üñí \"quoted\"\nline"}};
    const std::vector<uint8_t> bytes = encode_safetensors(sample_tensors(), meta);
    uint64_t n = 0;
    std::memcpy(&n, bytes.data(), 8);
    CHECK((8 + n) % 8 == 0);  // the data section is 8-byte aligned

    test::TempDir dir;
    write_safetensors(dir.file("x.safetensors"), sample_tensors(), meta);
    for (const SafetensorsFile& f : {SafetensorsFile::from_bytes(bytes, "mem"), SafetensorsFile::open(dir.file("x.safetensors"))}) {
        CHECK(f.metadata() == meta);
        REQUIRE(f.tensors().size() == 5);
        CHECK(f.tensors()[0].name == "a.half");  // sorted by name
        CHECK(f.at("b.weight").shape == std::vector<int64_t>{2, 3});
        CHECK(f.at("b.weight").dtype == "F32");
        CHECK(f.read_floats("b.weight") == std::vector<float>{1, -2, 3.5f, 0, 1e-3f, -7});
        CHECK(f.read_floats("a.half") == std::vector<float>{0.5f, -1.25f, 65504.0f, half_to_float(float_to_half(1e-7f))});
        CHECK(f.read_floats("c.bf16") == std::vector<float>{1.0f, -3.0f, bfloat16_to_float(float_to_bfloat16(1e30f)), 0.15625f});
        CHECK(f.read_floats("d.scalar") == std::vector<float>{42.0f});
        CHECK(f.at("d.scalar").num_elements() == 1);
        CHECK(f.read_floats("e.empty").empty());
        CHECK(f.read_bytes("a.half").size() == 8);
        CHECK(f.find("nope") == nullptr);
    }
    const SafetensorsFile f = SafetensorsFile::from_bytes(bytes, "mem.safetensors");
    bool threw = false;
    try {
        (void)f.at("missing.weight");
    } catch (const Error& e) {
        threw = true;
        CHECK(e.status() == Status::not_found);
        CHECK(std::string(e.what()) == "mem.safetensors: no tensor 'missing.weight'");
    }
    CHECK(threw);
    CHECK(SafetensorsFile::from_bytes(encode_safetensors({}), "empty").tensors().empty());
}

TEST_CASE("safetensors: F64 and integer tensors written by hand; only floats convert") {
    std::vector<uint8_t> bytes = raw_file(R"({"d":{"dtype":"F64","shape":[2],"data_offsets":[0,16]},"i":{"dtype":"I64","shape":[1],"data_offsets":[16,24]}})", 24);
    const double values[2] = {0.1, -2.5};
    std::memcpy(bytes.data() + bytes.size() - 24, values, 16);
    const SafetensorsFile f = SafetensorsFile::from_bytes(bytes, "mixed.safetensors");
    CHECK(f.read_floats("d") == std::vector<float>{0.1f, -2.5f});
    CHECK(f.read_bytes("i").size() == 8);
    LANGSVR_CHECK_ERROR_CONTAINS(f.read_floats("i"), "mixed.safetensors: tensor 'i' is I64, not a float type");
}

TEST_CASE("safetensors: half and bfloat16 conversions round to nearest even and round-trip exactly") {
    for (uint32_t h = 0; h < 65536; ++h) {
        const float f = half_to_float(uint16_t(h));
        if (std::isnan(f)) CHECK(std::isnan(half_to_float(float_to_half(f))));
        else if (float_to_half(f) != h) FAIL("half " << h << " -> " << f << " -> " << float_to_half(f));
        const float b = bfloat16_to_float(uint16_t(h));
        if (std::isnan(b)) CHECK(std::isnan(bfloat16_to_float(float_to_bfloat16(b))));
        else if (float_to_bfloat16(b) != h) FAIL("bfloat16 " << h);
    }
    CHECK(half_to_float(0x3C00) == 1.0f);
    CHECK(half_to_float(0x0001) == std::ldexp(1.0f, -24));  // smallest subnormal
    CHECK(float_to_half(1.0f + std::ldexp(1.0f, -11)) == 0x3C00);        // tie -> even (down)
    CHECK(float_to_half(1.0f + 3 * std::ldexp(1.0f, -11)) == 0x3C02);    // tie -> even (up)
    CHECK(float_to_half(65519.0f) == 0x7BFF);
    CHECK(float_to_half(65520.0f) == 0x7C00);  // rounds to infinity
    CHECK(float_to_half(-1e10f) == 0xFC00);
    CHECK(float_to_half(std::ldexp(1.0f, -25)) == 0x0000);                // tie between 0 and the smallest subnormal
    CHECK(float_to_half(std::ldexp(1.0f, -25) * 1.01f) == 0x0001);
    CHECK(float_to_half(std::ldexp(1.0f, -14) * (1 - std::ldexp(1.0f, -12))) == 0x0400);  // subnormal rounding up to normal
    CHECK(float_to_bfloat16(1.0f + std::ldexp(1.0f, -8)) == 0x3F80);      // tie -> even
    CHECK(float_to_bfloat16(1.0f + 3 * std::ldexp(1.0f, -8)) == 0x3F82);
    // Random floats: the result is the nearest half (within half an ulp of the rounded value).
    std::mt19937_64 rng(3);
    for (int i = 0; i < 100000; ++i) {
        const float f = std::bit_cast<float>(uint32_t(rng()) & 0xC7FFFFFFu);  // magnitudes below 2^16
        if (!std::isfinite(f)) continue;
        const float r = half_to_float(float_to_half(f));
        const uint16_t h = float_to_half(f);
        const float up = half_to_float(uint16_t(h + 1)), down = half_to_float(uint16_t(h - 1));
        if ((h & 0x7FFF) != 0 && (h & 0x7FFF) < 0x7BFF)
            CHECK((std::fabs(double(f) - r) <= std::fabs(double(f) - up) && std::fabs(double(f) - r) <= std::fabs(double(f) - down)));
    }
}

TEST_CASE("safetensors: the writer refuses bad input") {
    LANGSVR_CHECK_ERROR_CONTAINS(encode_safetensors({{"a", {2}, {1.0f}, "F32"}}), "has 1 values for a shape of 2");
    LANGSVR_CHECK_ERROR_CONTAINS(encode_safetensors({{"a", {1}, {1.0f}, "F32"}, {"a", {1}, {1.0f}, "F32"}}), "repeated");
    LANGSVR_CHECK_ERROR_CONTAINS(encode_safetensors({{"__metadata__", {1}, {1.0f}, "F32"}}), "reserved");
    LANGSVR_CHECK_ERROR_CONTAINS(encode_safetensors({{"a", {1}, {1.0f}, "I32"}}), "dtype 'I32'");
    LANGSVR_CHECK_ERROR_CONTAINS(encode_safetensors({{"a", {-1}, {}, "F32"}}), "negative dimension");
    LANGSVR_CHECK_ERROR_CONTAINS(encode_safetensors({}, {{"k", "bad \xFF utf8"}}), "not valid UTF-8");
}

TEST_CASE("safetensors: malformed files are errors naming the file and the problem") {
    const std::string t1 = R"("a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]})";
    auto one = [&](const std::string& entry, size_t data = 8) { return raw_file("{" + entry + "}", data); };
    auto with_len = [](std::vector<uint8_t> b, uint64_t n) {
        std::memcpy(b.data(), &n, 8);
        return b;
    };

    check_malformed({}, "too short for a safetensors file");
    check_malformed(std::vector<uint8_t>(7, 0), "too short");
    check_malformed(with_len(one(t1), 1000), "header length 1000 exceeds the file");
    check_malformed(with_len(one(t1), uint64_t(1) << 63), "exceeds the file");
    check_malformed(with_len(one(t1), 0), "does not begin with '{'");
    check_malformed(raw_file(R"([{"a":1}])", 0), "does not begin with '{'");
    check_malformed(raw_file(R"({"a":{"dtype":"F32",)", 0), "not valid JSON");
    check_malformed(raw_file("{\"a\xFF\":{}}", 0), "not valid JSON");
    check_malformed(raw_file(std::string(100, '{') + std::string(100, '}'), 0), "nests deeper than");
    check_malformed(one(R"("a":{"dtype":"F33","shape":[2],"data_offsets":[0,8]})"), "tensor 'a': unknown dtype 'F33'");
    check_malformed(one(R"("a":{"dtype":4,"shape":[2],"data_offsets":[0,8]})"), "tensor 'a': no dtype string");
    check_malformed(one(R"("a":{"dtype":"F32","data_offsets":[0,8]})"), "tensor 'a': no shape array");
    check_malformed(one(R"("a":{"dtype":"F32","shape":[-2],"data_offsets":[0,8]})"), "shape entry is not a non-negative integer: -2");
    check_malformed(one(R"("a":{"dtype":"F32","shape":[2.5],"data_offsets":[0,8]})"), "not a non-negative integer: 2.5");
    check_malformed(one(R"("a":{"dtype":"F32","shape":[2]})"), "tensor 'a': data_offsets is not a [begin, end] pair");
    check_malformed(one(R"("a":{"dtype":"F32","shape":[2],"data_offsets":[0]})"), "data_offsets is not a [begin, end] pair");
    check_malformed(one(R"("a":{"dtype":"F32","shape":[2],"data_offsets":[8,0]})"), "end before they begin");
    check_malformed(one(R"("a":{"dtype":"F32","shape":[2],"data_offsets":[0,16]})"), "lie beyond the 8-byte data section");
    check_malformed(one(R"("a":{"dtype":"F32","shape":[3],"data_offsets":[0,8]})"), "shape [3] of F32 needs 12 bytes but data_offsets [0, 8] hold 8");
    check_malformed(one(R"("a":{"dtype":"F16","shape":[2],"data_offsets":[0,8]})"), "needs 4 bytes");
    check_malformed(one(R"("a":{"dtype":"F32","shape":[4611686018427387904,4611686018427387904],"data_offsets":[0,8]})"), "is too large");
    check_malformed(one(R"("a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},"b":{"dtype":"F32","shape":[1],"data_offsets":[4,8]})"),
                    "tensors 'a' and 'b' overlap");
    check_malformed(one(R"("a":{"dtype":"F32","shape":[1],"data_offsets":[4,8]})"), "data bytes [0, 4) belong to no tensor");
    check_malformed(one(t1, 12), "data bytes [8, 12) after the last tensor belong to no tensor");
    check_malformed(one(R"("a":[1,2])"), "tensor 'a': entry is not an object");
    check_malformed(one(t1 + R"(,"__metadata__":[1])"), "__metadata__ is not an object");
    check_malformed(one(t1 + R"(,"__metadata__":{"heads":8})"), "__metadata__ value of 'heads' is not a string");
    check_malformed(raw_file("{}", 4), "data bytes [0, 4) after the last tensor");

    // Every truncation of a valid file, and the same checks through open() on disk.
    const std::vector<uint8_t> good = encode_safetensors(sample_tensors(), {{"k", "v"}});
    for (size_t len = 0; len < good.size(); ++len) {
        const std::vector<uint8_t> cut(good.begin(), good.begin() + std::ptrdiff_t(len));
        if (parses_or_errors(cut)) FAIL("a file cut to " << len << " of " << good.size() << " bytes parsed");
    }
    test::TempDir dir;
    const std::string path = dir.file("cut.safetensors");
    test::write_file(path, std::string(good.begin(), good.begin() + std::ptrdiff_t(good.size() - 3)));
    LANGSVR_CHECK_ERROR_CONTAINS(SafetensorsFile::open(path), path + ": tensor 'd.scalar': data_offsets [40, 44] lie beyond the 41-byte data section");
    test::write_file(path, "");
    LANGSVR_CHECK_ERROR_CONTAINS(SafetensorsFile::open(path), path + ": 0 bytes: too short");
    LANGSVR_CHECK_ERROR_CONTAINS(SafetensorsFile::open(dir.file("absent.safetensors")), "absent.safetensors: file not found");
}

TEST_CASE("safetensors: random byte changes in the header parse or give an Error, never a crash") {
    const std::vector<uint8_t> good = encode_safetensors(sample_tensors(), {{"heads", "8"}});
    uint64_t n = 0;
    std::memcpy(&n, good.data(), 8);
    std::mt19937_64 rng(17);
    const char interesting[] = "{}[]\",:0123456789-.eE \\tfnu";
    int parsed = 0;
    for (int trial = 0; trial < 3000; ++trial) {
        std::vector<uint8_t> b = good;
        const int changes = 1 + int(rng() % 3);
        for (int c = 0; c < changes; ++c) {
            const size_t at = rng() % (8 + n);  // the length field or the header text
            b[at] = rng() % 2 ? uint8_t(rng()) : uint8_t(interesting[rng() % (sizeof interesting - 1)]);
        }
        parsed += parses_or_errors(b) ? 1 : 0;
    }
    MESSAGE(parsed << " of 3000 mutated headers still parsed (e.g. changed digits of a value)");
}

TEST_CASE("safetensors: the reference CLIP files validate") {
    if (test::clip_dir().empty()) {
        MESSAGE("skipped: no CLIP data under LANGSVR_SHARED_DIR");
        return;
    }
    const SafetensorsFile f = SafetensorsFile::open((test::clip_dir() / "reference" / "tiny_quickgelu_fp16.safetensors").string());
    CHECK(f.metadata().at("layout") == "open_clip text tower");
    CHECK(f.at("token_embedding.weight").shape == std::vector<int64_t>{49408, 32});
    CHECK(f.at("token_embedding.weight").dtype == "F16");
    CHECK(f.read_floats("text_projection").size() == 32 * 16);
}
