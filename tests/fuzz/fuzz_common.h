// SPDX-License-Identifier: Apache-2.0
// What the fuzz targets accept as a correct outcome of a parser given arbitrary bytes.
//
// The parsers report bad input by throwing langsvr::Error with a message that names the file.
// So a target passes when the parser returns, or throws an Error whose status is one the
// parser documents and whose message contains the source name. Anything else is a bug and
// aborts, so that libFuzzer saves the input: an Error of another status (internal means an
// invariant the reader should have checked), a message that does not name the file, any other
// exception (it escapes the target), and of course crashes, leaks and sanitizer reports.
#pragma once

#include <cstddef>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <initializer_list>

#include "langsvr/common.h"

namespace langsvr::fuzz {

inline const char* status_name(Status s) {
    switch (s) {
    case Status::ok: return "ok";
    case Status::invalid_argument: return "invalid_argument";
    case Status::io_error: return "io_error";
    case Status::format_error: return "format_error";
    case Status::unsupported: return "unsupported";
    case Status::out_of_memory: return "out_of_memory";
    case Status::cancelled: return "cancelled";
    case Status::internal: return "internal";
    case Status::version_mismatch: return "version_mismatch";
    case Status::not_found: return "not_found";
    }
    return "?";
}

/// LANGSVR_FUZZ_VERBOSE=1 prints each outcome: for checking what the seeds reach.
inline bool verbose() {
    static const bool v = std::getenv("LANGSVR_FUZZ_VERBOSE") != nullptr;
    return v;
}

/// Runs `parse()`; returns true if it returned, false if it threw an allowed Error.
template <class Fn>
bool parses(const char* source, std::initializer_list<Status> allowed, Fn&& parse) {
    try {
        parse();
        if (verbose()) std::fprintf(stderr, "fuzz: parsed\n");
        return true;
    } catch (const Error& e) {
        if (verbose()) std::fprintf(stderr, "fuzz: %s: %s\n", status_name(e.status()), e.what());
        bool ok = false;
        for (Status s : allowed) ok = ok || e.status() == s;
        if (!ok || std::strstr(e.what(), source) == nullptr) {
            std::fprintf(stderr, "fuzz: unexpected Error (status %s) from the parser of %s: %s\n", status_name(e.status()),
                         source, e.what());
            std::abort();
        }
        return false;
    }
}

/// Fails the run: a property of a successful parse does not hold.
[[noreturn]] inline void bug(const char* what) {
    std::fprintf(stderr, "fuzz: %s\n", what);
    std::abort();
}

/// Somewhere to put results, so the optimizer keeps the work that made them.
inline volatile size_t g_sink = 0;
inline void touch(size_t v) { g_sink = g_sink + v; }

}  // namespace langsvr::fuzz
