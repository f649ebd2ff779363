# SPDX-License-Identifier: Apache-2.0
"""langsvr: sparse-voxel scenes with language features, from Python.

A pure-Python (ctypes + NumPy) binding of the stable C ABI ``include/langsvr/langsvr.h``.

Quick start::

    import langsvr

    with langsvr.Context() as ctx:
        scene = langsvr.train(ctx, "synth", iterations=500)
        scene.save("synth.lsvr")
        images = scene.render(scene.camera(0), channels=("rgb", "depth"))
        result = scene.query_text("red ball", camera=scene.camera(0))
        print(result.best_pixel, result.best_box)

Ownership: every object owns one reference to its C handle and drops it in :meth:`close` (or
when garbage-collected, or at the end of a ``with`` block). A scene keeps its context alive and a
query result keeps its scene alive, so objects may be closed in any order. Arrays returned by
this module are NumPy copies that never point into library memory.

Threads: a scene may be rendered and queried from many Python threads at once; the library runs
without the GIL during each call (ctypes releases it), and re-acquires it for callbacks.
"""

from __future__ import annotations

import ctypes
import contextlib
import os
import signal
import sys
import threading
import types
from ctypes import byref, c_char_p, c_double, c_float, c_int32, c_uint64, sizeof
from dataclasses import dataclass, field
from typing import (
    Any,
    Callable,
    Dict,
    Iterable,
    Iterator,
    List,
    Mapping,
    Optional,
    Sequence,
    Tuple,
    TypeVar,
    Union,
)

import numpy as np

from . import _ffi
from ._ffi import lib

__all__ = [
    "__version__",
    "version",
    "version_info",
    "library_path",
    "status_string",
    "LangsvrError",
    "InvalidArgumentError",
    "OutOfMemoryError",
    "NotFoundError",
    "UnsupportedError",
    "VersionError",
    "LangsvrIOError",
    "FormatError",
    "CancelledError",
    "InternalError",
    "LOG_ERROR",
    "LOG_WARNING",
    "LOG_INFO",
    "CHANNELS",
    "Context",
    "Camera",
    "SceneInfo",
    "Scene",
    "Instance",
    "QueryResult",
    "Mesh",
    "train",
]

#: Version of this binding (it wraps the C ABI of the same major.minor).
__version__ = "0.1.0"

#: Full path or name of the loaded shared library.
library_path: str = _ffi.library_path

LOG_ERROR = _ffi.LANGSVR_LOG_ERROR
LOG_WARNING = _ffi.LANGSVR_LOG_WARNING
LOG_INFO = _ffi.LANGSVR_LOG_INFO

PathLike = Union[str, bytes, "os.PathLike[str]", "os.PathLike[bytes]"]
Vec3 = Tuple[float, float, float]


def version() -> str:
    """The library's version string at run time, e.g. ``"0.1.0"``."""
    return _ffi.decode(lib.langsvr_version_string())


def version_info() -> Tuple[int, int, int]:
    """The library's (major, minor, patch) at run time."""
    return _ffi.version_tuple(int(lib.langsvr_version()))


def status_string(status: int) -> str:
    """Name of a C status code, e.g. ``status_string(-7) == "LANGSVR_ERROR_IO"``."""
    return _ffi.decode(lib.langsvr_status_string(int(status)))


# ---- errors ---------------------------------------------------------------------------------


class LangsvrError(Exception):
    """A failed library call.

    Attributes:
        status: the C status code (negative).
        status_name: its name, e.g. ``"LANGSVR_ERROR_IO"``.
        message: ``langsvr_last_error()`` of the failed call.
    """

    def __init__(self, message: str, status: int = _ffi.LANGSVR_ERROR, status_name: Optional[str] = None) -> None:
        super().__init__(message)
        self.status = int(status)
        self.status_name = status_name if status_name is not None else status_string(status)
        self.message = message

    def __str__(self) -> str:
        return f"{self.message} [{self.status_name}]" if self.message else self.status_name


class InvalidArgumentError(LangsvrError, ValueError):
    """LANGSVR_ERROR_INVALID_ARGUMENT: a bad value or option (also raised for bad Python arguments)."""


class OutOfMemoryError(LangsvrError, MemoryError):
    """LANGSVR_ERROR_OUT_OF_MEMORY: an allocation or a voxel/memory budget failed."""


class NotFoundError(LangsvrError, LookupError):
    """LANGSVR_ERROR_NOT_FOUND: no match, no such camera or option."""


class UnsupportedError(LangsvrError):
    """LANGSVR_ERROR_UNSUPPORTED: not in this build (e.g. CUDA) or not configured (e.g. no text encoder)."""


class VersionError(LangsvrError):
    """LANGSVR_ERROR_VERSION: a bad struct size, or a file of another major version."""


class LangsvrIOError(LangsvrError, OSError):
    """LANGSVR_ERROR_IO: a file could not be read or written."""


class FormatError(LangsvrError):
    """LANGSVR_ERROR_FORMAT: a file is malformed or corrupt."""


class CancelledError(LangsvrError):
    """LANGSVR_ERROR_CANCELLED: a progress callback asked to stop."""


class InternalError(LangsvrError):
    """LANGSVR_ERROR_INTERNAL: a bug in the library; please report it with the message."""


_ERROR_CLASSES: Dict[int, type] = {
    _ffi.LANGSVR_ERROR: LangsvrError,
    _ffi.LANGSVR_ERROR_INVALID_ARGUMENT: InvalidArgumentError,
    _ffi.LANGSVR_ERROR_OUT_OF_MEMORY: OutOfMemoryError,
    _ffi.LANGSVR_ERROR_NOT_FOUND: NotFoundError,
    _ffi.LANGSVR_ERROR_UNSUPPORTED: UnsupportedError,
    _ffi.LANGSVR_ERROR_VERSION: VersionError,
    _ffi.LANGSVR_ERROR_IO: LangsvrIOError,
    _ffi.LANGSVR_ERROR_FORMAT: FormatError,
    _ffi.LANGSVR_ERROR_CANCELLED: CancelledError,
    _ffi.LANGSVR_ERROR_INTERNAL: InternalError,
}


def _error(status: int, message: str) -> LangsvrError:
    cls = _ERROR_CLASSES.get(int(status), LangsvrError)
    return cls(message, status)


def _invalid(message: str) -> InvalidArgumentError:
    return InvalidArgumentError(message, _ffi.LANGSVR_ERROR_INVALID_ARGUMENT)


# ---- calling the library; exceptions raised in callbacks -------------------------------------


class _CallState(threading.local):
    """Per thread: how deep we are in library calls, and exceptions raised by callbacks."""

    def __init__(self) -> None:
        self.depth = 0
        self.pending: List[BaseException] = []


_state = _CallState()


def _report_unraisable(exc: BaseException, where: str) -> None:
    hook = getattr(sys, "unraisablehook", None)
    if hook is None:  # pragma: no cover - interpreter shutting down
        return
    hook(
        types.SimpleNamespace(
            exc_type=type(exc),
            exc_value=exc,
            exc_traceback=exc.__traceback__,
            err_msg=f"Exception ignored in a langsvr {where} callback called outside a langsvr call",
            object=None,
        )
    )


def _stash(exc: BaseException, where: str) -> None:
    """Called by callback trampolines: keeps `exc` to re-raise once the C call returns."""
    if _state.depth > 0:
        _state.pending.append(exc)
    else:  # a library thread calling back outside any call of ours (e.g. a log message)
        _report_unraisable(exc, where)


def _call(fn: Any, *args: Any, allow: Tuple[int, ...] = ()) -> int:
    """Calls a status-returning C function; raises the callback's or the library's error.

    Returns the status (LANGSVR_OK or one of `allow`)."""
    _state.depth += 1
    try:
        status = int(fn(*args))
        message = _ffi.decode(lib.langsvr_last_error()) if status < 0 else ""
    finally:
        _state.depth -= 1
    if _state.depth == 0 and _state.pending:
        first = _state.pending[0]
        _state.pending.clear()
        raise first
    if status < 0 and status not in allow:
        raise _error(status, message)
    return status


def _call_create(release_fn: Any, fn: Any, handle: Any, *args: Any) -> None:
    """_call for a function returning a new handle through `handle` (its first argument): if
    the call raises (e.g. a callback's exception after the library succeeded), the new handle is
    released instead of leaked."""
    try:
        _call(fn, byref(handle), *args)
    except BaseException:
        if handle:
            release_fn(handle)
        raise


def _path_bytes(path: PathLike) -> bytes:
    """A path as the bytes the C ABI takes (UTF-8 on every supported platform)."""
    out = os.fsencode(path)
    if b"\0" in out:
        raise _invalid(f"path {path!r} contains a NUL character")
    return out


def _text_bytes(text: str, what: str = "text") -> bytes:
    if not isinstance(text, str):
        raise TypeError(f"{what} must be a str, not {type(text).__name__}")
    out = text.encode("utf-8")
    if b"\0" in out:
        raise _invalid(f"{what} contains a NUL character")
    return out


def _vec3(values: Iterable[float], what: str) -> "ctypes.Array[c_double]":
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if v.shape != (3,):
        raise _invalid(f"{what} must have 3 values, got {v.shape[0]}")
    return (c_double * 3)(*v.tolist())


# ---- handles ---------------------------------------------------------------------------------


_H = TypeVar("_H", bound="_Handle")


class _Handle:
    """One owned reference to a C handle; released by close(), `with` or garbage collection.

    Every call borrows an extra reference for its duration, so closing an object while another
    thread uses it is safe (the C object lives until that call returns)."""

    _retain_fn: Any = None
    _release_fn: Any = None
    _kind = "object"

    def __init__(self, handle: Any) -> None:
        self._lock = threading.Lock()
        self._handle = handle if handle else None

    def _release(self) -> None:
        lock = getattr(self, "_lock", None)
        if lock is None:  # __init__ did not get far
            return
        with lock:
            handle, self._handle = self._handle, None
        if handle:
            type(self)._release_fn(handle)

    def close(self) -> None:
        """Drops this object's reference to the C handle. Idempotent; objects made from this one
        (scenes of a context, results of a scene) stay usable."""
        self._release()

    def __del__(self) -> None:
        try:
            self._release()
        except Exception:  # pragma: no cover - interpreter shutdown
            pass

    def __enter__(self: _H) -> _H:
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        """True once close() was called."""
        return self._handle is None

    def _borrow(self) -> Any:
        with self._lock:
            handle = self._handle
            if not handle:
                raise ValueError(f"this langsvr {self._kind} is closed")
            type(self)._retain_fn(handle)
        return handle

    def _unborrow(self, handle: Any) -> None:
        type(self)._release_fn(handle)


class _Borrowed:
    """`with _use(obj) as h:` holds a reference to obj's C handle for the block."""

    __slots__ = ("_owner", "_handle")

    def __init__(self, owner: _Handle) -> None:
        self._owner = owner
        self._handle = None

    def __enter__(self) -> Any:
        self._handle = self._owner._borrow()
        return self._handle

    def __exit__(self, *exc_info: Any) -> None:
        self._owner._unborrow(self._handle)


def _use(owner: _Handle) -> _Borrowed:
    return _Borrowed(owner)


# ---- context ---------------------------------------------------------------------------------

_BACKENDS = {
    "auto": _ffi.LANGSVR_BACKEND_AUTO,
    "cpu": _ffi.LANGSVR_BACKEND_CPU,
    "cuda": _ffi.LANGSVR_BACKEND_CUDA,
}
_BACKEND_NAMES = {v: k for k, v in _BACKENDS.items()}

TextEncoder = Callable[[str], Sequence[float]]
LogFunction = Callable[[int, str], Any]


def _make_log_trampoline(log: LogFunction) -> Any:
    def trampoline(_payload: Any, level: int, message: Optional[bytes]) -> None:
        try:
            log(int(level), _ffi.decode(message))
        except BaseException as e:  # must not unwind into C
            _stash(e, "log")

    return _ffi.langsvr_log_fn(trampoline)


def _make_encode_trampoline(encoder: TextEncoder) -> Any:
    def trampoline(_payload: Any, text: Optional[bytes], out: Any, dim: int) -> int:
        try:
            values = np.ascontiguousarray(np.asarray(encoder(_ffi.decode(text)), dtype=np.float32).reshape(-1))
            if values.shape[0] != dim:
                raise ValueError(f"text_encoder returned {values.shape[0]} values for {_ffi.decode(text)!r}, expected {dim}")
            ctypes.memmove(out, values.ctypes.data, int(dim) * 4)
            return 0
        except BaseException as e:  # must not unwind into C
            _stash(e, "text encoder")
            return 1

    return _ffi.langsvr_encode_text_fn(trampoline)


class Context(_Handle):
    """A library context: the backend, logging and text encoders.

    Args:
        backend: ``"auto"`` (the GPU when one is built in and usable, else the CPU), ``"cpu"`` or
            ``"cuda"`` (:class:`UnsupportedError` if this build or machine has none).
        num_threads: CPU threads; 0 uses ``LANGSVR_NUM_THREADS`` or all cores. The thread count is
            process-wide and fixed by the first work done; a later different request only logs
            a warning.
        clip_model_path: CLIP text weights for scenes whose features are CLIP's: a safetensors
            file from scripts/convert_clip_weights.py, encoded natively (no Python at query time).
        text_encoder: a callable ``text -> sequence of text_encoder_dim floats`` used for scenes
            whose metadata names no built-in encoder (or CLIP without a model path). It is
            called from the querying thread, with the GIL held. An exception it raises fails
            the query and is re-raised from the query call.
        text_encoder_dim: the width of text_encoder's output (512 for CLIP ViT-B/16).
        log: ``callable(level, message)`` receiving every error and progress message
            (:data:`LOG_ERROR`, :data:`LOG_WARNING`, :data:`LOG_INFO`). It may be called from any
            thread. An exception it raises is re-raised from the library call that logged it
            (or sent to ``sys.unraisablehook`` if it came from outside one).
        cuda_device: the CUDA device; -1 for the current one.

    The callbacks stay alive as long as this object, and every scene and result made from it
    keeps a reference to it.
    """

    _retain_fn = lib.langsvr_context_retain
    _release_fn = lib.langsvr_context_release
    _kind = "context"

    def __init__(
        self,
        backend: Union[str, int] = "auto",
        num_threads: int = 0,
        clip_model_path: Optional[PathLike] = None,
        text_encoder: Optional[TextEncoder] = None,
        text_encoder_dim: int = 512,
        log: Optional[LogFunction] = None,
        cuda_device: int = -1,
    ) -> None:
        super().__init__(None)
        if isinstance(backend, str):
            try:
                backend_code = _BACKENDS[backend.lower()]
            except KeyError:
                raise _invalid(f"backend must be one of {sorted(_BACKENDS)}, not {backend!r}") from None
        else:
            backend_code = int(backend)
        if text_encoder is not None and not callable(text_encoder):
            raise TypeError("text_encoder must be callable (text -> sequence of floats)")
        if log is not None and not callable(log):
            raise TypeError("log must be callable (level, message)")
        opts = _ffi.langsvr_context_options()
        _call(lib.langsvr_context_options_init, byref(opts), sizeof(opts))
        opts.backend = backend_code
        opts.num_threads = int(num_threads)
        opts.cuda_device = int(cuda_device)
        # Kept on the object: the C context calls them for as long as it lives, and every
        # scene/result made from it holds a reference to this object.
        self._log = log
        self._text_encoder = text_encoder
        self._log_cb = _make_log_trampoline(log) if log is not None else None
        self._encode_cb = _make_encode_trampoline(text_encoder) if text_encoder is not None else None
        if self._log_cb is not None:
            opts.log_fn = self._log_cb
        clip = _path_bytes(clip_model_path) if clip_model_path is not None else None
        opts.clip_model_path = clip
        if self._encode_cb is not None:
            opts.encode_text = self._encode_cb
            opts.encode_text_dim = int(text_encoder_dim)
        handle = _ffi.context_p()
        _call_create(lib.langsvr_context_release, lib.langsvr_context_create, handle, byref(opts))
        self._handle = handle

    @property
    def backend(self) -> str:
        """The backend in use: ``"cpu"`` or ``"cuda"`` (never ``"auto"``)."""
        with _use(self) as h:
            code = int(lib.langsvr_context_backend(h))
        return _BACKEND_NAMES.get(code, str(code))

    @property
    def backend_name(self) -> str:
        """Human-readable description of the backend, e.g. ``"CPU, 16 threads"``."""
        with _use(self) as h:
            return _ffi.decode(lib.langsvr_context_backend_name(h))

    def __repr__(self) -> str:
        if self.closed:
            return "<langsvr.Context (closed)>"
        return f"<langsvr.Context {self.backend_name!r}>"


# ---- cameras ---------------------------------------------------------------------------------


@dataclass(eq=False)
class Camera:
    """A pinhole camera in OpenCV axes (x right, y down, z forward).

    ``rotation`` is the 3x3 camera-to-world matrix (column j = camera axis j in world space) and
    ``position`` the camera centre in world space; pixel (0, 0)'s centre is at (0.5, 0.5).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        self.width = int(self.width)
        self.height = int(self.height)
        self.fx, self.fy, self.cx, self.cy = float(self.fx), float(self.fy), float(self.cx), float(self.cy)
        self.rotation = np.array(self.rotation, dtype=np.float64).reshape(3, 3)
        self.position = np.array(self.position, dtype=np.float64).reshape(3)

    @classmethod
    def look_at(
        cls,
        eye: Iterable[float],
        target: Iterable[float],
        up: Iterable[float],
        width: int,
        height: int,
        fov_x_degrees: float = 60.0,
    ) -> "Camera":
        """A camera at `eye` looking at `target`, with `up` roughly up; horizontal field of view in degrees."""
        out = _ffi.langsvr_camera()
        _call(
            lib.langsvr_camera_look_at,
            byref(out),
            _vec3(eye, "eye"),
            _vec3(target, "target"),
            _vec3(up, "up"),
            int(width),
            int(height),
            float(fov_x_degrees),
        )
        return cls._from_c(out)

    @property
    def shape(self) -> Tuple[int, int]:
        """(height, width), the shape of its images."""
        return self.height, self.width

    @classmethod
    def _from_c(cls, c: _ffi.langsvr_camera) -> "Camera":
        return cls(
            width=c.width,
            height=c.height,
            fx=c.fx,
            fy=c.fy,
            cx=c.cx,
            cy=c.cy,
            rotation=np.array(c.rotation[:], dtype=np.float64).reshape(3, 3),
            position=np.array(c.position[:], dtype=np.float64),
        )

    def _to_c(self) -> _ffi.langsvr_camera:
        c = _ffi.langsvr_camera()
        c.width, c.height = int(self.width), int(self.height)
        c.fx, c.fy, c.cx, c.cy = float(self.fx), float(self.fy), float(self.cx), float(self.cy)
        rot = np.asarray(self.rotation, dtype=np.float64).reshape(-1)
        pos = np.asarray(self.position, dtype=np.float64).reshape(-1)
        if rot.shape != (9,) or pos.shape != (3,):
            raise _invalid("Camera.rotation must be 3x3 and Camera.position 3 values")
        c.rotation[:] = rot.tolist()
        c.position[:] = pos.tolist()
        return c

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Camera):
            return NotImplemented
        return (
            (self.width, self.height, self.fx, self.fy, self.cx, self.cy)
            == (other.width, other.height, other.fx, other.fy, other.cx, other.cy)
            and np.array_equal(self.rotation, other.rotation)
            and np.array_equal(self.position, other.position)
        )


# ---- scenes ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class SceneInfo:
    """Facts about a scene (``langsvr_scene_info``)."""

    num_voxels: int
    num_grid_points: int
    bounds_min: Vec3  #: the main (foreground) region, world space
    bounds_max: Vec3
    unbounded: bool  #: background shells surround the main region
    sh_degree: int  #: active spherical-harmonics degree
    feature_dim: int  #: language channels per voxel (levels x latent), 0 if none
    has_language: bool  #: text queries can be answered (given an encoder)
    embedding_dim: int  #: width of query embeddings, 0 without language
    num_levels: int  #: LangSplat levels trained (1..3), 0 without language
    num_cameras: int  #: cameras stored in the scene
    background: Optional[float]  #: constant background grey level; None for none (< 0 in C)


#: Render channel names and their C bits, in the order images are returned.
CHANNELS: Dict[str, int] = {
    "rgb": _ffi.LANGSVR_CHANNEL_RGB,
    "depth": _ffi.LANGSVR_CHANNEL_DEPTH,
    "normal": _ffi.LANGSVR_CHANNEL_NORMAL,
    "feature": _ffi.LANGSVR_CHANNEL_FEATURE,
    "confidence": _ffi.LANGSVR_CHANNEL_CONFIDENCE,
    "alpha": _ffi.LANGSVR_CHANNEL_ALPHA,
    "median_depth": _ffi.LANGSVR_CHANNEL_MEDIAN_DEPTH,
}


def _query_options(
    camera: Optional[Camera], voxel_threshold: float, min_opacity: float, relative_threshold: float
) -> Tuple[_ffi.langsvr_query_options, Optional[_ffi.langsvr_camera]]:
    opts = _ffi.langsvr_query_options()
    _call(lib.langsvr_query_options_init, byref(opts), sizeof(opts))
    c_cam = camera._to_c() if camera is not None else None
    if c_cam is not None:
        opts.camera = ctypes.pointer(c_cam)
    opts.voxel_threshold = float(voxel_threshold)
    opts.min_opacity = float(min_opacity)
    opts.relative_threshold = float(relative_threshold)
    return opts, c_cam


class Scene(_Handle):
    """A trained sparse-voxel scene. Make one with :meth:`Scene.load` or :func:`train`.

    A scene may be rendered and queried from many threads at once. It keeps its
    :class:`Context` alive.
    """

    _retain_fn = lib.langsvr_scene_retain
    _release_fn = lib.langsvr_scene_release
    _kind = "scene"

    def __init__(self, handle: Any, context: Context) -> None:
        """Internal: wraps an owned ``langsvr_scene*``; use :meth:`load` or :func:`train`."""
        super().__init__(handle)
        self._context = context

    @property
    def context(self) -> Context:
        """The context the scene was made with."""
        return self._context

    @classmethod
    def load(cls, context: Context, path: PathLike) -> "Scene":
        """Loads a ``.lsvr`` file.

        Raises:
            LangsvrIOError: it cannot be read. FormatError: it is corrupt or truncated.
            VersionError: it is of another major format version.
        """
        if not isinstance(context, Context):
            raise TypeError("context must be a langsvr.Context")
        p = _path_bytes(path)
        handle = _ffi.scene_p()
        with _use(context) as ctx:
            _call_create(lib.langsvr_scene_release, lib.langsvr_scene_load, handle, ctx, p)
        return cls(handle, context)

    def save(self, path: PathLike) -> None:
        """Writes the scene as a ``.lsvr`` file, atomically (an existing file is replaced only by a complete one)."""
        p = _path_bytes(path)
        with _use(self) as h:
            _call(lib.langsvr_scene_save, h, p)

    @property
    def info(self) -> SceneInfo:
        """Facts about the scene (a new :class:`SceneInfo` each time)."""
        c = _ffi.langsvr_scene_info()
        c.struct_size = sizeof(c)
        with _use(self) as h:
            _call(lib.langsvr_scene_get_info, h, byref(c))
        return SceneInfo(
            num_voxels=int(c.num_voxels),
            num_grid_points=int(c.num_grid_points),
            bounds_min=tuple(c.bounds_min[:]),  # type: ignore[arg-type]
            bounds_max=tuple(c.bounds_max[:]),  # type: ignore[arg-type]
            unbounded=bool(c.unbounded),
            sh_degree=int(c.sh_degree),
            feature_dim=int(c.feature_dim),
            has_language=bool(c.has_language),
            embedding_dim=int(c.embedding_dim),
            num_levels=int(c.num_levels),
            num_cameras=int(c.num_cameras),
            background=float(c.background) if c.background >= 0 else None,
        )

    def camera(self, index: int) -> Camera:
        """Camera `index` stored in the scene (e.g. a training view). NotFoundError if out of range."""
        out = _ffi.langsvr_camera()
        with _use(self) as h:
            _call(lib.langsvr_scene_get_camera, h, int(index), byref(out))
        return Camera._from_c(out)

    def cameras(self) -> List[Camera]:
        """All cameras stored in the scene."""
        return [self.camera(i) for i in range(self.info.num_cameras)]

    def render(
        self, camera: Camera, channels: Union[str, Iterable[str]] = ("rgb",), supersample: float = 0.0
    ) -> Dict[str, np.ndarray]:
        """Renders `camera`; returns ``{channel: float32 array}``.

        ``supersample`` renders at that multiple of the camera's size (1 to 4) and box-averages
        down; 0 takes the scene's own factor (the training's, for scenes trained supersampled;
        else 1).

        Channels (see :data:`CHANNELS`): ``"rgb"`` (H, W, 3) linear in [0, 1] with the
        background; ``"depth"`` (H, W) z-depth, 0 where empty; ``"normal"`` (H, W, 3) world
        space; ``"feature"`` (H, W, feature_dim) language latents; ``"confidence"`` (H, W) in
        (0, 1); ``"alpha"`` (H, W) opacity; ``"median_depth"`` (H, W) z-depth where the
        transmittance falls to 0.5, 0 where it never does.
        """
        if isinstance(channels, str):
            channels = (channels,)
        names = list(dict.fromkeys(channels))
        unknown = [n for n in names if n not in CHANNELS]
        if unknown:
            raise _invalid(f"unknown render channel(s) {unknown}; known: {list(CHANNELS)}")
        if not names:
            raise _invalid("no render channel requested")
        if not isinstance(camera, Camera):
            raise TypeError("camera must be a langsvr.Camera")
        c_cam = camera._to_c()
        h_, w_ = camera.height, camera.width
        if h_ <= 0 or w_ <= 0:
            raise _invalid(f"camera size {w_}x{h_} is not positive")
        feature_dim = self.info.feature_dim if "feature" in names else 0
        shapes = {
            "rgb": (h_, w_, 3),
            "depth": (h_, w_),
            "normal": (h_, w_, 3),
            "feature": (h_, w_, feature_dim),
            "confidence": (h_, w_),
            "alpha": (h_, w_),
            "median_depth": (h_, w_),
        }
        out = {n: np.empty(shapes[n], dtype=np.float32) for n in names}
        buffers = _ffi.langsvr_render_buffers()
        buffers.struct_size = sizeof(buffers)
        buffers.supersample = float(supersample)
        for n, arr in out.items():
            buffers.channels |= CHANNELS[n]
            setattr(buffers, n, arr.ctypes.data_as(ctypes.POINTER(c_float)))
        with _use(self) as h:
            _call(lib.langsvr_render, h, byref(c_cam), byref(buffers))
        return out

    def query_text(
        self,
        text: str,
        camera: Optional[Camera] = None,
        voxel_threshold: float = 0.5,
        min_opacity: float = 0.1,
        relative_threshold: float = 0.5,
    ) -> "QueryResult":
        """Relevancy of `text` over the scene, encoded with the scene's text encoder.

        Args:
            text: the query, e.g. ``"red ball"``.
            camera: if given, a 2D relevancy map, mask and best pixel are computed for it.
            voxel_threshold: per-voxel relevancy above which a voxel belongs to the 3D answer.
            min_opacity: voxels more transparent than this are left out of 3D answers.
            relative_threshold: a voxel also needs its relevancy logit above
                min + relative_threshold * (max - min) over the non-empty voxels (0 disables it).

        Raises:
            UnsupportedError: no text encoder applies (give the Context a text_encoder, or use
            :meth:`query_embedding`).
        """
        t = _text_bytes(text)
        opts, c_cam = _query_options(camera, voxel_threshold, min_opacity, relative_threshold)
        handle = _ffi.query_result_p()
        with _use(self) as h:
            _call_create(lib.langsvr_query_result_release, lib.langsvr_query_text, handle, h, t, byref(opts))
        del c_cam
        return QueryResult(handle, self, camera)

    def extract_mesh(
        self,
        cameras: Optional[Sequence[Camera]] = None,
        band: float = 0.0,
        min_alpha: float = 0.5,
        all_voxels: bool = False,
        query: Optional["QueryResult"] = None,
    ) -> "Mesh":
        """The scene's surface as a triangle mesh: the median depth of every camera fused into a
        truncated signed distance at the grid points, then marching cubes in each voxel.

        Args:
            cameras: views to fuse; None uses the cameras stored in the scene.
            band: truncation distance in world units (0: 3 x the largest voxel at each grid point).
            min_alpha: pixels less opaque than this are not fused.
            all_voxels: also mesh the background shells of unbounded scenes.
            query: a result of this scene; then every vertex carries its relevancy and instance
                label, and :meth:`Mesh.save` writes one part per instance plus "rest".
        """
        opts = _ffi.langsvr_mesh_options()
        _call(lib.langsvr_mesh_options_init, byref(opts), sizeof(opts))
        c_cams = None
        if cameras is not None:
            cams = list(cameras)
            if not cams:
                raise _invalid("extract_mesh: cameras is empty (pass None for the scene's stored cameras)")
            if not all(isinstance(c, Camera) for c in cams):
                raise TypeError("cameras must be langsvr.Camera objects")
            c_cams = (_ffi.langsvr_camera * len(cams))(*[c._to_c() for c in cams])
            opts.cameras = ctypes.cast(c_cams, ctypes.POINTER(_ffi.langsvr_camera))
            opts.num_cameras = len(cams)
        opts.band = float(band)
        opts.min_alpha = float(min_alpha)
        opts.all_voxels = 1 if all_voxels else 0
        handle = _ffi.mesh_p()
        with _use(self) as h:
            if query is not None:
                if not isinstance(query, QueryResult):
                    raise TypeError("query must be a langsvr.QueryResult")
                with _use(query) as q:
                    opts.query = q
                    _call_create(lib.langsvr_mesh_release, lib.langsvr_mesh_extract, handle, h, byref(opts))
            else:
                _call_create(lib.langsvr_mesh_release, lib.langsvr_mesh_extract, handle, h, byref(opts))
        del c_cams
        return Mesh(handle)

    def query_embedding(
        self,
        vector: Union[Sequence[float], np.ndarray],
        camera: Optional[Camera] = None,
        voxel_threshold: float = 0.5,
        min_opacity: float = 0.1,
        relative_threshold: float = 0.5,
    ) -> "QueryResult":
        """Relevancy of a caller-supplied embedding (``info.embedding_dim`` floats, normalized by
        the library). The canonical negatives come from the scene (stored at training time) or
        its text encoder. Otherwise as
        :meth:`query_text`; InvalidArgumentError for a vector of the wrong width."""
        v = np.ascontiguousarray(np.asarray(vector, dtype=np.float32).reshape(-1))
        opts, c_cam = _query_options(camera, voxel_threshold, min_opacity, relative_threshold)
        handle = _ffi.query_result_p()
        with _use(self) as h:
            _call_create(
                lib.langsvr_query_result_release,
                lib.langsvr_query_embedding,
                handle,
                h,
                v.ctypes.data_as(ctypes.POINTER(c_float)),
                v.shape[0],
                byref(opts),
            )
        del c_cam
        return QueryResult(handle, self, camera)

    def __repr__(self) -> str:
        if self.closed:
            return "<langsvr.Scene (closed)>"
        i = self.info
        return f"<langsvr.Scene {i.num_voxels} voxels, feature_dim {i.feature_dim}, {i.num_cameras} cameras>"


# ---- query results ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Instance:
    """One connected group of masked voxels of a query's 3D answer."""

    box_min: Vec3
    box_max: Vec3
    center: Vec3  #: centroid
    voxel_count: int
    peak_relevancy: float


class Mesh(_Handle):
    """A surface mesh from :meth:`Scene.extract_mesh`. Array properties return NumPy copies."""

    _retain_fn = lib.langsvr_mesh_retain
    _release_fn = lib.langsvr_mesh_release
    _kind = "mesh"

    def _array(self, fn: Any, dtype: Any, per_item: int) -> Optional[np.ndarray]:
        n = c_uint64()
        with _use(self) as h:
            ptr = fn(h, byref(n))
            if not ptr:
                return None
            shape = (n.value, per_item) if per_item > 1 else (n.value,)
            return np.ctypeslib.as_array(ptr, shape=shape).astype(dtype, copy=True)

    @property
    def positions(self) -> np.ndarray:
        """(V, 3) float32 world-space vertex positions."""
        out = self._array(lib.langsvr_mesh_positions, np.float32, 3)
        return out if out is not None else np.zeros((0, 3), dtype=np.float32)

    @property
    def normals(self) -> np.ndarray:
        """(V, 3) float32 unit vertex normals, towards the free space the cameras look from."""
        out = self._array(lib.langsvr_mesh_normals, np.float32, 3)
        return out if out is not None else np.zeros((0, 3), dtype=np.float32)

    @property
    def colors(self) -> np.ndarray:
        """(V, 3) uint8 vertex colours (the base colour of each vertex's voxel)."""
        out = self._array(lib.langsvr_mesh_colors, np.uint8, 3)
        return out if out is not None else np.zeros((0, 3), dtype=np.uint8)

    @property
    def triangles(self) -> np.ndarray:
        """(T, 3) uint32 vertex indices, counter-clockwise seen from the normals' side."""
        out = self._array(lib.langsvr_mesh_triangles, np.uint32, 3)
        return out if out is not None else np.zeros((0, 3), dtype=np.uint32)

    @property
    def relevancy(self) -> Optional[np.ndarray]:
        """(V,) float32 query relevancy per vertex, or None for a mesh made without a query."""
        return self._array(lib.langsvr_mesh_relevancy, np.float32, 1)

    @property
    def labels(self) -> Optional[np.ndarray]:
        """(V,) int32 query instance per vertex (-1: none), or None without a query."""
        return self._array(lib.langsvr_mesh_labels, np.int32, 1)

    def save(self, path: PathLike) -> None:
        """Writes the mesh atomically: .ply, .gltf or .glb by the extension (with a query, one
        glTF node per instance, "instance_0" the best match, plus "rest")."""
        p = _path_bytes(path)
        with _use(self) as h:
            _call(lib.langsvr_mesh_save, h, p)

    def __repr__(self) -> str:
        if self.closed:
            return "<langsvr.Mesh (closed)>"
        v, t = c_uint64(), c_uint64()
        with _use(self) as h:
            lib.langsvr_mesh_positions(h, byref(v))
            lib.langsvr_mesh_triangles(h, byref(t))
        return f"<langsvr.Mesh {v.value} vertices, {t.value} triangles>"


class QueryResult(_Handle):
    """The answer to a query. Array properties return new NumPy copies on each access.

    The result keeps its scene alive, so it stays usable after the scene is closed.
    """

    _retain_fn = lib.langsvr_query_result_retain
    _release_fn = lib.langsvr_query_result_release
    _kind = "query result"

    def __init__(self, handle: Any, scene: Scene, camera: Optional[Camera] = None) -> None:
        """Internal: wraps an owned ``langsvr_query_result*``; use :meth:`Scene.query_text`."""
        super().__init__(handle)
        self._scene = scene  # keeps the Python context (and its callbacks) alive
        self.camera = camera  #: the camera of the 2D answer, or None

    @property
    def relevancy_map(self) -> Optional[np.ndarray]:
        """(H, W) float32 relevancy in (0, 1) for the query's camera, or None without one."""
        w, h_ = c_int32(), c_int32()
        with _use(self) as h:
            ptr = lib.langsvr_query_result_relevancy_map(h, byref(w), byref(h_))
            if not ptr:
                return None
            return np.ctypeslib.as_array(ptr, shape=(h_.value, w.value)).copy()

    @property
    def mask(self) -> Optional[np.ndarray]:
        """(H, W) bool mask of the query's object (LangSplat protocol), or None without a camera."""
        w, h_ = c_int32(), c_int32()
        with _use(self) as h:
            ptr = lib.langsvr_query_result_mask(h, byref(w), byref(h_))
            if not ptr:
                return None
            return np.ctypeslib.as_array(ptr, shape=(h_.value, w.value)) != 0

    @property
    def best_pixel(self) -> Optional[Tuple[int, int]]:
        """(x, y) of the best match in the 2D map, or None without a camera."""
        x, y = c_int32(), c_int32()
        with _use(self) as h:
            status = _call(lib.langsvr_query_result_best_pixel, h, byref(x), byref(y), allow=(_ffi.LANGSVR_ERROR_NOT_FOUND,))
        return None if status != _ffi.LANGSVR_OK else (x.value, y.value)

    @property
    def voxel_relevancy(self) -> np.ndarray:
        """(num_voxels,) float32 per-voxel relevancy."""
        n = c_uint64()
        with _use(self) as h:
            ptr = lib.langsvr_query_result_voxel_relevancy(h, byref(n))
            if not ptr or n.value == 0:
                return np.zeros(0, dtype=np.float32)
            return np.ctypeslib.as_array(ptr, shape=(n.value,)).copy()

    @property
    def voxel_mask(self) -> np.ndarray:
        """(num_voxels,) bool 3D mask: relevancy above the threshold and not empty."""
        n = c_uint64()
        with _use(self) as h:
            ptr = lib.langsvr_query_result_voxel_mask(h, byref(n))
            if not ptr or n.value == 0:
                return np.zeros(0, dtype=bool)
            return np.ctypeslib.as_array(ptr, shape=(n.value,)) != 0

    @property
    def num_instances(self) -> int:
        """Number of connected groups of masked voxels."""
        with _use(self) as h:
            return int(lib.langsvr_query_result_num_instances(h))

    @property
    def instances(self) -> List[Instance]:
        """The connected groups of masked voxels, most voxels first (ties: highest peak relevancy first)."""
        out = []
        with _use(self) as h:
            for i in range(int(lib.langsvr_query_result_num_instances(h))):
                bmin, bmax, ctr = (c_double * 3)(), (c_double * 3)(), (c_double * 3)()
                count, peak = c_uint64(), c_float()
                _call(lib.langsvr_query_result_instance, h, i, bmin, bmax, ctr, byref(count), byref(peak))
                out.append(Instance(tuple(bmin[:]), tuple(bmax[:]), tuple(ctr[:]), int(count.value), float(peak.value)))  # type: ignore[arg-type]
        return out

    @property
    def best_box(self) -> Optional[Tuple[Vec3, Vec3, Vec3]]:
        """(box_min, box_max, center) of the best match's voxel group, or None if no voxel passed the threshold."""
        bmin, bmax, ctr = (c_double * 3)(), (c_double * 3)(), (c_double * 3)()
        with _use(self) as h:
            status = _call(lib.langsvr_query_result_best_box, h, bmin, bmax, ctr, allow=(_ffi.LANGSVR_ERROR_NOT_FOUND,))
        if status != _ffi.LANGSVR_OK:
            return None
        return tuple(bmin[:]), tuple(bmax[:]), tuple(ctr[:])  # type: ignore[return-value]

    def save_ply(self, path: PathLike) -> None:
        """Writes the masked voxels' centres (colour, relevancy) as a binary PLY point cloud, atomically."""
        p = _path_bytes(path)
        with _use(self) as h:
            _call(lib.langsvr_query_result_save_ply, h, p)

    def save_voxels(self, path: PathLike) -> None:
        """Writes the masked voxels as boxes, atomically: .ply, .gltf or .glb by the extension
        (in glTF one node per instance, "instance_0" the best match)."""
        p = _path_bytes(path)
        with _use(self) as h:
            _call(lib.langsvr_query_result_save_voxels, h, p)

    def __repr__(self) -> str:
        if self.closed:
            return "<langsvr.QueryResult (closed)>"
        return f"<langsvr.QueryResult {self.num_instances} instances, map {'yes' if self.camera else 'no'}>"


# ---- training --------------------------------------------------------------------------------

ProgressFunction = Callable[[Dict[str, Any]], Optional[bool]]


def _progress_dict(p: _ffi.langsvr_progress) -> Dict[str, Any]:
    return {
        "stage": _ffi.decode(p.stage),
        "iteration": int(p.iteration),
        "total": int(p.total),
        "loss": float(p.loss),
        "psnr": float(p.psnr),
        "voxels": int(p.voxels),
        "elapsed_seconds": float(p.elapsed_seconds),
        "eta_seconds": float(p.eta_seconds),
        "event": _ffi.decode(p.event),
    }


@contextlib.contextmanager
def _deferred_sigint() -> Iterator[threading.Event]:
    """While training in the main thread, Ctrl-C only sets the returned flag; the progress
    trampoline then cancels, and KeyboardInterrupt is raised once the C call has returned.

    (With Python's default handler the interrupt would be raised at the trampoline's first
    instruction, outside its try block, where ctypes would swallow it.)"""
    flag = threading.Event()
    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield flag
        return
    previous = signal.signal(signal.SIGINT, lambda _signum, _frame: flag.set())
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, previous)
        if flag.is_set():  # replaces the CancelledError that the cancel caused
            raise KeyboardInterrupt


def _make_progress_trampoline(progress: Optional[ProgressFunction], interrupted: threading.Event) -> Any:
    def trampoline(_payload: Any, p: Any) -> int:
        try:
            if interrupted.is_set():  # Ctrl-C (see _deferred_sigint)
                return 1
            if progress is None or not p:  # installed anyway so that Ctrl-C cancels training
                return 0
            result = progress(_progress_dict(p.contents))
            if interrupted.is_set():
                return 1
            return 1 if (result is not None and not result) else 0
        except BaseException as e:  # must not unwind into C
            _stash(e, "progress")
            return 1

    return _ffi.langsvr_progress_fn(trampoline)


def _override_list(overrides: Union[None, Mapping[str, Any], Iterable[str]]) -> List[bytes]:
    if overrides is None:
        return []
    items: List[str] = []
    if isinstance(overrides, Mapping):
        for name, value in overrides.items():
            if isinstance(value, bool):
                value = "true" if value else "false"
            items.append(f"{name}={value}")
    elif isinstance(overrides, str):
        items.append(overrides)
    else:
        items.extend(str(o) for o in overrides)
    return [_text_bytes(s, "override") for s in items]


def train(
    context: Context,
    dataset: PathLike,
    iterations: int = 20000,
    seed: int = 1,
    feature_dim: int = -1,
    max_width: int = 0,
    downscale: int = 1,
    synth_views: int = 24,
    synth_width: int = 128,
    synth_height: int = 128,
    checkpoint_path: Optional[PathLike] = None,
    checkpoint_every: int = 0,
    resume: bool = False,
    overrides: Union[None, Mapping[str, Any], Iterable[str]] = None,
    progress: Optional[ProgressFunction] = None,
    progress_every: int = 100,
) -> Scene:
    """Trains a scene; blocks until done (other Python threads keep running).

    Args:
        context: the context.
        dataset: ``"synth"`` / ``"synth:SEED"`` (the built-in procedural scene), a NeRF
            ``transforms*.json`` file or folder, or a COLMAP model folder.
        iterations: training iterations.
        seed: random seed.
        feature_dim: language latent per level; -1: 32 if the data has language features.
        max_width: downscale images to at most this width; 0: as stored.
        downscale: integer image downscale.
        synth_views, synth_width, synth_height: size of the procedural scene.
        checkpoint_path: a resumable checkpoint file, or None.
        checkpoint_every: iterations between checkpoints (0: only at the end).
        resume: resume from checkpoint_path if it exists.
        overrides: training options of the dataset's preset, as ``{"name": value}`` or a list
            of ``"name=value"`` (names in docs/training.md).
        progress: ``callable(dict)`` with keys stage, iteration, total, loss, psnr, voxels,
            elapsed_seconds, eta_seconds, event. Returning False cancels (the call raises
            :class:`CancelledError`); an exception it raises cancels and is re-raised here.
            Ctrl-C (KeyboardInterrupt) cancels too.
        progress_every: iterations between progress calls.

    Returns:
        The trained :class:`Scene`.
    """
    if not isinstance(context, Context):
        raise TypeError("context must be a langsvr.Context")
    if progress is not None and not callable(progress):
        raise TypeError("progress must be callable (progress dict) -> bool or None")
    opts = _ffi.langsvr_train_options()
    _call(lib.langsvr_train_options_init, byref(opts), sizeof(opts))
    opts.iterations = int(iterations)
    opts.seed = int(seed) & 0xFFFFFFFFFFFFFFFF
    opts.feature_dim = int(feature_dim)
    opts.max_width = int(max_width)
    opts.downscale = int(downscale)
    opts.synth_views = int(synth_views)
    opts.synth_width = int(synth_width)
    opts.synth_height = int(synth_height)
    ckpt = _path_bytes(checkpoint_path) if checkpoint_path is not None else None
    opts.checkpoint_path = ckpt
    opts.checkpoint_every = int(checkpoint_every)
    opts.resume = 1 if resume else 0
    items = _override_list(overrides)
    override_array = (c_char_p * max(1, len(items)))(*items)
    if items:
        opts.overrides = ctypes.cast(override_array, ctypes.POINTER(c_char_p))
        opts.num_overrides = len(items)
    opts.progress_every = int(progress_every)
    data = _path_bytes(dataset)
    handle = _ffi.scene_p()
    with _deferred_sigint() as interrupted:
        callback = _make_progress_trampoline(progress, interrupted)
        opts.progress_fn = callback
        with _use(context) as ctx:
            _call_create(lib.langsvr_scene_release, lib.langsvr_train, handle, ctx, data, byref(opts))
        scene = Scene(handle, context)  # owned before a deferred KeyboardInterrupt is raised
    del callback, override_array, ckpt
    return scene
