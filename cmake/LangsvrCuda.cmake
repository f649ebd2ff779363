# SPDX-License-Identifier: Apache-2.0
# The CUDA backend (docs/cuda.md). Included by the top-level CMakeLists.txt after langsvr_core is
# defined.
#
#   LANGSVR_WITH_CUDA        ON by default when check_language(CUDA) finds nvcc, OFF otherwise.
#                            When it is OFF, nothing here runs: the CPU build is unchanged and
#                            src/cuda/cuda_stub.cpp (part of langsvr_core) reports "built without
#                            CUDA" at run time.
#   CMAKE_CUDA_ARCHITECTURES "90-real;90-virtual" (sm_90 SASS for H100/H200 plus compute_90 PTX,
#                            which newer GPUs JIT-compile) unless set by the user.
#   LANGSVR_CUDA_FMAD        OFF by default: nvcc --fmad=false, so the device code rounds every
#                            multiply and add separately, exactly like the CPU reference on x86-64,
#                            and GPU results match it to the last bit except for expf (docs/cuda.md).
#
# The kernels go into the static library langsvr_cuda (few translation units, float only, no
# relocatable device code), which langsvr_core links PUBLIC together with CUDA::cudart_static, so
# every user of langsvr_core can call include/langsvr/render/rasterizer_cuda.h. langsvr_cuda
# uses only header-inline code of the core (voxel_math.h, morton.h, math.h, camera.h), so there is
# no link cycle. The compile definition LANGSVR_HAS_CUDA=1 reaches every user.
include(CheckLanguage)

if(NOT DEFINED LANGSVR_WITH_CUDA)
  check_language(CUDA)
  if(NOT CMAKE_CUDA_COMPILER AND EXISTS "/usr/local/cuda/bin/nvcc")
    # nvcc is often installed without being on PATH.
    set(CMAKE_CUDA_COMPILER "/usr/local/cuda/bin/nvcc" CACHE FILEPATH "CUDA compiler" FORCE)
  endif()
  if(CMAKE_CUDA_COMPILER)
    set(_langsvr_cuda_default ON)
  else()
    set(_langsvr_cuda_default OFF)
  endif()
  option(LANGSVR_WITH_CUDA "Build the CUDA backend (needs nvcc; no GPU is needed to build)" ${_langsvr_cuda_default})
  message(STATUS "langsvr: CUDA compiler '${CMAKE_CUDA_COMPILER}', LANGSVR_WITH_CUDA defaults to ${_langsvr_cuda_default}")
endif()

if(NOT LANGSVR_WITH_CUDA)
  message(STATUS "langsvr: CUDA backend OFF (CPU only)")
  return()
endif()

if(NOT CMAKE_CUDA_COMPILER)
  check_language(CUDA)
endif()
if(NOT CMAKE_CUDA_COMPILER)
  message(FATAL_ERROR "langsvr: LANGSVR_WITH_CUDA=ON but no CUDA compiler was found. Put nvcc on PATH, set "
                      "CMAKE_CUDA_COMPILER=/path/to/nvcc, or configure with -DLANGSVR_WITH_CUDA=OFF.")
endif()

if(NOT DEFINED CMAKE_CUDA_ARCHITECTURES OR "${CMAKE_CUDA_ARCHITECTURES}" STREQUAL "")
  set(CMAKE_CUDA_ARCHITECTURES "90-real;90-virtual" CACHE STRING "CUDA architectures of the CUDA backend")
endif()
option(LANGSVR_CUDA_FMAD "Let nvcc contract multiply-add into FMA in the CUDA backend (faster, no longer bit-equal to the CPU)" OFF)

enable_language(CUDA)
find_package(CUDAToolkit REQUIRED)
message(STATUS "langsvr: CUDA backend ON (nvcc ${CMAKE_CUDA_COMPILER_VERSION}, architectures ${CMAKE_CUDA_ARCHITECTURES})")

file(GLOB LANGSVR_CUDA_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/src/cuda/*.cu")
add_library(langsvr_cuda STATIC ${LANGSVR_CUDA_SOURCES})
add_library(langsvr::cuda ALIAS langsvr_cuda)
# The core's headers only (no link to langsvr_core: see above).
target_include_directories(langsvr_cuda
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src ${CUDAToolkit_INCLUDE_DIRS})
target_compile_definitions(langsvr_cuda PUBLIC LANGSVR_HAS_CUDA=1)
string(REPLACE ";" "," _langsvr_cuda_archs "${CMAKE_CUDA_ARCHITECTURES}")
target_compile_definitions(langsvr_cuda PRIVATE LANGSVR_CUDA_ARCHS="${_langsvr_cuda_archs}")
target_link_libraries(langsvr_cuda PUBLIC CUDA::cudart_static)
# C++20 like the rest of the project where CMake knows nvcc's flag for it (CMake 3.25 does not:
# there the CUDA sources, and the core headers they include, are compiled as C++17). Without an
# explicit CUDA_STANDARD, CMake would take the project's CXX_STANDARD 20 and fail to generate.
if("cuda_std_20" IN_LIST CMAKE_CUDA_COMPILE_FEATURES)
  set_target_properties(langsvr_cuda PROPERTIES CUDA_STANDARD 20 CUDA_STANDARD_REQUIRED ON)
else()
  set_target_properties(langsvr_cuda PROPERTIES CUDA_STANDARD 17 CUDA_STANDARD_REQUIRED ON)
endif()
set_target_properties(langsvr_cuda PROPERTIES CUDA_EXTENSIONS OFF
  CUDA_SEPARABLE_COMPILATION OFF CUDA_RUNTIME_LIBRARY Static
  POSITION_INDEPENDENT_CODE ON CUDA_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
if(LANGSVR_CUDA_FMAD)
  set(_langsvr_fmad --fmad=true)
else()
  set(_langsvr_fmad --fmad=false)
endif()
# 20012: math.h's defaulted Vec3() carries LANGSVR_HOST_DEVICE, which nvcc notes it ignores.
# -lineinfo: source lines for compute-sanitizer and Nsight, at no run-time cost.
target_compile_options(langsvr_cuda PRIVATE
  $<$<COMPILE_LANGUAGE:CUDA>:${_langsvr_fmad} -lineinfo -diag-suppress=20012>)

target_link_libraries(langsvr_core PUBLIC langsvr_cuda)
