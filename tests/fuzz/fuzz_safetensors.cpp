// SPDX-License-Identifier: Apache-2.0
// libFuzzer target: the safetensors reader (SafetensorsFile::from_bytes) and tensor reads.
#include <cstdint>
#include <optional>
#include <vector>

#include "fuzz_common.h"
#include "langsvr/io/safetensors.h"

using namespace langsvr;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    const char* source = "fuzz-input.safetensors";
    std::optional<SafetensorsFile> file;  // it has no default constructor
    if (!fuzz::parses(source, {Status::format_error},
                      [&] { file = SafetensorsFile::from_bytes(std::vector<uint8_t>(data, data + size), source); }))
        return 0;
    const SafetensorsFile& f = *file;
    fuzz::touch(f.metadata().size());
    // A validated header means every tensor's bytes lie inside the data section.
    for (const SafetensorsTensorInfo& t : f.tensors()) {
        if (f.find(t.name) != &t) fuzz::bug("find() does not return the listed tensor");
        fuzz::touch(f.read_bytes(t.name).size());
        if (t.dtype == "F32" || t.dtype == "F16" || t.dtype == "BF16" || t.dtype == "F64")
            fuzz::touch(f.read_floats(t.name).size());
    }
    return 0;
}
