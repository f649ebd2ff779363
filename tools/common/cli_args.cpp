// SPDX-License-Identifier: Apache-2.0
#include "cli_args.h"

#include <fmt/format.h>

#include <cerrno>
#include <cmath>
#include <cstdlib>

namespace langsvr::cli {

Args::Args(int argc, char** argv, int first, const ArgSpec& spec) {
    for (int i = first; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "--help" || a == "-h") {
            m_help = true;
            continue;
        }
        if (a.rfind("--", 0) != 0) {
            if (!spec.allow_positional) throw UsageError("unexpected argument '" + a + "'");
            m_positional.push_back(a);
            continue;
        }
        const std::string name = a.substr(2);
        const bool repeated = spec.repeated.count(name) != 0;
        if (spec.flags.count(name)) {
            m_flags.insert(name);
        } else if (spec.values.count(name) || repeated) {
            if (i + 1 >= argc) throw UsageError("option " + a + " needs a value");
            if (repeated) m_repeated[name].push_back(argv[++i]);
            else m_values[name] = argv[++i];
        } else {
            throw UsageError("unknown option " + a);
        }
    }
}

std::string Args::get(const std::string& name, const std::string& fallback) const {
    auto it = m_values.find(name);
    return it == m_values.end() ? fallback : it->second;
}

std::string Args::require(const std::string& name) const {
    auto it = m_values.find(name);
    if (it == m_values.end()) throw UsageError("missing required option --" + name);
    return it->second;
}

std::vector<std::string> Args::get_all(const std::string& name) const {
    auto it = m_repeated.find(name);
    return it == m_repeated.end() ? std::vector<std::string>{} : it->second;
}

long long Args::get_int(const std::string& name, long long fallback, long long min, long long max) const {
    auto it = m_values.find(name);
    if (it == m_values.end()) return fallback;
    char* end = nullptr;
    errno = 0;
    const long long v = std::strtoll(it->second.c_str(), &end, 10);
    if (errno || end == it->second.c_str() || *end)
        throw UsageError("option --" + name + " expects an integer, got '" + it->second + "'");
    if (v < min || v > max) throw UsageError(fmt::format("option --{} must be in [{}, {}], got {}", name, min, max, v));
    return v;
}

double Args::get_double(const std::string& name, double fallback, bool positive) const {
    auto it = m_values.find(name);
    if (it == m_values.end()) return fallback;
    char* end = nullptr;
    const double v = std::strtod(it->second.c_str(), &end);
    if (end == it->second.c_str() || *end || !std::isfinite(v) || (positive && v <= 0))
        throw UsageError("option --" + name + " expects " + (positive ? "a positive number" : "a number") + ", got '" +
                         it->second + "'");
    return v;
}

void apply_threads_option(int argc, char** argv) {
    for (int i = 1; i + 1 < argc; ++i)
        if (std::string(argv[i]) == "--threads") setenv("LANGSVR_NUM_THREADS", argv[i + 1], 1);
}

}  // namespace langsvr::cli
