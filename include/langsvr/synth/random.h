// SPDX-License-Identifier: Apache-2.0
/// @file random.h
/// @brief Platform-stable random numbers for the synthetic scene module.
///
/// std::uniform_real_distribution and std::normal_distribution are implementation-defined, so
/// the same seed could give different scenes with libstdc++ and libc++. Everything in synth draws
/// raw 64-bit words (std::mt19937_64 or splitmix64, both fully specified) and converts them here.
#pragma once

#include <cmath>
#include <cstdint>
#include <random>
#include <string_view>

namespace langsvr::synth {

/// One step of the splitmix64 generator / finalizer: a good 64-bit mixing function.
inline uint64_t splitmix64(uint64_t x) {
    x += 0x9E3779B97F4A7C15ull;
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
    x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
    return x ^ (x >> 31);
}

/// 64-bit FNV-1a hash of a byte string (stable across platforms and runs).
inline uint64_t fnv1a64(std::string_view text) {
    uint64_t h = 0xCBF29CE484222325ull;
    for (unsigned char c : text) {
        h ^= c;
        h *= 0x100000001B3ull;
    }
    return h;
}

/// Derives an independent seed for a named stream and index from a master seed.
inline uint64_t derive_seed(uint64_t seed, std::string_view stream, uint64_t index = 0) {
    return splitmix64(splitmix64(seed ^ fnv1a64(stream)) + splitmix64(index + 0x632BE59BD9B4E019ull));
}

/// Uniform double in [0, 1) from the top 53 bits of a 64-bit word.
inline double to_unit_double(uint64_t word) { return double(word >> 11) * (1.0 / 9007199254740992.0); }

/// mt19937_64 with explicit, portable conversions to uniform and Gaussian values.
class Rng {
public:
    explicit Rng(uint64_t seed) : m_engine(seed) {}
    uint64_t next() { return m_engine(); }
    double uniform() { return to_unit_double(m_engine()); }
    double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
    /// Integer in [0, n), n > 0 (modulo bias is negligible for the small n used here).
    int index(int n) { return int(m_engine() % uint64_t(n)); }
    /// Standard normal value (Box-Muller; the second value of each pair is kept for the next call).
    double gaussian() {
        if (m_has_spare) {
            m_has_spare = false;
            return m_spare;
        }
        const double u1 = 1.0 - uniform();  // (0, 1]: log stays finite
        const double u2 = uniform();
        const double r = std::sqrt(-2.0 * std::log(u1));
        const double a = 6.283185307179586 * u2;
        m_spare = r * std::sin(a);
        m_has_spare = true;
        return r * std::cos(a);
    }

private:
    std::mt19937_64 m_engine;
    double m_spare = 0.0;
    bool m_has_spare = false;
};

}  // namespace langsvr::synth
