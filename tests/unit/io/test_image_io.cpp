// SPDX-License-Identifier: Apache-2.0
#include <fmt/format.h>
#include <stb_image_write.h>

#include <cmath>
#include <limits>
#include <random>

#include "io_fixtures.h"
#include "langsvr/image.h"

using namespace langsvr;
using namespace langsvr::test;

TEST_CASE("PNG round trip for 1, 2, 3 and 4 channels") {
    TempDir dir;
    for (int c = 1; c <= 4; ++c) {
        const Image8 img = pattern_image(13, 7, c, c);
        const std::string path = dir.file(fmt::format("p{}.png", c));
        write_png(path, img);
        const Image8 back = read_image8(path);
        CHECK(back.width == 13);
        CHECK(back.height == 7);
        CHECK(back.channels == c);
        CHECK(back.data == img.data);
        const ImageF f = read_image_float(path);
        REQUIRE(f.data.size() == img.data.size());
        for (size_t i = 0; i < f.data.size(); ++i) CHECK(f.data[i] == doctest::Approx(img.data[i] / 255.0f));
    }
}

TEST_CASE("JPEG reads as 8-bit, close to what was written") {
    TempDir dir;
    Image8 img(32, 16, 3);
    for (int y = 0; y < 16; ++y)
        for (int x = 0; x < 32; ++x)
            for (int c = 0; c < 3; ++c) img.at(x, y, c) = uint8_t(60 + 4 * x + 2 * c);  // smooth: JPEG-friendly
    const std::string path = dir.file("a.jpg");
    REQUIRE(stbi_write_jpg(path.c_str(), 32, 16, 3, img.data.data(), 100));
    const Image8 back = read_image8(path);
    REQUIRE(back.width == 32);
    REQUIRE(back.height == 16);
    REQUIRE(back.channels == 3);
    double err = 0;
    for (size_t i = 0; i < img.data.size(); ++i) err += std::abs(int(back.data[i]) - int(img.data[i]));
    CHECK(err / double(img.data.size()) < 3.0);
}

TEST_CASE("16-bit PNG: rounded to 8-bit, integer values kept as float") {
    TempDir dir;
    const std::vector<uint16_t> v{0, 1, 128, 255, 257, 1000, 32767, 32768, 65534, 65535, 12345, 54321};
    const std::string path = dir.file("d16.png");
    write_png16(path, 4, 3, 1, v);
    const ImageF f = read_image_float(path);
    REQUIRE(f.width == 4);
    REQUIRE(f.height == 3);
    REQUIRE(f.channels == 1);
    for (size_t i = 0; i < v.size(); ++i) CHECK(f.data[i] == float(v[i]));
    const Image8 b = read_image8(path);
    REQUIRE(b.channels == 1);
    for (size_t i = 0; i < v.size(); ++i) CHECK(int(b.data[i]) == int(std::lround(v[i] * 255.0 / 65535.0)));

    // RGBA 16-bit too.
    std::vector<uint16_t> rgba(2 * 2 * 4);
    for (size_t i = 0; i < rgba.size(); ++i) rgba[i] = uint16_t(i * 4000);
    write_png16(dir.file("c16.png"), 2, 2, 4, rgba);
    const ImageF g = read_image_float(dir.file("c16.png"));
    REQUIRE(g.channels == 4);
    for (size_t i = 0; i < rgba.size(); ++i) CHECK(g.data[i] == float(rgba[i]));
}

TEST_CASE("EXR round trip is bit-exact for float data") {
    TempDir dir;
    for (int c : {1, 2, 3, 4, 7}) {
        ImageF img(9, 5, c);
        for (size_t i = 0; i < img.data.size(); ++i) img.data[i] = float(std::sin(double(i) * 1.7) * 1e3) + 1e-3f * float(i);
        img.data[0] = -0.0f;
        img.data[1] = std::numeric_limits<float>::denorm_min();
        img.data[2] = std::numeric_limits<float>::infinity();
        img.data[3] = 3.0e38f;
        const std::string path = dir.file(fmt::format("f{}.exr", c));
        write_exr(path, img);
        const ImageF back = read_image_float(path);
        CHECK(back.width == 9);
        CHECK(back.height == 5);
        REQUIRE(back.channels == c);
        CHECK(std::memcmp(back.data.data(), img.data.data(), img.data.size() * sizeof(float)) == 0);
    }
}

TEST_CASE("image read errors name the file") {
    TempDir dir;
    LANGSVR_CHECK_ERROR_CONTAINS(read_image8(dir.file("missing.png")), "missing.png");
    write_file(dir.file("empty.png"), "");
    LANGSVR_CHECK_ERROR_CONTAINS(read_image8(dir.file("empty.png")), "empty.png");
    write_file(dir.file("text.png"), "this is not an image at all, just some text\n");
    LANGSVR_CHECK_ERROR_CONTAINS(read_image8(dir.file("text.png")), "text.png");
    LANGSVR_CHECK_ERROR_CONTAINS(read_image_float(dir.file("text.png")), "text.png");
    LANGSVR_CHECK_ERROR_CONTAINS(read_image8(dir.path().string()), dir.path().string());

    // Truncated PNGs at every length: each either decodes or throws Error, never crashes.
    write_png(dir.file("ok.png"), pattern_image(20, 10, 3));
    const std::string bytes = read_all(dir.file("ok.png"));
    int errors = 0;
    for (size_t n = 0; n < bytes.size(); ++n) {
        write_file(dir.file("cut.png"), bytes.substr(0, n));
        try {
            (void)read_image8(dir.file("cut.png"));
        } catch (const Error& e) {
            ++errors;
            CHECK(std::string(e.what()).find("cut.png") != std::string::npos);
        }
    }
    CHECK(errors > int(bytes.size()) / 2);

    // Truncated EXRs: same contract.
    ImageF img(6, 4, 3, 0.5f);
    write_exr(dir.file("ok.exr"), img);
    const std::string exr = read_all(dir.file("ok.exr"));
    for (size_t n = 0; n < exr.size(); n += 3) {
        write_file(dir.file("cut.exr"), exr.substr(0, n));
        try {
            (void)read_image_float(dir.file("cut.exr"));
        } catch (const Error& e) {
            CHECK(std::string(e.what()).find("cut.exr") != std::string::npos);
        }
    }
    LANGSVR_CHECK_ERROR_CONTAINS(read_image8(dir.file("ok.exr")), "ok.exr");
}

TEST_CASE("write errors") {
    TempDir dir;
    Image8 bad(4, 4, 3);
    bad.data.resize(5);
    LANGSVR_CHECK_ERROR_CONTAINS(write_png(dir.file("bad.png"), bad), "bad.png");
    LANGSVR_CHECK_ERROR_CONTAINS(write_png(dir.file("no/such/dir/x.png"), pattern_image(2, 2, 3)), "x.png");
    LANGSVR_CHECK_ERROR_CONTAINS(write_exr(dir.file("no/such/dir/x.exr"), ImageF(2, 2, 1)), "x.exr");
    CHECK(!std::filesystem::exists(dir.file("bad.png")));
}

TEST_CASE("to_image8 / to_image_float") {
    ImageF f(5, 1, 1);
    f.data = {-1.0f, 0.0f, 0.5f, 1.0f, std::numeric_limits<float>::quiet_NaN()};
    const Image8 b = to_image8(f);
    CHECK(b.data == std::vector<uint8_t>{0, 0, 128, 255, 0});
    const ImageF g = to_image_float(b);
    CHECK(g.data[3] == 1.0f);
    CHECK(g.data[2] == doctest::Approx(128 / 255.0f));
    Image8 all(256, 1, 1);
    for (int i = 0; i < 256; ++i) all.data[size_t(i)] = uint8_t(i);
    CHECK(to_image8(to_image_float(all)).data == all.data);
}

namespace {

// Brute-force area average by supersampling-free exact overlap in double.
template <class Img>
double reference_area(const Img& img, int nw, int nh, int x, int y, int c) {
    const double sx = double(img.width) / nw, sy = double(img.height) / nh;
    const double x0 = x * sx, x1 = (x + 1) * sx, y0 = y * sy, y1 = (y + 1) * sy;
    double sum = 0, wsum = 0;
    for (int j = 0; j < img.height; ++j)
        for (int i = 0; i < img.width; ++i) {
            const double ox = std::max(0.0, std::min(x1, i + 1.0) - std::max(x0, double(i)));
            const double oy = std::max(0.0, std::min(y1, j + 1.0) - std::max(y0, double(j)));
            sum += ox * oy * img.at(i, j, c);
            wsum += ox * oy;
        }
    return sum / wsum;
}

}  // namespace

TEST_CASE("resize_area: exact for integer factors, a true box filter for any ratio") {
    const Image8 img = pattern_image(12, 9, 3, 5);
    // Integer factor 3: the plain mean of each 3x3 block, rounded.
    const Image8 r3 = resize_area(img, 4, 3);
    for (int y = 0; y < 3; ++y)
        for (int x = 0; x < 4; ++x)
            for (int c = 0; c < 3; ++c) {
                int s = 0;
                for (int j = 0; j < 3; ++j)
                    for (int i = 0; i < 3; ++i) s += img.at(3 * x + i, 3 * y + j, c);
                CHECK(int(r3.at(x, y, c)) == (s + 4) / 9);
            }
    // Non-integer ratios, down and up, against the brute-force reference.
    for (auto [nw, nh] : {std::pair{5, 4}, std::pair{7, 2}, std::pair{12, 4}, std::pair{17, 13}, std::pair{1, 1}}) {
        const Image8 r = resize_area(img, nw, nh);
        REQUIRE(r.width == nw);
        REQUIRE(r.height == nh);
        for (int y = 0; y < nh; ++y)
            for (int x = 0; x < nw; ++x)
                for (int c = 0; c < 3; ++c) CHECK(std::abs(r.at(x, y, c) - reference_area(img, nw, nh, x, y, c)) <= 0.5 + 1e-9);
    }
    // A constant image stays constant.
    const Image8 flat(10, 10, 1, 77);
    for (uint8_t v : resize_area(flat, 3, 7).data) CHECK(v == 77);
    CHECK(resize_area(img, 12, 9).data == img.data);
    CHECK_THROWS_AS(resize_area(img, 0, 3), Error);
}

TEST_CASE("resize_area on float images: the box average for any ratio (a 1.5x supersampled render)") {
    std::mt19937 rng(std::random_device{}());
    std::uniform_real_distribution<float> u(-1.f, 2.f);
    ImageF img(12, 9, 3);
    for (float& v : img.data) v = u(rng);
    for (auto [nw, nh] : {std::pair{8, 6}, std::pair{5, 4}, std::pair{17, 13}, std::pair{1, 1}}) {
        const ImageF r = resize_area(img, nw, nh);
        REQUIRE(r.width == nw);
        REQUIRE(r.height == nh);
        for (int y = 0; y < nh; ++y)
            for (int x = 0; x < nw; ++x)
                for (int c = 0; c < 3; ++c) CHECK(std::abs(r.at(x, y, c) - reference_area(img, nw, nh, x, y, c)) <= 1e-5);
    }
    CHECK(resize_area(img, 12, 9).data == img.data);
    CHECK_THROWS_AS(resize_area(ImageF(3, 3, 1), 3, -1), Error);
}

TEST_CASE("composite_rgba") {
    Image8 rgba(3, 1, 4);
    rgba.data = {255, 0, 0, 255, /**/ 0, 255, 0, 0, /**/ 100, 100, 100, 128};
    const Image8 white = composite_rgba(rgba, 1.0f);
    CHECK(white.channels == 3);
    CHECK(white.data == std::vector<uint8_t>{255, 0, 0, 255, 255, 255, 177, 177, 177});
    const Image8 black = composite_rgba(rgba, 0.0f);
    CHECK(black.data == std::vector<uint8_t>{255, 0, 0, 0, 0, 0, 50, 50, 50});
    Image8 ga(1, 1, 2);
    ga.data = {200, 255};
    CHECK(composite_rgba(ga, 0.0f).data == std::vector<uint8_t>{200, 200, 200});
    CHECK_THROWS_AS(composite_rgba(pattern_image(2, 2, 3), 1.0f), Error);
}

TEST_CASE("decode_image8 / decode_image_float read from memory what read_image* read from a file") {
    TempDir dir;
    const Image8 img = pattern_image(5, 4, 3, 2);
    write_png(dir.file("a.png"), img);
    const std::string png = read_all(dir.file("a.png"));
    const auto* p = reinterpret_cast<const uint8_t*>(png.data());
    CHECK(decode_image8(p, png.size(), "mem.png").data == img.data);
    CHECK(decode_image_float(p, png.size(), "mem.png").data == read_image_float(dir.file("a.png")).data);

    ImageF f(3, 2, 1);
    for (size_t i = 0; i < f.data.size(); ++i) f.data[i] = float(i) - 2.5f;
    write_exr(dir.file("a.exr"), f);
    const std::string exr = read_all(dir.file("a.exr"));
    const auto* e = reinterpret_cast<const uint8_t*>(exr.data());
    CHECK(decode_image_float(e, exr.size(), "mem.exr").data == f.data);
    LANGSVR_CHECK_ERROR_CONTAINS(decode_image8(e, exr.size(), "mem.exr"), "mem.exr");
    // Cut short, the EXR decoder's error names the source.
    LANGSVR_CHECK_ERROR_CONTAINS(decode_image_float(e, exr.size() - 10, "mem.exr"), "mem.exr");
    LANGSVR_CHECK_ERROR_CONTAINS(decode_image8(p, 0, "mem.png"), "empty");
}

TEST_CASE("a JPEG Huffman table of more than 256 codes is refused before stb builds it") {
    // Found by fuzz_image (tests/fuzz/corpus/image/regress-jpeg-dht-overflow): stb_image 2.27
    // writes past its Huffman arrays for such a table. Valid JPEGs, DHT tables included, still read.
    TempDir dir;
    const Image8 img = pattern_image(16, 8, 3, 1);
    const std::string path = dir.file("a.jpg");
    REQUIRE(stbi_write_jpg(path.c_str(), 16, 8, 3, img.data.data(), 90));
    std::string jpeg = read_all(path);
    const auto* p = reinterpret_cast<const uint8_t*>(jpeg.data());
    CHECK(decode_image8(p, jpeg.size(), "a.jpg").width == 16);
    const size_t dht = jpeg.find("\xFF\xC4");
    REQUIRE(dht != std::string::npos);
    for (size_t i = 0; i < 16; ++i) jpeg[dht + 5 + i] = char(0x20);  // 16 x 32 = 512 codes
    p = reinterpret_cast<const uint8_t*>(jpeg.data());
    LANGSVR_CHECK_ERROR_STATUS(decode_image8(p, jpeg.size(), "a.jpg"), Status::format_error);
    LANGSVR_CHECK_ERROR_CONTAINS(decode_image8(p, jpeg.size(), "a.jpg"), "a.jpg: corrupt JPEG: a Huffman table");
    // A DHT between the scans of a progressive file is reached through the entropy-coded data.
    const char sos[] = "\xFF\xDA\x00\x08\x01\x01\x00\x00\x3F\x00" "\x12\x34\xFF\x00\x56" "\xFF\xC4\x00\x13\x00";
    const std::string tail = std::string(sos, sizeof sos - 1) + std::string(16, '\x11') + "\xFF\xD9";
    std::string progressive = read_all(path);
    progressive.resize(progressive.size() - 2);  // drop EOI
    progressive += tail;
    p = reinterpret_cast<const uint8_t*>(progressive.data());
    LANGSVR_CHECK_ERROR_CONTAINS(decode_image8(p, progressive.size(), "b.jpg"), "Huffman table");
}

TEST_CASE("an EXR attribute larger than the file is refused before OpenEXR allocates it") {
    // Found by fuzz_image (tests/fuzz/corpus/image/regress-exr-attribute-size): OpenEXR allocated
    // an unknown attribute's declared 1.9 GB before finding that the file ends.
    TempDir dir;
    ImageF f(2, 2, 1);
    f.data = {1, 2, 3, 4};
    write_exr(dir.file("a.exr"), f);
    const std::string exr = read_all(dir.file("a.exr"));
    auto with_attribute = [&](int32_t declared, const std::string& value) {
        // append rather than operator+: GCC 12 gives a false -Wrestrict warning on the latter.
        std::string s = exr.substr(0, 8);
        s.append("junk\0mystery\0", 13);
        s.append(reinterpret_cast<const char*>(&declared), 4);
        s.append(value);
        s.append(exr, 8, std::string::npos);
        return s;
    };
    CHECK(decode_image_float(reinterpret_cast<const uint8_t*>(exr.data()), exr.size(), "ok.exr").data == f.data);
    const std::string huge = with_attribute(0x70000000, "abc");
    const auto* p = reinterpret_cast<const uint8_t*>(huge.data());
    LANGSVR_CHECK_ERROR_STATUS(decode_image_float(p, huge.size(), "bad.exr"), Status::format_error);
    LANGSVR_CHECK_ERROR_CONTAINS(decode_image_float(p, huge.size(), "bad.exr"),
                                 "bad.exr: corrupt EXR header: attribute 'junk' (mystery) declares 1879048192 bytes");
    const std::string negative = with_attribute(-5, "");
    LANGSVR_CHECK_ERROR_CONTAINS(decode_image_float(reinterpret_cast<const uint8_t*>(negative.data()), negative.size(), "bad.exr"),
                                 "declares -5 bytes");
    // Cut inside the header: named as such, not passed to OpenEXR.
    LANGSVR_CHECK_ERROR_CONTAINS(decode_image_float(reinterpret_cast<const uint8_t*>(exr.data()), 20, "cut.exr"),
                                 "cut.exr: corrupt EXR header");
}

TEST_CASE("a PNG chunk longer than the file is refused before stb allocates it") {
    // Found by fuzz_image (tests/fuzz/corpus/image/regress-png-chunk-length): an IDAT claiming
    // 1.28 GB in a 100-byte file made stb allocate that much before reading it.
    TempDir dir;
    write_png(dir.file("a.png"), pattern_image(5, 7, 4, 3));
    std::string png = read_all(dir.file("a.png"));
    const size_t idat = png.find("IDAT") - 4;
    const std::string good = png;
    png[idat] = '\x4c';  // length 0x4c......
    const auto* p = reinterpret_cast<const uint8_t*>(png.data());
    LANGSVR_CHECK_ERROR_STATUS(decode_image8(p, png.size(), "big.png"), Status::format_error);
    LANGSVR_CHECK_ERROR_CONTAINS(decode_image8(p, png.size(), "big.png"), "big.png: corrupt PNG: chunk 'IDAT' at byte 33 declares");
    // Data after IEND, and a missing final CRC, are left to stb as before.
    const std::string tail = good + "trailing bytes";
    CHECK(decode_image8(reinterpret_cast<const uint8_t*>(tail.data()), tail.size(), "a.png").width == 5);
    CHECK(decode_image8(reinterpret_cast<const uint8_t*>(good.data()), good.size() - 4, "a.png").width == 5);
}

TEST_CASE("a PNG whose first IDAT chunk is empty is refused before stb copies into a null buffer") {
    // Found by fuzz_image (tests/fuzz/corpus/image/regress-png-empty-idat): stb_image 2.27 then
    // calls memcpy(NULL, ..., 0), undefined behaviour that UBSan reports.
    TempDir dir;
    write_png(dir.file("a.png"), pattern_image(5, 7, 3, 4));
    const std::string png = read_all(dir.file("a.png"));
    const size_t idat = png.find("IDAT") - 4;
    // An empty IDAT (length 0, type, CRC) inserted before the real one.
    const std::string empty_idat("\0\0\0\0IDAT\x35\xaf\x06\x1e", 12);
    const std::string bad = png.substr(0, idat) + empty_idat + png.substr(idat);
    const auto* p = reinterpret_cast<const uint8_t*>(bad.data());
    LANGSVR_CHECK_ERROR_STATUS(decode_image8(p, bad.size(), "empty.png"), Status::unsupported);
    LANGSVR_CHECK_ERROR_CONTAINS(decode_image8(p, bad.size(), "empty.png"), "empty.png: PNG whose first IDAT chunk (byte 33) is empty");
    // An empty IDAT after the image data is harmless to stb and still read.
    const size_t iend = png.find("IEND") - 4;
    const std::string later = png.substr(0, iend) + empty_idat + png.substr(iend);
    CHECK(decode_image8(reinterpret_cast<const uint8_t*>(later.data()), later.size(), "later.png").width == 5);
}

TEST_CASE("an EXR attribute whose declared size differs from what OpenEXR reads is refused") {
    // Found by fuzz_image (tests/fuzz/corpus/image/regress-exr-chlist-size): OpenEXR reads a channel
    // list by its content, not its declared size, so it read the rest of that value as further
    // attributes, one of them an opaque attribute of a gigabyte.
    TempDir dir;
    ImageF f(3, 2, 1);
    write_exr(dir.file("a.exr"), f);
    std::string exr = read_all(dir.file("a.exr"));
    const size_t chlist = exr.find("chlist");
    REQUIRE(chlist != std::string::npos);
    exr[chlist + 7] = char(exr[chlist + 7] + 4);  // the declared size of the channel list, 4 bytes too many
    const auto* p = reinterpret_cast<const uint8_t*>(exr.data());
    LANGSVR_CHECK_ERROR_STATUS(decode_image_float(p, exr.size(), "a.exr"), Status::format_error);
    LANGSVR_CHECK_ERROR_CONTAINS(decode_image_float(p, exr.size(), "a.exr"),
                                 "a.exr: corrupt EXR header: attribute 'channels' (chlist) declares");
    // A fixed-size attribute declaring another size: compression is one byte.
    exr = read_all(dir.file("a.exr"));
    const size_t compression = exr.find("compression\0compression", 0, 24);
    REQUIRE(compression != std::string::npos);
    exr[compression + 24] = 2;
    LANGSVR_CHECK_ERROR_CONTAINS(decode_image_float(reinterpret_cast<const uint8_t*>(exr.data()), exr.size(), "a.exr"),
                                 "attribute 'compression' (compression) declares 2 bytes");
}

TEST_CASE("EXR images are read in strips: rows across strip boundaries are in place") {
    TempDir dir;
    ImageF f(4096, 1030, 1);  // strips of 1024 rows at this width
    for (size_t i = 0; i < f.data.size(); ++i) f.data[i] = float(i % 9973) + float(i / 4096) * 0.5f;
    write_exr(dir.file("tall.exr"), f);
    const ImageF back = read_image_float(dir.file("tall.exr"));
    CHECK(back.width == 4096);
    CHECK(back.height == 1030);
    CHECK(back.data == f.data);
}

TEST_CASE("a JPEG scan that selects an undefined Huffman table is refused") {
    // Found by fuzz_image (tests/fuzz/corpus/image/regress-jpeg-undefined-huffman): stb decoded
    // with the uninitialized memory of the missing table, and an assertion in Debian's libstb
    // build aborted the process, depending on what that memory held.
    TempDir dir;
    const Image8 img = pattern_image(8, 8, 3, 5);
    const std::string path = dir.file("a.jpg");
    REQUIRE(stbi_write_jpg(path.c_str(), 8, 8, 3, img.data.data(), 90));
    std::string jpeg = read_all(path);
    const size_t sos = jpeg.find("\xFF\xDA");
    REQUIRE(sos != std::string::npos);
    jpeg[sos + 6] = char(0x22);  // component 1: DC and AC table 2, never defined
    LANGSVR_CHECK_ERROR_CONTAINS(decode_image8(reinterpret_cast<const uint8_t*>(jpeg.data()), jpeg.size(), "a.jpg"),
                                 "a.jpg: corrupt JPEG: the scan at byte");

    // Progressive: a first DC scan needs only its DC table; the AC table may come later, before
    // the AC scan that uses it.
    auto bytes = [](std::initializer_list<int> v) {
        std::string out;
        for (int b : v) out.push_back(char(b));
        return out;
    };
    const std::string counts = bytes({1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0}) + bytes({0});  // one 1-bit code
    const std::string dht_dc = bytes({0xFF, 0xC4, 0x00, 0x14, 0x00}) + counts, dht_ac = bytes({0xFF, 0xC4, 0x00, 0x14, 0x10}) + counts;
    const std::string sof2 = bytes({0xFF, 0xC2, 0x00, 0x0B, 0x08, 0x00, 0x08, 0x00, 0x08, 0x01, 0x01, 0x11, 0x00});
    const std::string dc_scan = bytes({0xFF, 0xDA, 0x00, 0x08, 0x01, 0x01, 0x00, 0x00, 0x00, 0x00, 0x00});
    const std::string ac_scan = bytes({0xFF, 0xDA, 0x00, 0x08, 0x01, 0x01, 0x00, 0x01, 0x3F, 0x00, 0x00});
    auto message = [](const std::string& s) {
        try {
            decode_image8(reinterpret_cast<const uint8_t*>(s.data()), s.size(), "p.jpg");
        } catch (const Error& e) {
            return std::string(e.what());
        }
        return std::string();
    };
    const std::string soi = bytes({0xFF, 0xD8}), eoi = bytes({0xFF, 0xD9});
    CHECK(message(soi + sof2 + dht_dc + dc_scan + dht_ac + ac_scan + eoi).find("Huffman table") == std::string::npos);
    CHECK(message(soi + sof2 + dht_dc + dc_scan + ac_scan + dht_ac + eoi).find("uses a Huffman table that no DHT defines") !=
          std::string::npos);
}

TEST_CASE("a PNG or JPEG header claiming more pixels than the file can hold is refused") {
    // Found by fuzz_image (tests/fuzz/corpus/image/regress-jpeg-claimed-size): 817 bytes claiming
    // 65289 x 253 pixels, which stb decoded from zeros in 5 s and 250 MB.
    TempDir dir;
    const Image8 img = pattern_image(16, 8, 3, 2);
    REQUIRE(stbi_write_jpg(dir.file("a.jpg").c_str(), 16, 8, 3, img.data.data(), 90));
    std::string jpeg = read_all(dir.file("a.jpg"));
    const size_t sof = jpeg.find("\xFF\xC0");
    REQUIRE(sof != std::string::npos);
    jpeg[sof + 5] = char(0x30);  // height 0x3008 = 12296
    jpeg[sof + 7] = char(0x30);  // width 0x3010
    LANGSVR_CHECK_ERROR_STATUS(decode_image8(reinterpret_cast<const uint8_t*>(jpeg.data()), jpeg.size(), "a.jpg"),
                               Status::format_error);
    LANGSVR_CHECK_ERROR_CONTAINS(decode_image8(reinterpret_cast<const uint8_t*>(jpeg.data()), jpeg.size(), "a.jpg"),
                                 "a.jpg: corrupt or truncated image: the header claims 12304x12296 pixels");

    write_png(dir.file("a.png"), img);
    std::string png = read_all(dir.file("a.png"));
    png[18] = char(0x10);  // IHDR width 0x1000 (stb skips the CRC)
    png[19] = 0;
    png[22] = char(0x10);  // height 0x1000
    png[23] = 0;
    LANGSVR_CHECK_ERROR_CONTAINS(decode_image8(reinterpret_cast<const uint8_t*>(png.data()), png.size(), "a.png"),
                                 "a.png: corrupt or truncated image: the header claims 4096x4096 pixels");

    // Flat images compress far, but never beyond what deflate and JPEG can do.
    const Image8 flat(2000, 1500, 1, 77);
    write_png(dir.file("flat.png"), flat);
    CHECK(read_image8(dir.file("flat.png")).data == flat.data);
    REQUIRE(stbi_write_jpg(dir.file("flat.jpg").c_str(), 2000, 1500, 1, flat.data.data(), 10));
    CHECK(read_image8(dir.file("flat.jpg")).width == 2000);
}

TEST_CASE("an EXR header claiming more pixels or larger tiles than the file can hold is refused") {
    // Found by fuzz_image (tests/fuzz/corpus/image/regress-exr-tile-size): 423 bytes declaring
    // 2 x 33947766 tiles made OpenEXR allocate 543 MB of tile buffers.
    const std::string found = read_all(std::string(LANGSVR_TEST_DATA_DIR) + "/../fuzz/corpus/image/regress-exr-tile-size");
    LANGSVR_CHECK_ERROR_CONTAINS(decode_image_float(reinterpret_cast<const uint8_t*>(found.data()), found.size(), "t.exr"),
                                 "t.exr: corrupt or truncated EXR: the header claims 5x4 pixels in 2x33947766 tiles");
    // A data window of 16000 x 16000 in a few hundred bytes.
    TempDir dir;
    ImageF f(2, 2, 1);
    write_exr(dir.file("a.exr"), f);
    std::string exr = read_all(dir.file("a.exr"));
    const size_t window = exr.find(std::string("dataWindow\0box2i\0", 17));
    REQUIRE(window != std::string::npos);
    const int32_t box[4] = {0, 0, 15999, 15999};
    exr.replace(window + 21, 16, reinterpret_cast<const char*>(box), 16);
    LANGSVR_CHECK_ERROR_STATUS(decode_image_float(reinterpret_cast<const uint8_t*>(exr.data()), exr.size(), "w.exr"),
                               Status::format_error);
    LANGSVR_CHECK_ERROR_CONTAINS(decode_image_float(reinterpret_cast<const uint8_t*>(exr.data()), exr.size(), "w.exr"),
                                 "w.exr: corrupt or truncated EXR: the header claims 16000x16000 pixels of 4 bytes");
}

TEST_CASE("a JPEG whose DC prediction overflows stb's arithmetic fails with an error naming the file") {
    // Found by fuzz_image (tests/fuzz/corpus/image/regress-jpeg-dc-overflow): stb_image 2.27
    // multiplies the accumulated DC prediction by the quantizer in an int, which overflows on
    // this corrupt data (UBSan; stb 2.28 checks it). The product only feeds a coefficient, and
    // the decode then fails on the corrupt data that follows: a format error, nothing else.
    const std::string found = read_all(std::string(LANGSVR_TEST_DATA_DIR) + "/../fuzz/corpus/image/regress-jpeg-dc-overflow");
    const auto* p = reinterpret_cast<const uint8_t*>(found.data());
    LANGSVR_CHECK_ERROR_STATUS(decode_image8(p, found.size(), "dc.jpg"), Status::format_error);
    LANGSVR_CHECK_ERROR_CONTAINS(decode_image8(p, found.size(), "dc.jpg"), "dc.jpg: cannot decode image");
}
