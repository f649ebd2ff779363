// SPDX-License-Identifier: Apache-2.0
#include "cli_args.h"

#include <cerrno>
#include <cstdlib>

#include "langsvr/common.h"

namespace langsvr::cli {

Args::Args(int argc, char** argv, int first, const std::set<std::string>& known_values, const std::set<std::string>& known_flags) {
    for (int i = first; i < argc; ++i) {
        const std::string a = argv[i];
        if (a.rfind("--", 0) != 0) {
            m_positional.push_back(a);
            continue;
        }
        const std::string name = a.substr(2);
        if (known_flags.count(name)) {
            m_flags.insert(name);
        } else if (known_values.count(name)) {
            if (i + 1 >= argc) throw Error(Status::invalid_argument, "option " + a + " needs a value");
            m_values[name] = argv[++i];
        } else {
            throw Error(Status::invalid_argument, "unknown option " + a);
        }
    }
}

std::string Args::get(const std::string& name, const std::string& fallback) const {
    auto it = m_values.find(name);
    return it == m_values.end() ? fallback : it->second;
}

std::string Args::require(const std::string& name) const {
    auto it = m_values.find(name);
    if (it == m_values.end()) throw Error(Status::invalid_argument, "missing required option --" + name);
    return it->second;
}

int Args::get_int(const std::string& name, int fallback) const {
    auto it = m_values.find(name);
    if (it == m_values.end()) return fallback;
    char* end = nullptr;
    errno = 0;
    const long v = std::strtol(it->second.c_str(), &end, 10);
    if (errno || end == it->second.c_str() || *end || v < -2147483647L || v > 2147483647L)
        throw Error(Status::invalid_argument, "option --" + name + " expects an integer, got '" + it->second + "'");
    return int(v);
}

double Args::get_double(const std::string& name, double fallback) const {
    auto it = m_values.find(name);
    if (it == m_values.end()) return fallback;
    char* end = nullptr;
    const double v = std::strtod(it->second.c_str(), &end);
    if (end == it->second.c_str() || *end) throw Error(Status::invalid_argument, "option --" + name + " expects a number, got '" + it->second + "'");
    return v;
}

}  // namespace langsvr::cli
