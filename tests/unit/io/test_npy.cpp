// SPDX-License-Identifier: Apache-2.0
#include <cstring>

#include "io_fixtures.h"
#include "langsvr/io/npy.h"

using namespace langsvr;
using namespace langsvr::test;

namespace {

template <class T>
NpyArray make_array(const std::string& dtype, std::vector<int64_t> shape, const std::vector<T>& values) {
    NpyArray a;
    a.dtype = dtype;
    a.shape = std::move(shape);
    a.bytes.resize(values.size() * sizeof(T));
    std::memcpy(a.bytes.data(), values.data(), a.bytes.size());
    return a;
}

// A .npy file with a hand-written header, for the malformed cases.
std::string npy_bytes(const std::string& dict, const std::string& data, int major = 1, int declared_len = -1) {
    std::string s = "\x93NUMPY";
    s.push_back(char(major));
    s.push_back('\0');
    const uint32_t len = declared_len >= 0 ? uint32_t(declared_len) : uint32_t(dict.size());
    if (major == 1) {
        s.push_back(char(len & 0xFF));
        s.push_back(char(len >> 8));
    } else {
        for (int k = 0; k < 4; ++k) s.push_back(char((len >> (8 * k)) & 0xFF));
    }
    return s + dict + data;
}

}  // namespace

TEST_CASE("npy float32 and int32 round trips") {
    TempDir dir;
    const std::vector<float> f{0.5f, -1.25f, 3e10f, 1e-30f, 0.0f, 7.0f};
    write_npy(dir.file("f.npy"), {2, 3}, f.data());
    const NpyArray a = read_npy(dir.file("f.npy"));
    CHECK(a.dtype == "<f4");
    CHECK(a.shape == std::vector<int64_t>{2, 3});
    CHECK(npy_as_float(a) == f);
    CHECK((read_all(dir.file("f.npy")).size() - 6 * sizeof(float)) % 64 == 0);  // data aligned like NumPy writes it

    const std::vector<int32_t> i{-5, 0, 7, 2147483647, -2147483647 - 1};
    write_npy(dir.file("i.npy"), {5}, i.data());
    const NpyArray b = read_npy(dir.file("i.npy"));
    CHECK(b.dtype == "<i4");
    CHECK(b.shape == std::vector<int64_t>{5});
    CHECK(npy_as_int32(b) == i);
    CHECK(npy_as_float(b)[2] == 7.0f);

    // 0-d and empty arrays.
    const float one = 4.5f;
    write_npy(dir.file("s.npy"), {}, &one);
    CHECK(npy_as_float(read_npy(dir.file("s.npy"))) == std::vector<float>{4.5f});
    write_npy(dir.file("e.npy"), {0, 3}, static_cast<const float*>(nullptr));
    const NpyArray e = read_npy(dir.file("e.npy"));
    CHECK(e.shape == std::vector<int64_t>{0, 3});
    CHECK(npy_as_float(e).empty());
}

TEST_CASE("npy round trips for every dtype") {
    TempDir dir;
    SUBCASE("<f2 converts to float") {
        // 1.0, -2.0, 0.5, 65504 (max half), smallest subnormal 2^-24, +inf
        const std::vector<uint16_t> h{0x3C00, 0xC000, 0x3800, 0x7BFF, 0x0001, 0x7C00};
        write_npy(dir.file("h.npy"), make_array("<f2", {6}, h));
        const auto v = npy_as_float(read_npy(dir.file("h.npy")));
        REQUIRE(v.size() == 6);
        CHECK(v[0] == 1.0f);
        CHECK(v[1] == -2.0f);
        CHECK(v[2] == 0.5f);
        CHECK(v[3] == 65504.0f);
        CHECK(v[4] == std::ldexp(1.0f, -24));
        CHECK(std::isinf(v[5]));
        CHECK_THROWS_AS(npy_as_int32(read_npy(dir.file("h.npy"))), Error);
    }
    SUBCASE("<i8") {
        const std::vector<int64_t> v{-3, 0, 1LL << 40, 42};
        write_npy(dir.file("l.npy"), make_array("<i8", {2, 2}, v));
        const NpyArray a = read_npy(dir.file("l.npy"));
        CHECK(a.dtype == "<i8");
        CHECK(npy_as_float(a) == std::vector<float>{-3.0f, 0.0f, float(1LL << 40), 42.0f});
        LANGSVR_CHECK_ERROR_CONTAINS(npy_as_int32(a), "l.npy");  // 2^40 does not fit
        const std::vector<int64_t> small{-3, 0, 5, 42};
        write_npy(dir.file("l2.npy"), make_array("<i8", {4}, small));
        CHECK(npy_as_int32(read_npy(dir.file("l2.npy"))) == std::vector<int32_t>{-3, 0, 5, 42});
    }
    SUBCASE("|u1") {
        const std::vector<uint8_t> v{0, 1, 200, 255};
        write_npy(dir.file("u.npy"), make_array("|u1", {1, 4}, v));
        const NpyArray a = read_npy(dir.file("u.npy"));
        CHECK(a.dtype == "|u1");
        CHECK(npy_as_int32(a) == std::vector<int32_t>{0, 1, 200, 255});
        CHECK(npy_as_float(a) == std::vector<float>{0, 1, 200, 255});
    }
    SUBCASE("<u2") {
        const std::vector<uint16_t> v{0, 65535, 1234};
        write_npy(dir.file("w.npy"), make_array("<u2", {3}, v));
        const NpyArray a = read_npy(dir.file("w.npy"));
        CHECK(a.dtype == "<u2");
        CHECK(npy_as_int32(a) == std::vector<int32_t>{0, 65535, 1234});
        CHECK(npy_as_float(a) == std::vector<float>{0, 65535, 1234});
    }
    SUBCASE("<f8") {
        const std::vector<double> v{0.25, -8.0};
        write_npy(dir.file("d.npy"), make_array("<f8", {2}, v));
        CHECK(npy_as_float(read_npy(dir.file("d.npy"))) == std::vector<float>{0.25f, -8.0f});
    }
}

TEST_CASE("npy headers: versions, spellings, and malformed files") {
    TempDir dir;
    const std::string four_floats(16, '\0');
    // Version 2.0 header, double quotes, no trailing comma, extra spaces.
    write_file(dir.file("v2.npy"), npy_bytes("{\"descr\": \"<f4\", \"shape\": (2, 2), \"fortran_order\": False}   \n", four_floats, 2));
    const NpyArray a = read_npy(dir.file("v2.npy"));
    CHECK(a.shape == std::vector<int64_t>{2, 2});
    CHECK(npy_as_float(a) == std::vector<float>{0, 0, 0, 0});
    // One-element tuple "(4,)".
    write_file(dir.file("t.npy"), npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': (4,), }\n", four_floats));
    CHECK(read_npy(dir.file("t.npy")).shape == std::vector<int64_t>{4});

    write_file(dir.file("fortran.npy"), npy_bytes("{'descr': '<f4', 'fortran_order': True, 'shape': (2, 2), }\n", four_floats));
    try {
        (void)read_npy(dir.file("fortran.npy"));
        FAIL("expected an error");
    } catch (const Error& e) {
        CHECK(e.status() == Status::unsupported);
        CHECK(std::string(e.what()).find("fortran.npy") != std::string::npos);
    }
    // Header length larger than the file.
    write_file(dir.file("liar.npy"), npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 2), }\n", four_floats, 1, 60000));
    try {
        (void)read_npy(dir.file("liar.npy"));
        FAIL("expected an error");
    } catch (const Error& e) {
        CHECK(e.status() == Status::format_error);
        CHECK(std::string(e.what()).find("liar.npy") != std::string::npos);
    }
    // Header length shorter than the dict: the dict is cut off.
    write_file(dir.file("short.npy"), npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 2), }\n", four_floats, 1, 20));
    LANGSVR_CHECK_ERROR_CONTAINS(read_npy(dir.file("short.npy")), "short.npy");
    // Shape promising more data than the file holds.
    write_file(dir.file("trunc.npy"), npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': (100, 2), }\n", four_floats));
    LANGSVR_CHECK_ERROR_CONTAINS(read_npy(dir.file("trunc.npy")), "trunc.npy");
    // Absurd shape that would overflow a 64-bit byte count.
    write_file(dir.file("huge.npy"), npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': (4294967296, 4294967296, 16), }\n", four_floats));
    LANGSVR_CHECK_ERROR_CONTAINS(read_npy(dir.file("huge.npy")), "huge.npy");
    write_file(dir.file("be.npy"), npy_bytes("{'descr': '>f4', 'fortran_order': False, 'shape': (4,), }\n", four_floats));
    LANGSVR_CHECK_ERROR_CONTAINS(read_npy(dir.file("be.npy")), "be.npy");
    write_file(dir.file("obj.npy"), npy_bytes("{'descr': '|O', 'fortran_order': False, 'shape': (4,), }\n", four_floats));
    LANGSVR_CHECK_ERROR_CONTAINS(read_npy(dir.file("obj.npy")), "obj.npy");
    write_file(dir.file("rec.npy"), npy_bytes("{'descr': [('a', '<f4')], 'fortran_order': False, 'shape': (4,), }\n", four_floats));
    LANGSVR_CHECK_ERROR_CONTAINS(read_npy(dir.file("rec.npy")), "rec.npy");
    write_file(dir.file("noshape.npy"), npy_bytes("{'descr': '<f4', 'fortran_order': False}\n", four_floats));
    LANGSVR_CHECK_ERROR_CONTAINS(read_npy(dir.file("noshape.npy")), "noshape.npy");
    write_file(dir.file("magic.npy"), "PK\x03\x04 this is a zip");
    LANGSVR_CHECK_ERROR_CONTAINS(read_npy(dir.file("magic.npy")), "magic.npy");
    write_file(dir.file("empty.npy"), "");
    LANGSVR_CHECK_ERROR_CONTAINS(read_npy(dir.file("empty.npy")), "empty.npy");
    LANGSVR_CHECK_ERROR_CONTAINS(read_npy(dir.file("absent.npy")), "absent.npy");

    // Every truncation of a valid file fails cleanly.
    const std::vector<float> f{1, 2, 3, 4, 5, 6};
    write_npy(dir.file("ok.npy"), {3, 2}, f.data());
    const std::string bytes = read_all(dir.file("ok.npy"));
    for (size_t n = 0; n < bytes.size(); ++n) {
        write_file(dir.file("cut.npy"), bytes.substr(0, n));
        LANGSVR_CHECK_ERROR_CONTAINS(read_npy(dir.file("cut.npy")), "cut.npy");
    }
    // Writing with inconsistent sizes is an invalid argument.
    NpyArray bad = make_array<float>("<f4", {3}, {1.0f});
    LANGSVR_CHECK_ERROR_CONTAINS(write_npy(dir.file("bad.npy"), bad), "bad.npy");
}

TEST_CASE("parse_npy reads a buffer as read_npy reads the file") {
    TempDir dir;
    const std::vector<float> f{1.5f, -2.0f, 0.25f};
    write_npy(dir.file("f.npy"), {3}, f.data());
    const std::string bytes = read_all(dir.file("f.npy"));
    const NpyArray a = parse_npy(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size(), "buffer.npy");
    CHECK(a.source == "buffer.npy");
    CHECK(a.shape == std::vector<int64_t>{3});
    CHECK(npy_as_float(a) == f);
    LANGSVR_CHECK_ERROR_CONTAINS(parse_npy(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size() - 1, "buffer.npy"),
                                 "buffer.npy: truncated npy data");
    LANGSVR_CHECK_ERROR_CONTAINS(parse_npy(nullptr, 0, "buffer.npy"), "buffer.npy: empty file");
}
