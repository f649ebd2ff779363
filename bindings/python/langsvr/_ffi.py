# SPDX-License-Identifier: Apache-2.0
"""ctypes declarations of the langsvr C ABI (include/langsvr/langsvr.h), in one place.

This module mirrors the header exactly: the status codes and constants, every struct (field by
field, in order; versioned structs start with ``struct_size``), the callback types and every
function's ``argtypes``/``restype``. Nothing else in the package calls into the library except
through :data:`lib` as configured here.

The library is found, in order, at:

1. the path in the environment variable ``LANGSVR_LIBRARY`` (the full path of ``liblangsvr.so``);
2. ``ctypes.util.find_library("langsvr")`` (the system linker's search path, ``ldconfig``).

Loading fails with :class:`ImportError` saying how to set ``LANGSVR_LIBRARY``, and also when the
library's version is not the one this binding was written for (:data:`BINDING_VERSION`).

ctypes releases the GIL around every foreign call (``CDLL``, not ``PyDLL``), so concurrent
renders and queries from Python threads run in parallel in the library; callbacks re-acquire it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
from ctypes import (
    CFUNCTYPE,
    POINTER,
    Structure,
    c_char_p,
    c_double,
    c_float,
    c_int32,
    c_size_t,
    c_uint8,
    c_uint32,
    c_uint64,
    c_void_p,
)
from typing import Optional, Tuple

__all__ = ["lib", "library_path", "BINDING_VERSION"]

#: (major, minor) of the C ABI this binding mirrors; the library's patch level may differ.
BINDING_VERSION: Tuple[int, int] = (0, 1)

#: Environment variable holding the full path of the shared library.
LIBRARY_ENV = "LANGSVR_LIBRARY"

# ---- status codes (langsvr_status) ------------------------------------------------------------

langsvr_status = c_int32

LANGSVR_OK = 0
LANGSVR_ERROR = -1
LANGSVR_ERROR_INVALID_ARGUMENT = -2
LANGSVR_ERROR_OUT_OF_MEMORY = -3
LANGSVR_ERROR_NOT_FOUND = -4
LANGSVR_ERROR_UNSUPPORTED = -5
LANGSVR_ERROR_VERSION = -6
LANGSVR_ERROR_IO = -7
LANGSVR_ERROR_FORMAT = -8
LANGSVR_ERROR_CANCELLED = -9
LANGSVR_ERROR_INTERNAL = -10

# ---- context constants ------------------------------------------------------------------------

LANGSVR_BACKEND_AUTO = 0
LANGSVR_BACKEND_CPU = 1
LANGSVR_BACKEND_CUDA = 2

LANGSVR_LOG_ERROR = 0
LANGSVR_LOG_WARNING = 1
LANGSVR_LOG_INFO = 2

# ---- render channels --------------------------------------------------------------------------

LANGSVR_CHANNEL_RGB = 1 << 0
LANGSVR_CHANNEL_DEPTH = 1 << 1
LANGSVR_CHANNEL_NORMAL = 1 << 2
LANGSVR_CHANNEL_FEATURE = 1 << 3
LANGSVR_CHANNEL_CONFIDENCE = 1 << 4
LANGSVR_CHANNEL_ALPHA = 1 << 5
LANGSVR_CHANNEL_MEDIAN_DEPTH = 1 << 6


# ---- opaque handles ---------------------------------------------------------------------------


class langsvr_context(Structure):
    """Opaque."""


class langsvr_scene(Structure):
    """Opaque."""


class langsvr_query_result(Structure):
    """Opaque."""


class langsvr_mesh(Structure):
    """Opaque."""


context_p = POINTER(langsvr_context)
scene_p = POINTER(langsvr_scene)
query_result_p = POINTER(langsvr_query_result)
mesh_p = POINTER(langsvr_mesh)

# ---- callbacks --------------------------------------------------------------------------------

#: int32_t (*)(void* payload, const char* text_utf8, float* out, size_t dim)
langsvr_encode_text_fn = CFUNCTYPE(c_int32, c_void_p, c_char_p, POINTER(c_float), c_size_t)
#: void (*)(void* payload, int32_t level, const char* message)
langsvr_log_fn = CFUNCTYPE(None, c_void_p, c_int32, c_char_p)


# ---- structs ----------------------------------------------------------------------------------


class langsvr_context_options(Structure):
    _fields_ = [
        ("struct_size", c_uint32),
        ("backend", c_int32),
        ("num_threads", c_int32),
        ("cuda_device", c_int32),
        ("log_fn", langsvr_log_fn),
        ("log_payload", c_void_p),
        ("clip_model_path", c_char_p),
        ("encode_text", langsvr_encode_text_fn),
        ("encode_text_payload", c_void_p),
        ("encode_text_dim", c_int32),
    ]


class langsvr_camera(Structure):
    """Not versioned: the header gives it no struct_size."""

    _fields_ = [
        ("width", c_int32),
        ("height", c_int32),
        ("fx", c_double),
        ("fy", c_double),
        ("cx", c_double),
        ("cy", c_double),
        ("rotation", c_double * 9),
        ("position", c_double * 3),
    ]


class langsvr_scene_info(Structure):
    _fields_ = [
        ("struct_size", c_uint32),
        ("num_voxels", c_uint64),
        ("num_grid_points", c_uint64),
        ("bounds_min", c_double * 3),
        ("bounds_max", c_double * 3),
        ("unbounded", c_int32),
        ("sh_degree", c_int32),
        ("feature_dim", c_int32),
        ("has_language", c_int32),
        ("embedding_dim", c_int32),
        ("num_levels", c_int32),
        ("num_cameras", c_int32),
        ("background", c_float),
    ]


class langsvr_render_buffers(Structure):
    _fields_ = [
        ("struct_size", c_uint32),
        ("channels", c_uint32),
        ("rgb", POINTER(c_float)),
        ("depth", POINTER(c_float)),
        ("normal", POINTER(c_float)),
        ("feature", POINTER(c_float)),
        ("confidence", POINTER(c_float)),
        ("alpha", POINTER(c_float)),
        ("median_depth", POINTER(c_float)),
        ("supersample", c_float),
    ]


class langsvr_query_options(Structure):
    _fields_ = [
        ("struct_size", c_uint32),
        ("camera", POINTER(langsvr_camera)),
        ("voxel_threshold", c_float),
        ("min_opacity", c_float),
        ("relative_threshold", c_float),
    ]


class langsvr_mesh_options(Structure):
    _fields_ = [
        ("struct_size", c_uint32),
        ("cameras", POINTER(langsvr_camera)),
        ("num_cameras", c_int32),
        ("band", c_float),
        ("min_alpha", c_float),
        ("all_voxels", c_int32),
        ("query", query_result_p),
    ]


class langsvr_progress(Structure):
    _fields_ = [
        ("struct_size", c_uint32),
        ("stage", c_char_p),
        ("iteration", c_int32),
        ("total", c_int32),
        ("loss", c_double),
        ("psnr", c_double),
        ("voxels", c_uint64),
        ("elapsed_seconds", c_double),
        ("eta_seconds", c_double),
        ("event", c_char_p),
    ]


#: int32_t (*)(void* payload, const langsvr_progress* progress)
langsvr_progress_fn = CFUNCTYPE(c_int32, c_void_p, POINTER(langsvr_progress))


class langsvr_train_options(Structure):
    _fields_ = [
        ("struct_size", c_uint32),
        ("iterations", c_int32),
        ("seed", c_uint64),
        ("feature_dim", c_int32),
        ("max_width", c_int32),
        ("downscale", c_int32),
        ("synth_views", c_int32),
        ("synth_width", c_int32),
        ("synth_height", c_int32),
        ("checkpoint_path", c_char_p),
        ("checkpoint_every", c_int32),
        ("resume", c_int32),
        ("overrides", POINTER(c_char_p)),
        ("num_overrides", c_uint32),
        ("progress_fn", langsvr_progress_fn),
        ("progress_payload", c_void_p),
        ("progress_every", c_int32),
    ]


# ---- functions: (name, restype, argtypes) -----------------------------------------------------

_double3 = POINTER(c_double)  # const double[3] / double[3]

_FUNCTIONS = [
    # errors and version
    ("langsvr_last_error", c_char_p, []),
    ("langsvr_status_string", c_char_p, [langsvr_status]),
    ("langsvr_version", c_uint32, []),
    ("langsvr_version_string", c_char_p, []),
    # context
    ("langsvr_context_options_init", langsvr_status, [POINTER(langsvr_context_options), c_uint32]),
    ("langsvr_context_create", langsvr_status, [POINTER(context_p), POINTER(langsvr_context_options)]),
    ("langsvr_context_retain", None, [context_p]),
    ("langsvr_context_release", None, [context_p]),
    ("langsvr_context_backend", c_int32, [context_p]),
    ("langsvr_context_backend_name", c_char_p, [context_p]),
    # cameras
    (
        "langsvr_camera_look_at",
        langsvr_status,
        [POINTER(langsvr_camera), _double3, _double3, _double3, c_int32, c_int32, c_double],
    ),
    # scenes
    ("langsvr_scene_load", langsvr_status, [POINTER(scene_p), context_p, c_char_p]),
    ("langsvr_scene_save", langsvr_status, [scene_p, c_char_p]),
    ("langsvr_scene_retain", None, [scene_p]),
    ("langsvr_scene_release", None, [scene_p]),
    ("langsvr_scene_get_info", langsvr_status, [scene_p, POINTER(langsvr_scene_info)]),
    ("langsvr_scene_get_camera", langsvr_status, [scene_p, c_int32, POINTER(langsvr_camera)]),
    # rendering
    (
        "langsvr_render",
        langsvr_status,
        [scene_p, POINTER(langsvr_camera), POINTER(langsvr_render_buffers)],
    ),
    # queries
    ("langsvr_query_options_init", langsvr_status, [POINTER(langsvr_query_options), c_uint32]),
    (
        "langsvr_query_text",
        langsvr_status,
        [POINTER(query_result_p), scene_p, c_char_p, POINTER(langsvr_query_options)],
    ),
    (
        "langsvr_query_embedding",
        langsvr_status,
        [POINTER(query_result_p), scene_p, POINTER(c_float), c_size_t, POINTER(langsvr_query_options)],
    ),
    ("langsvr_query_result_retain", None, [query_result_p]),
    ("langsvr_query_result_release", None, [query_result_p]),
    (
        "langsvr_query_result_relevancy_map",
        POINTER(c_float),
        [query_result_p, POINTER(c_int32), POINTER(c_int32)],
    ),
    (
        "langsvr_query_result_mask",
        POINTER(c_uint8),
        [query_result_p, POINTER(c_int32), POINTER(c_int32)],
    ),
    (
        "langsvr_query_result_best_pixel",
        langsvr_status,
        [query_result_p, POINTER(c_int32), POINTER(c_int32)],
    ),
    ("langsvr_query_result_voxel_relevancy", POINTER(c_float), [query_result_p, POINTER(c_uint64)]),
    ("langsvr_query_result_voxel_mask", POINTER(c_uint8), [query_result_p, POINTER(c_uint64)]),
    (
        "langsvr_query_result_best_box",
        langsvr_status,
        [query_result_p, _double3, _double3, _double3],
    ),
    ("langsvr_query_result_num_instances", c_int32, [query_result_p]),
    (
        "langsvr_query_result_instance",
        langsvr_status,
        [query_result_p, c_int32, _double3, _double3, _double3, POINTER(c_uint64), POINTER(c_float)],
    ),
    ("langsvr_query_result_save_ply", langsvr_status, [query_result_p, c_char_p]),
    ("langsvr_query_result_save_voxels", langsvr_status, [query_result_p, c_char_p]),
    # meshes
    ("langsvr_mesh_options_init", langsvr_status, [POINTER(langsvr_mesh_options), c_uint32]),
    ("langsvr_mesh_extract", langsvr_status, [POINTER(mesh_p), scene_p, POINTER(langsvr_mesh_options)]),
    ("langsvr_mesh_retain", None, [mesh_p]),
    ("langsvr_mesh_release", None, [mesh_p]),
    ("langsvr_mesh_positions", POINTER(c_float), [mesh_p, POINTER(c_uint64)]),
    ("langsvr_mesh_normals", POINTER(c_float), [mesh_p, POINTER(c_uint64)]),
    ("langsvr_mesh_colors", POINTER(c_uint8), [mesh_p, POINTER(c_uint64)]),
    ("langsvr_mesh_triangles", POINTER(c_uint32), [mesh_p, POINTER(c_uint64)]),
    ("langsvr_mesh_relevancy", POINTER(c_float), [mesh_p, POINTER(c_uint64)]),
    ("langsvr_mesh_labels", POINTER(c_int32), [mesh_p, POINTER(c_uint64)]),
    ("langsvr_mesh_save", langsvr_status, [mesh_p, c_char_p]),
    # training
    ("langsvr_train_options_init", langsvr_status, [POINTER(langsvr_train_options), c_uint32]),
    (
        "langsvr_train",
        langsvr_status,
        [POINTER(scene_p), context_p, c_char_p, POINTER(langsvr_train_options)],
    ),
]


def version_tuple(number: int) -> Tuple[int, int, int]:
    """Splits a LANGSVR_VERSION_NUMBER (major * 10000 + minor * 100 + patch)."""
    return number // 10000, (number // 100) % 100, number % 100


def check_version(number: int, path: str = "liblangsvr") -> None:
    """Raises ImportError unless `number`'s major.minor is :data:`BINDING_VERSION`."""
    major, minor, patch = version_tuple(number)
    if (major, minor) != BINDING_VERSION:
        raise ImportError(
            f"langsvr: the library {path} is version {major}.{minor}.{patch}, but this Python "
            f"binding was written for the C ABI {BINDING_VERSION[0]}.{BINDING_VERSION[1]}.x; "
            f"install the matching binding, or point {LIBRARY_ENV} at a {BINDING_VERSION[0]}."
            f"{BINDING_VERSION[1]} build of liblangsvr"
        )


def _find_library() -> Tuple[str, str]:
    """Returns (what to pass to CDLL, how it was found)."""
    env = os.environ.get(LIBRARY_ENV)
    if env:
        return env, f"${LIBRARY_ENV}"
    found = ctypes.util.find_library("langsvr")
    if found:
        return found, 'ctypes.util.find_library("langsvr")'
    raise ImportError(
        "langsvr: cannot find the shared library liblangsvr. Build it (cmake --build build "
        "--target langsvr) and set the environment variable "
        f"{LIBRARY_ENV} to its full path, e.g. export {LIBRARY_ENV}=/path/to/build/liblangsvr.so "
        "(or install it where the system linker finds it)."
    )


def _load() -> Tuple[ctypes.CDLL, str]:
    path, how = _find_library()
    try:
        library = ctypes.CDLL(path)
    except OSError as e:
        raise ImportError(
            f"langsvr: cannot load the shared library {path!r} (found via {how}): {e}. "
            f"Set {LIBRARY_ENV} to the full path of a working liblangsvr.so."
        ) from e
    missing = []
    for name, restype, argtypes in _FUNCTIONS:
        try:
            fn = getattr(library, name)
        except AttributeError:
            missing.append(name)
            continue
        fn.restype = restype
        fn.argtypes = argtypes
    if missing:
        raise ImportError(f"langsvr: the library {path!r} lacks the C ABI functions {', '.join(missing)}")
    check_version(int(library.langsvr_version()), path)
    return library, path


lib: ctypes.CDLL
library_path: str
lib, library_path = _load()


def decode(value: Optional[bytes]) -> str:
    """A C string from the library (UTF-8) as str; None gives ""."""
    return value.decode("utf-8", errors="replace") if value is not None else ""
