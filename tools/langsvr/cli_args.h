// SPDX-License-Identifier: Apache-2.0
// A small "--name value" / "--flag" argument parser for the langsvr tools; unknown or malformed
// options are errors that name the option.
#pragma once

#include <map>
#include <set>
#include <string>
#include <vector>

namespace langsvr::cli {

class Args {
public:
    /// `flags` take no value; every other "--name" takes the next argument as its value.
    Args(int argc, char** argv, int first, const std::set<std::string>& known_values, const std::set<std::string>& known_flags);

    bool has(const std::string& name) const { return m_values.count(name) || m_flags.count(name); }
    std::string get(const std::string& name, const std::string& fallback = "") const;
    std::string require(const std::string& name) const;
    int get_int(const std::string& name, int fallback) const;
    double get_double(const std::string& name, double fallback) const;
    bool flag(const std::string& name) const { return m_flags.count(name) != 0; }
    const std::vector<std::string>& positional() const { return m_positional; }

private:
    std::map<std::string, std::string> m_values;
    std::set<std::string> m_flags;
    std::vector<std::string> m_positional;
};

}  // namespace langsvr::cli
