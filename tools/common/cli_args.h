// SPDX-License-Identifier: Apache-2.0
// The one command-line parser of the langsvr programs (the CLI and bench/): "--name value"
// options, "--flag" switches and repeatable options; unknown or malformed options are
// UsageErrors that name the option.
#pragma once

#include <map>
#include <set>
#include <string>
#include <vector>

#include "langsvr/common.h"

namespace langsvr::cli {

/// Bad command-line usage: programs print it with their usage text and exit with code 2.
struct UsageError : Error {
    explicit UsageError(const std::string& message) : Error(Status::invalid_argument, message) {}
};

struct ArgSpec {
    std::set<std::string> values{};    ///< "--name value", the last one wins
    std::set<std::string> flags{};     ///< "--name"
    std::set<std::string> repeated{};  ///< "--name value", every occurrence kept in order
    bool allow_positional = false;     ///< otherwise a bare argument is a UsageError
};

class Args {
public:
    /// Parses argv[first..argc). "--help" and "-h" are always accepted (see help()).
    Args(int argc, char** argv, int first, const ArgSpec& spec);

    bool help() const { return m_help; }
    bool has(const std::string& name) const { return m_values.count(name) || m_flags.count(name) || m_repeated.count(name); }
    bool flag(const std::string& name) const { return m_flags.count(name) != 0; }
    std::string get(const std::string& name, const std::string& fallback = "") const;
    std::string require(const std::string& name) const;
    /// Every value of a repeated option, in command-line order.
    std::vector<std::string> get_all(const std::string& name) const;
    /// An integer in [min, max].
    long long get_int(const std::string& name, long long fallback, long long min = -2147483647LL, long long max = 2147483647LL) const;
    /// A finite number; with `positive`, > 0.
    double get_double(const std::string& name, double fallback, bool positive = false) const;
    const std::vector<std::string>& positional() const { return m_positional; }

private:
    std::map<std::string, std::string> m_values;
    std::map<std::string, std::vector<std::string>> m_repeated;
    std::set<std::string> m_flags;
    std::vector<std::string> m_positional;
    bool m_help = false;
};

/// Sets LANGSVR_NUM_THREADS from "--threads N" before the library reads it (it is read once).
void apply_threads_option(int argc, char** argv);

}  // namespace langsvr::cli
