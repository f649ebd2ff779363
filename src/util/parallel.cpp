// SPDX-License-Identifier: Apache-2.0
#include "langsvr/util/parallel.h"

#include <cstdlib>

namespace langsvr {

int num_threads() {
    static const int count = [] {
        if (const char* env = std::getenv("LANGSVR_NUM_THREADS")) {
            const int n = std::atoi(env);
            if (n > 0) return n;
        }
        const unsigned hw = std::thread::hardware_concurrency();
        return hw > 0 ? int(hw) : 1;
    }();
    return count;
}

}  // namespace langsvr
