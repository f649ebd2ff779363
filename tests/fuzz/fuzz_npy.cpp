// SPDX-License-Identifier: Apache-2.0
// libFuzzer target: the .npy reader (parse_npy) and the conversions of what it returns.
#include <cstdint>

#include "fuzz_common.h"
#include "langsvr/io/npy.h"

using namespace langsvr;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    const char* source = "fuzz-input.npy";
    NpyArray a;
    if (!fuzz::parses(source, {Status::format_error, Status::unsupported}, [&] { a = parse_npy(data, size, source); }))
        return 0;
    if (a.bytes.size() != a.num_elements() * a.item_size()) fuzz::bug("NpyArray::bytes disagrees with shape and dtype");
    // Every dtype parse_npy accepts converts to float; integer ones to int32 unless a value is too large.
    fuzz::touch(npy_as_float(a).size());
    fuzz::parses(source, {Status::format_error, Status::unsupported}, [&] { fuzz::touch(npy_as_int32(a).size()); });
    return 0;
}
