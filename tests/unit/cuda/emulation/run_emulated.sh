#!/usr/bin/env bash
# SPDX-License-Identifier: Apache-2.0
# Builds and runs the CUDA parity tests (tests/unit/cuda) against src/cuda compiled as plain C++
# on the CPU emulation in this folder: no GPU or driver needed, only a CUDA-ON build tree for
# langsvr_core. The real kernels and host code run (transformed by transform.py); CUB is replaced
# by emu_sort.cpp. Slow (every thread is a fiber), so keep the image sizes of the tests small.
#
#   tests/unit/cuda/emulation/run_emulated.sh [build-dir] [doctest args...]
#   e.g. run_emulated.sh build-cuda -tce="*timing*"
# SANITIZE=1 adds AddressSanitizer and UBSan (out-of-bounds "device" accesses are host ones here).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../../../.." && pwd)"
build="${1:-$root/build-cuda}"
shift || true
suffix=""
if [[ "${SANITIZE:-0}" == 1 ]]; then suffix="-asan"; fi
out="$build/cuda-emulation$suffix"
mkdir -p "$out"
flags=(-std=c++20 -O2 -g -DLANGSVR_HAS_CUDA=1 '-DLANGSVR_CUDA_ARCHS="emulated"' -DFMT_SHARED
       -I"$here/include" -I"$root/include" -I"$root/src" -I"$root/src/cuda" -I"$root/tests/support"
       -I"$build/include" -isystem /usr/include/eigen3
       "-DLANGSVR_SHARED_DIR=\"$root/../shared\"" "-DLANGSVR_TEST_DATA_DIR=\"$root/tests/data\"")
if [[ "${SANITIZE:-0}" == 1 ]]; then flags+=(-fsanitize=address,undefined -fno-omit-frame-pointer); fi
python3 "$here/transform.py" "$root/src/cuda/raster_kernels.cu" > "$out/raster_kernels.cpp"
python3 "$here/transform.py" "$root/src/cuda/raster_cuda.cu" > "$out/raster_cuda.cpp"
objs=()
compile() {  # source object
    if [[ ! -f "$2" || "$1" -nt "$2" || "$0" -nt "$2" ]]; then c++ "${flags[@]}" -c "$1" -o "$2"; fi
    objs+=("$2")
}
compile "$out/raster_kernels.cpp" "$out/raster_kernels.o" &
compile "$out/raster_cuda.cpp" "$out/raster_cuda.o"
wait
objs=("$out/raster_kernels.o" "$out/raster_cuda.o")
# The rasterizer's tests only: the training and query kernels (training_kernels.cu,
# train_step_cuda.cu, query_kernels.cu) are not transformed.
for f in "$here/emu_runtime.cpp" "$here/emu_sort.cpp" "$root"/tests/unit/cuda/test_raster_cuda*.cpp "$root/tests/support/test_main.cpp" \
         "$root/tests/support/test_support.cpp"; do
    o="$out/$(basename "${f%.cpp}").o"
    compile "$f" "$o"
done
c++ "${flags[@]}" "${objs[@]}" "$build/liblangsvr_core.a" -lfmt -lOpenEXR-3_1 -lImath-3_1 -lIlmThread-3_1 -lIex-3_1 -lstb -lz \
    -lpthread -o "$out/test_cuda_emulated"
echo "running $out/test_cuda_emulated $*"
"$out/test_cuda_emulated" "$@"
