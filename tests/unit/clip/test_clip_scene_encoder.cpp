// SPDX-License-Identifier: Apache-2.0
// make_text_encoder for scenes trained on CLIP features: the native encoder from a model file or a
// preloaded model, and the errors that say what to configure.
#include <doctest/doctest.h>

#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include "clip_fixtures.h"
#include "langsvr/common.h"
#include "langsvr/io/safetensors.h"
#include "langsvr/language/clip_text_model.h"
#include "langsvr/language/text_encoder.h"

using namespace langsvr;

namespace {

/// A converted copy of the tiny QuickGELU reference tower (what scripts/convert_clip_weights.py
/// writes: heads, activation and the merges in the metadata).
std::string write_converted_tiny_model(const test::TempDir& dir) {
    const SafetensorsFile src =
        SafetensorsFile::open((test::clip_dir() / "reference" / "tiny_quickgelu_fp16.safetensors").string());
    std::vector<SafetensorsWriteTensor> tensors;
    for (const auto& info : src.tensors()) tensors.push_back({info.name, info.shape, src.read_floats(info.name), "F16"});
    const std::string path = dir.file("tiny_clip.safetensors");
    write_safetensors(path, tensors,
                      {{"format", "pt"}, {"langsvr_format", "clip_text"}, {"model", "tiny-test"}, {"heads", "4"},
                       {"activation", "quick_gelu"}, {"bpe_merges", test::clip_merges_text(ClipTokenizer::kNumMerges)}});
    return path;
}

}  // namespace

TEST_CASE("text encoder for a CLIP scene: the model file or the preloaded model, and errors naming what to configure") {
    const TextEncoderId id{"clip", "tiny-test", 16, 0};
    // Without a model or a callback the message names both ways to configure one.
    LANGSVR_CHECK_ERROR_CONTAINS(make_text_encoder(id, {}), "clip_model_path");
    LANGSVR_CHECK_ERROR_CONTAINS(make_text_encoder(id, {}), "encode_text");
    TextEncoderSettings missing;
    missing.clip_model_path = "/nonexistent/clip.safetensors";
    LANGSVR_CHECK_ERROR_CONTAINS(make_text_encoder(id, missing), "/nonexistent/clip.safetensors");

    if (test::clip_dir().empty()) {
        MESSAGE("skipped the model cases: no CLIP data under LANGSVR_SHARED_DIR");
        return;
    }
    test::TempDir dir;
    TextEncoderSettings by_path;
    by_path.clip_model_path = write_converted_tiny_model(dir);
    const auto from_file = make_text_encoder(id, by_path);
    CHECK(from_file->dim() == 16);

    TextEncoderSettings preloaded;
    preloaded.clip_model = std::make_shared<const ClipTextModel>(ClipTextModel::load(by_path.clip_model_path));
    const auto from_model = make_text_encoder(id, preloaded);
    for (const char* text : {"a glass of water", "red ball", "object"}) {
        const std::vector<float> a = from_file->encode(text), b = from_model->encode(text);
        CHECK(a == b);
        double n2 = 0;
        for (float v : a) n2 += double(v) * v;
        CHECK(std::sqrt(n2) == doctest::Approx(1.0).epsilon(1e-6));
    }
    CHECK(from_file->encode("red ball") != from_file->encode("tennis ball"));

    // A scene of another width refuses the model, naming the file.
    const TextEncoderId wide{"clip", "ViT-B-16", 512, 0};
    LANGSVR_CHECK_ERROR_CONTAINS(make_text_encoder(wide, by_path), "16-d embeddings, the scene's features are 512-d");
    // A caller's callback still takes precedence over the model.
    TextEncoderSettings with_callback = by_path;
    with_callback.custom = [](const std::string&, float* out, size_t dim) {
        for (size_t i = 0; i < dim; ++i) out[i] = float(i + 1);
        return true;
    };
    with_callback.custom_dim = 16;
    CHECK(make_text_encoder(id, with_callback)->name() == "the caller's text encoder");
}
