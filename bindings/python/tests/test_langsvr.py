# SPDX-License-Identifier: Apache-2.0
"""Tests of the langsvr Python binding (over the C ABI).

Run: /usr/bin/python3 -m unittest discover -s bindings/python/tests -v

The library is found through LANGSVR_LIBRARY; when unset, <repo>/build/liblangsvr.so is used if it
exists. Without a library every test is skipped with a message saying so.
"""

from __future__ import annotations

import _thread
import gc
import os
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
import unittest
import zlib
from pathlib import Path
from typing import Any, Callable, List, Optional

HERE = Path(__file__).resolve().parent
PACKAGE_ROOT = HERE.parent  # bindings/python
REPO = PACKAGE_ROOT.parent.parent
DEFAULT_LIBRARY = REPO / "build" / "liblangsvr.so"

if not os.environ.get("LANGSVR_LIBRARY") and DEFAULT_LIBRARY.exists():
    os.environ["LANGSVR_LIBRARY"] = str(DEFAULT_LIBRARY)
sys.path.insert(0, str(PACKAGE_ROOT))

try:
    import numpy as np
except ImportError:  # pragma: no cover
    np = None  # type: ignore[assignment]

langsvr: Any = None
SKIP_REASON = ""
if np is None:
    SKIP_REASON = f"NumPy is not installed for {sys.executable} (use /usr/bin/python3 with python3-numpy)"
else:
    try:
        import langsvr  # noqa: F811
        from langsvr import _ffi
    except ImportError as e:
        SKIP_REASON = (
            f"the langsvr library is not available ({e}); build it with "
            f"`cmake --build {REPO / 'build'} --target langsvr` or set LANGSVR_LIBRARY"
        )

TINY = dict(iterations=60, synth_views=8, synth_width=32, synth_height=32)

_shared: dict = {}


def shared_scene() -> Any:
    """The procedural scene trained tiny, once per run (with its context)."""
    if "scene" not in _shared:
        ctx = langsvr.Context()
        _shared["ctx"] = ctx
        _shared["scene"] = langsvr.train(ctx, "synth", **TINY)
    return _shared["scene"]


def surface_scene() -> Any:
    """The tiny procedural scene trained long enough (200 iterations) for opaque surfaces."""
    if "surface" not in _shared:
        shared_scene()
        _shared["surface"] = langsvr.train(_shared["ctx"], "synth", **dict(TINY, iterations=200))
    return _shared["surface"]


def rich_scene() -> Any:
    """A tiny procedural scene that keeps its voxels (no pruning), for tests that need many."""
    if "rich" not in _shared:
        shared_scene()
        _shared["rich"] = langsvr.train(_shared["ctx"], "synth", overrides={"prune_until": 0.0}, **TINY)
    return _shared["rich"]


def rewrite_text_encoder_kind(src: Path, dst: Path, old: bytes, new: bytes) -> None:
    """Copies a .lsvr file replacing the meta section's text_encoder kind (docs/lsvr-format.md):
    the meta JSON is rewritten in place (it only shrinks here), then its table entry, the table
    CRC and the header CRC are updated."""
    data = bytearray(src.read_bytes())
    hdr = struct.Struct("<8sHHIQQIII20s")
    ent = struct.Struct("<16sIIQQQQ")
    magic, vmaj, vmin, hsize, fsize, toff, count, tcrc, hcrc, res = hdr.unpack_from(data, 0)
    assert magic == b"LSVR\r\n\x1a\n" and hsize == 64
    for i in range(count):
        pos = toff + ent.size * i
        tag, dtype, crc, off, size, cnt, eres = ent.unpack_from(data, pos)
        if tag.rstrip(b"\0") != b"meta":
            continue
        meta = bytes(data[off : off + size])
        needle = b'"text_encoder":{"dim":512,"kind":"' + old + b'"'
        assert needle in meta, meta
        meta = meta.replace(needle, b'"text_encoder":{"dim":512,"kind":"' + new + b'"')
        assert len(meta) <= size
        data[off : off + size] = meta + bytes(size - len(meta))
        ent.pack_into(data, pos, tag, dtype, zlib.crc32(meta), off, len(meta), len(meta), eres)
        break
    else:
        raise AssertionError("no meta section")
    tcrc = zlib.crc32(bytes(data[toff : toff + ent.size * count]))
    hdr.pack_into(data, 0, magic, vmaj, vmin, hsize, fsize, toff, count, tcrc, 0, res)
    hcrc = zlib.crc32(bytes(data[0:64]))
    hdr.pack_into(data, 0, magic, vmaj, vmin, hsize, fsize, toff, count, tcrc, hcrc, res)
    dst.write_bytes(bytes(data))


class Base(unittest.TestCase):
    @classmethod
    def setUpClass(cls) -> None:
        if langsvr is None:
            raise unittest.SkipTest(SKIP_REASON)

    def setUp(self) -> None:
        self.tmp = Path(tempfile.mkdtemp(prefix="langsvr-py-"))

    def tearDown(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)


class MyError(Exception):
    pass


# ---- library, version, statuses ------------------------------------------------------------


class TestLibrary(Base):
    def test_version(self) -> None:
        self.assertEqual(langsvr.version_info()[:2], _ffi.BINDING_VERSION)
        self.assertEqual(langsvr.version(), "%d.%d.%d" % langsvr.version_info())
        _ffi.check_version(int(_ffi.lib.langsvr_version()))
        _ffi.check_version(199)  # 0.1.99: any patch level is accepted
        for bad in (200, 10100, 0):
            with self.assertRaisesRegex(ImportError, "written for the C ABI 0.1"):
                _ffi.check_version(bad)

    def test_status_strings(self) -> None:
        expected = {
            0: "LANGSVR_OK",
            -1: "LANGSVR_ERROR",
            -2: "LANGSVR_ERROR_INVALID_ARGUMENT",
            -3: "LANGSVR_ERROR_OUT_OF_MEMORY",
            -4: "LANGSVR_ERROR_NOT_FOUND",
            -5: "LANGSVR_ERROR_UNSUPPORTED",
            -6: "LANGSVR_ERROR_VERSION",
            -7: "LANGSVR_ERROR_IO",
            -8: "LANGSVR_ERROR_FORMAT",
            -9: "LANGSVR_ERROR_CANCELLED",
            -10: "LANGSVR_ERROR_INTERNAL",
            -11: "LANGSVR_UNKNOWN_STATUS",
            5: "LANGSVR_UNKNOWN_STATUS",
        }
        for code, name in expected.items():
            self.assertEqual(langsvr.status_string(code), name)
        # Each code maps to its exception class, and the class to the status name.
        for code, cls in langsvr._ERROR_CLASSES.items():
            err = langsvr._error(code, "msg")
            self.assertIsInstance(err, cls)
            self.assertIsInstance(err, langsvr.LangsvrError)
            self.assertEqual(err.status_name, expected[code])
            self.assertIn("msg", str(err))
            self.assertIn(expected[code], str(err))
        self.assertIsInstance(langsvr._error(-42, "x"), langsvr.LangsvrError)

    def test_library_not_found_message(self) -> None:
        env = dict(os.environ, LANGSVR_LIBRARY=str(self.tmp / "no-such-liblangsvr.so"))
        r = subprocess.run(
            [sys.executable, "-c", "import langsvr"],
            env=env,
            cwd=str(PACKAGE_ROOT),
            capture_output=True,
            text=True,
            timeout=60,
        )
        self.assertNotEqual(r.returncode, 0)
        self.assertIn("ImportError", r.stderr)
        self.assertIn("LANGSVR_LIBRARY", r.stderr)
        self.assertIn("no-such-liblangsvr.so", r.stderr)

    @unittest.skipIf(shutil.which("cc") is None, "no C compiler to check the struct layouts with")
    def test_struct_layouts_match_header(self) -> None:
        """Compiles a C program printing sizeof/offsetof of every mirrored struct and compares."""
        structs = [
            _ffi.langsvr_context_options,
            _ffi.langsvr_camera,
            _ffi.langsvr_scene_info,
            _ffi.langsvr_render_buffers,
            _ffi.langsvr_query_options,
            _ffi.langsvr_progress,
            _ffi.langsvr_train_options,
        ]
        lines = ["#include <stdio.h>", "#include <stddef.h>", '#include "langsvr/langsvr.h"', "int main(void) {"]
        expected = []
        for s in structs:
            name = s.__name__
            lines.append(f'printf("{name} %zu\\n", sizeof({name}));')
            expected.append(f"{name} {__import__('ctypes').sizeof(s)}")
            for fname, _t in s._fields_:
                lines.append(f'printf("{name}.{fname} %zu\\n", offsetof({name}, {fname}));')
                expected.append(f"{name}.{fname} {getattr(s, fname).offset}")
        lines += ["return 0;", "}"]
        src = self.tmp / "layout.c"
        exe = self.tmp / "layout"
        src.write_text("\n".join(lines))
        includes = [REPO / "include", REPO / "build" / "include"]
        cmd = ["cc", "-std=c99", *[f"-I{p}" for p in includes], str(src), "-o", str(exe)]
        build = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        if build.returncode != 0:
            self.skipTest(f"cannot compile against the header: {build.stderr[:500]}")
        out = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60, check=True).stdout
        self.assertEqual(out.split("\n")[:-1], expected)


# ---- errors ----------------------------------------------------------------------------------


class TestErrors(Base):
    def test_missing_file_is_io_error_with_path(self) -> None:
        ctx = langsvr.Context()
        path = self.tmp / "does-not-exist.lsvr"
        with self.assertRaises(langsvr.LangsvrIOError) as cm:
            langsvr.Scene.load(ctx, path)
        self.assertIn(str(path), str(cm.exception))
        self.assertEqual(cm.exception.status, -7)
        self.assertEqual(cm.exception.status_name, "LANGSVR_ERROR_IO")
        self.assertIsInstance(cm.exception, OSError)

    def test_garbage_file_is_format_error(self) -> None:
        ctx = langsvr.Context()
        path = self.tmp / "garbage.lsvr"
        path.write_bytes(b"this is not a scene file, just some garbage\n" * 20)
        with self.assertRaises(langsvr.FormatError) as cm:
            langsvr.Scene.load(ctx, path)
        self.assertIn("garbage.lsvr", cm.exception.message)

    def test_truncated_file_is_format_error(self) -> None:
        path = self.tmp / "t.lsvr"
        shared_scene().save(path)
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
        with self.assertRaises(langsvr.FormatError):
            langsvr.Scene.load(langsvr.Context(), path)

    def test_invalid_arguments(self) -> None:
        ctx = langsvr.Context()
        with self.assertRaises(langsvr.InvalidArgumentError) as cm:
            langsvr.train(ctx, "synth", iterations=-5)
        self.assertIn("iterations", cm.exception.message)
        self.assertIsInstance(cm.exception, ValueError)
        with self.assertRaises(langsvr.InvalidArgumentError):
            langsvr.train(ctx, "synth", iterations=10, synth_width=2)
        with self.assertRaises(langsvr.InvalidArgumentError):
            langsvr.Context(backend="tpu")
        with self.assertRaises(langsvr.InvalidArgumentError):
            langsvr.Context(backend=7)
        with self.assertRaises(langsvr.InvalidArgumentError):
            langsvr.Context(num_threads=-1)
        with self.assertRaises(langsvr.InvalidArgumentError):
            langsvr.Camera.look_at((0, 0, -3), (0, 0, 0), (0, -1, 0), 32, 32, fov_x_degrees=200)

    def test_unknown_override(self) -> None:
        ctx = langsvr.Context()
        with self.assertRaises(langsvr.InvalidArgumentError) as cm:
            langsvr.train(ctx, "synth", overrides=["no_such_option=1"], **TINY)
        self.assertIn("no_such_option", cm.exception.message)

    def test_errors_clear_between_calls(self) -> None:
        ctx = langsvr.Context()
        with self.assertRaises(langsvr.LangsvrIOError):
            langsvr.Scene.load(ctx, self.tmp / "missing.lsvr")
        self.assertEqual(_ffi.decode(_ffi.lib.langsvr_last_error()) != "", True)
        self.assertEqual(shared_scene().info.num_cameras, 8)
        self.assertEqual(_ffi.decode(_ffi.lib.langsvr_last_error()), "")


# ---- context ---------------------------------------------------------------------------------


class TestContext(Base):
    def test_backend(self) -> None:
        with langsvr.Context(backend="cpu") as ctx:
            self.assertEqual(ctx.backend, "cpu")
            self.assertIn("CPU", ctx.backend_name)
        self.assertTrue(ctx.closed)
        with self.assertRaises(ValueError):
            ctx.backend_name
        auto = langsvr.Context()
        self.assertIn(auto.backend, ("cpu", "cuda"))
        try:
            cuda = langsvr.Context(backend="cuda")
        except langsvr.UnsupportedError as e:
            self.assertIn("CUDA", e.message)
        else:
            self.assertEqual(cuda.backend, "cuda")

    def test_log_callback(self) -> None:
        messages: List[tuple] = []
        ctx = langsvr.Context(log=lambda level, msg: messages.append((level, msg)))
        self.assertTrue(any(level == langsvr.LOG_INFO and "langsvr" in m for level, m in messages), messages)
        with self.assertRaises(langsvr.LangsvrIOError):
            langsvr.Scene.load(ctx, self.tmp / "nope.lsvr")
        self.assertTrue(any(level == langsvr.LOG_ERROR and "nope.lsvr" in m for level, m in messages), messages)

    def test_log_callback_exception_propagates(self) -> None:
        boom = MyError("log failed")

        def log(level: int, msg: str) -> None:
            if level == langsvr.LOG_ERROR:
                raise boom

        ctx = langsvr.Context(log=log)
        with self.assertRaises(MyError) as cm:
            langsvr.Scene.load(ctx, self.tmp / "nope.lsvr")
        self.assertIs(cm.exception, boom)
        # Nothing stays pending for the next call.
        self.assertEqual(shared_scene().info.num_cameras, 8)


# ---- training, files, rendering ------------------------------------------------------------


class TestTrainSaveLoad(Base):
    def test_round_trip(self) -> None:
        scene = shared_scene()
        info = scene.info
        self.assertGreater(info.num_voxels, 0)
        self.assertGreater(info.num_grid_points, 0)
        self.assertTrue(info.has_language)
        self.assertEqual(info.embedding_dim, 512)
        self.assertGreater(info.feature_dim, 0)
        self.assertEqual(info.num_cameras, 8)
        self.assertTrue(all(a < b for a, b in zip(info.bounds_min, info.bounds_max)))
        path = self.tmp / "scene.lsvr"
        scene.save(path)
        self.assertTrue(path.exists())
        with langsvr.Scene.load(scene.context, str(path)) as loaded:
            self.assertEqual(loaded.info, info)
            self.assertEqual(loaded.cameras(), scene.cameras())
            cam = scene.camera(0)
            channels = ("rgb", "depth", "normal", "feature", "confidence", "alpha")
            a = scene.render(cam, channels)
            b = loaded.render(cam, channels)
            for name in channels:
                np.testing.assert_array_equal(a[name], b[name], err_msg=name)
            # Saving the loaded scene again gives the same bytes.
            path2 = self.tmp / "again.lsvr"
            loaded.save(path2)
            self.assertEqual(path.read_bytes(), path2.read_bytes())

    def test_progress_increasing(self) -> None:
        calls: List[dict] = []
        ctx = langsvr.Context()
        scene = langsvr.train(ctx, "synth", progress=calls.append, progress_every=20, **TINY)
        training = [p for p in calls if p["stage"] == "training"]
        self.assertTrue(training)
        its = [p["iteration"] for p in training]
        self.assertEqual(its, sorted(set(its)), "iterations must strictly increase")
        self.assertEqual(its[-1], 60)
        for want in (20, 40, 60):
            self.assertIn(want, its)
        p = training[-1]
        self.assertEqual(p["total"], 60)
        self.assertGreater(p["voxels"], 0)
        self.assertGreaterEqual(p["elapsed_seconds"], 0.0)
        self.assertIsInstance(p["event"], str)
        self.assertEqual(set(p), {"stage", "iteration", "total", "loss", "psnr", "voxels", "elapsed_seconds", "eta_seconds", "event"})
        self.assertEqual(scene.info.num_voxels, p["voxels"])

    def test_progress_cancel(self) -> None:
        calls: List[dict] = []

        def progress(p: dict) -> bool:
            calls.append(p)
            return not (p["stage"] == "training" and p["iteration"] >= 5)

        with self.assertRaises(langsvr.CancelledError):
            langsvr.train(langsvr.Context(), "synth", progress=progress, progress_every=5, **TINY)
        self.assertLess(calls[-1]["iteration"], 60)

    def test_progress_exception_propagates(self) -> None:
        boom = MyError("stop here")
        calls = []

        def progress(p: dict) -> None:
            calls.append(p)
            raise boom

        with self.assertRaises(MyError) as cm:
            langsvr.train(langsvr.Context(), "synth", progress=progress, **TINY)
        self.assertIs(cm.exception, boom)
        self.assertEqual(len(calls), 1, "training must stop at the first failing callback")
        self.assertEqual(shared_scene().info.num_cameras, 8)  # nothing left pending

    def test_ctrl_c_cancels_training(self) -> None:
        if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
            self.skipTest("needs the main thread with Python's default SIGINT handler")
        timer = threading.Timer(0.5, _thread.interrupt_main)
        start = time.monotonic()
        timer.start()
        try:
            with self.assertRaises(KeyboardInterrupt):
                langsvr.train(langsvr.Context(), "synth", iterations=100000, synth_views=8, synth_width=32, synth_height=32, progress_every=5)
        finally:
            timer.cancel()
        self.assertLess(time.monotonic() - start, 30)
        self.assertIs(signal.getsignal(signal.SIGINT), signal.default_int_handler)

    def test_checkpoint_resume(self) -> None:
        ckpt = self.tmp / "run.ckpt"
        ctx = langsvr.Context()
        kw = dict(checkpoint_path=ckpt, checkpoint_every=30, progress_every=10, **TINY)
        with self.assertRaises(langsvr.CancelledError):
            langsvr.train(ctx, "synth", progress=lambda p: p["iteration"] < 40, **kw)
        self.assertTrue(ckpt.exists())
        its: List[int] = []
        scene = langsvr.train(ctx, "synth", resume=True, progress=lambda p: its.append(p["iteration"]), **kw)
        self.assertTrue(its)
        self.assertGreater(its[0], 30, "resuming must start after the checkpoint at iteration 30")
        self.assertEqual(its[-1], 60)
        self.assertGreater(scene.info.num_voxels, 0)


class TestRender(Base):
    def test_channels(self) -> None:
        scene = shared_scene()
        info = scene.info
        cam = scene.camera(0)
        out = scene.render(cam, ("rgb", "depth", "normal", "feature", "confidence", "alpha", "median_depth"))
        h, w = cam.height, cam.width
        shapes = {
            "rgb": (h, w, 3),
            "depth": (h, w),
            "normal": (h, w, 3),
            "feature": (h, w, info.feature_dim),
            "confidence": (h, w),
            "alpha": (h, w),
            "median_depth": (h, w),
        }
        self.assertEqual(list(out), list(shapes))
        for name, shape in shapes.items():
            self.assertEqual(out[name].shape, shape, name)
            self.assertEqual(out[name].dtype, np.float32, name)
            self.assertTrue(np.isfinite(out[name]).all(), name)
        self.assertTrue(((out["rgb"] >= 0) & (out["rgb"] <= 1)).all())
        self.assertTrue(((out["alpha"] >= 0) & (out["alpha"] <= 1)).all())
        self.assertTrue(((out["confidence"] > 0) & (out["confidence"] < 1)).all())
        self.assertTrue((out["depth"] >= 0).all())
        # The median depth exists exactly where the opacity reaches 0.5.
        np.testing.assert_array_equal(out["median_depth"] > 0, out["alpha"] >= 0.5)
        # A single channel by name; the default is rgb.
        self.assertEqual(list(scene.render(cam, "depth")), ["depth"])
        np.testing.assert_array_equal(scene.render(cam)["rgb"], out["rgb"])
        # Supersampling: 0 is the scene's own factor (1 for this CPU-trained scene); 2 averages.
        np.testing.assert_array_equal(scene.render(cam, "depth", supersample=1.0)["depth"], out["depth"])
        self.assertEqual(scene.render(cam, "depth", supersample=2.0)["depth"].shape, (h, w))
        with self.assertRaises(langsvr.InvalidArgumentError):
            scene.render(cam, "depth", supersample=0.5)

    def test_look_at_camera(self) -> None:
        scene = shared_scene()
        info = scene.info
        center = [(a + b) / 2 for a, b in zip(info.bounds_min, info.bounds_max)]
        eye = [center[0], center[1] - 1.0, center[2] - 4.0]
        cam = langsvr.Camera.look_at(eye, center, (0, -1, 0), 24, 16, 60.0)
        self.assertEqual((cam.width, cam.height), (24, 16))
        self.assertEqual(cam.rotation.shape, (3, 3))
        np.testing.assert_allclose(cam.rotation.T @ cam.rotation, np.eye(3), atol=1e-9)
        np.testing.assert_allclose(cam.position, eye)
        forward = cam.rotation[:, 2]
        d = np.asarray(center) - np.asarray(eye)
        np.testing.assert_allclose(forward, d / np.linalg.norm(d), atol=1e-9)
        out = scene.render(cam, ("rgb", "alpha"))
        self.assertEqual(out["rgb"].shape, (16, 24, 3))

    def test_bad_render_arguments(self) -> None:
        scene = shared_scene()
        cam = scene.camera(0)
        with self.assertRaises(langsvr.InvalidArgumentError):
            scene.render(cam, ("rgb", "colour"))
        with self.assertRaises(langsvr.InvalidArgumentError):
            scene.render(cam, ())
        bad = langsvr.Camera(cam.width, cam.height, -1.0, cam.fy, cam.cx, cam.cy, cam.rotation, cam.position)
        with self.assertRaises(langsvr.InvalidArgumentError):
            scene.render(bad)
        with self.assertRaises(langsvr.NotFoundError):
            scene.camera(999)
        with self.assertRaises(langsvr.NotFoundError):
            scene.camera(-1)


# ---- queries ---------------------------------------------------------------------------------


class TestMesh(Base):
    def test_extract_and_save(self) -> None:
        scene = surface_scene()
        mesh = scene.extract_mesh()
        v, t = mesh.positions, mesh.triangles
        self.assertGreater(len(v), 0)
        self.assertGreater(len(t), 0)
        self.assertEqual(v.dtype, np.float32)
        self.assertEqual(t.dtype, np.uint32)
        self.assertTrue((t < len(v)).all())
        self.assertTrue(np.isfinite(v).all())
        self.assertEqual(mesh.normals.shape, v.shape)
        np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, atol=1e-5)
        self.assertEqual(mesh.colors.shape, v.shape)
        self.assertEqual(mesh.colors.dtype, np.uint8)
        self.assertIsNone(mesh.relevancy)
        self.assertIsNone(mesh.labels)
        # Fusing only the first stored camera sees less of the room than fusing all of them.
        one = scene.extract_mesh(cameras=[scene.camera(0)])
        self.assertLess(len(one.triangles), len(t))
        for name in ("m.glb", "m.gltf", "m.ply"):
            mesh.save(self.tmp / name)
            self.assertGreater((self.tmp / name).stat().st_size, 100)
        with self.assertRaises(langsvr.InvalidArgumentError):
            mesh.save(self.tmp / "m.obj")
        with self.assertRaises(langsvr.InvalidArgumentError):
            scene.extract_mesh(band=-1.0)
        with self.assertRaises(TypeError):
            scene.extract_mesh(cameras=[1, 2])
        with self.assertRaises(langsvr.InvalidArgumentError):
            scene.extract_mesh(cameras=[])
        self.assertIn("vertices", repr(mesh))

    def test_query_labels(self) -> None:
        scene = surface_scene()
        r = scene.query_text("red ball")
        mesh = scene.extract_mesh(query=r)
        rel, labels = mesh.relevancy, mesh.labels
        self.assertEqual(rel.shape, (len(mesh.positions),))
        self.assertTrue(((rel > 0) & (rel < 1)).all())
        self.assertTrue(((labels >= -1) & (labels < r.num_instances)).all())
        mesh.save(self.tmp / "q.glb")
        with self.assertRaises(langsvr.InvalidArgumentError):
            shared_scene().extract_mesh(query=r)  # a result of another scene


class TestQuery(Base):
    def check_result(self, r: Any, scene: Any, cam: Optional[Any]) -> None:
        n = scene.info.num_voxels
        self.assertEqual(r.voxel_relevancy.shape, (n,))
        self.assertEqual(r.voxel_relevancy.dtype, np.float32)
        self.assertEqual(r.voxel_mask.shape, (n,))
        self.assertEqual(r.voxel_mask.dtype, np.bool_)
        self.assertTrue(np.isfinite(r.voxel_relevancy).all())
        if cam is None:
            self.assertIsNone(r.relevancy_map)
            self.assertIsNone(r.mask)
            self.assertIsNone(r.best_pixel)
            return
        m = r.relevancy_map
        self.assertEqual(m.shape, (cam.height, cam.width))
        self.assertEqual(m.dtype, np.float32)
        self.assertTrue(((m > 0) & (m < 1)).all(), (m.min(), m.max()))
        self.assertEqual(r.mask.shape, (cam.height, cam.width))
        self.assertEqual(r.mask.dtype, np.bool_)
        x, y = r.best_pixel
        self.assertTrue(0 <= x < cam.width and 0 <= y < cam.height)
        instances = r.instances
        self.assertEqual(len(instances), r.num_instances)
        if instances:
            best = r.best_box
            self.assertIsNotNone(best)
            self.assertEqual(best, (instances[0].box_min, instances[0].box_max, instances[0].center))
            order = [(i.voxel_count, i.peak_relevancy) for i in instances]
            self.assertEqual(order, sorted(order, reverse=True))
            self.assertEqual(sum(i.voxel_count for i in instances), int(r.voxel_mask.sum()))
        else:
            self.assertIsNone(r.best_box)
            self.assertEqual(int(r.voxel_mask.sum()), 0)

    def test_query_text(self) -> None:
        scene = shared_scene()
        cam = scene.camera(0)
        r = scene.query_text("red ball", camera=cam)
        self.check_result(r, scene, cam)
        self.check_result(scene.query_text("red ball"), scene, None)
        ply = self.tmp / "answer.ply"
        r.save_ply(ply)
        self.assertTrue(ply.read_bytes().startswith(b"ply"))
        glb = self.tmp / "answer.glb"
        r.save_voxels(glb)
        self.assertEqual(glb.read_bytes()[:4], b"glTF")
        r.save_voxels(self.tmp / "answer.gltf")
        self.assertIn(b'"asset"', (self.tmp / "answer.gltf").read_bytes())
        with self.assertRaises(langsvr.InvalidArgumentError):
            r.save_voxels(self.tmp / "answer.obj")
        with self.assertRaises(langsvr.InvalidArgumentError):
            scene.query_text("red ball", voxel_threshold=2.0)

    def test_query_rich_scene(self) -> None:
        scene = rich_scene()
        cam = scene.camera(0)
        r = scene.query_text("red ball", camera=cam, min_opacity=0.0)
        self.check_result(r, scene, cam)
        self.assertGreater(scene.info.num_voxels, 100)
        rel = r.voxel_relevancy
        self.assertGreater(float(rel.max() - rel.min()), 0.0)
        # voxel_threshold 0 with min_opacity 0 masks every voxel of positive relevancy.
        everything = scene.query_text("red ball", voxel_threshold=0.0, min_opacity=0.0, relative_threshold=0.0)
        self.assertEqual(int(everything.voxel_mask.sum()), int((everything.voxel_relevancy > 0).sum()))
        self.check_result(everything, scene, None)

    def test_query_embedding(self) -> None:
        scene = shared_scene()
        dim = scene.info.embedding_dim
        rng = np.random.default_rng(1)
        v = rng.standard_normal(dim).astype(np.float32)
        cam = scene.camera(1)
        r = scene.query_embedding(v, camera=cam)
        self.check_result(r, scene, cam)
        # The library normalizes: a scaled vector gives the same answer.
        r2 = scene.query_embedding(v * 3.0, camera=cam)
        np.testing.assert_allclose(r2.voxel_relevancy, r.voxel_relevancy, rtol=1e-5, atol=1e-6)
        with self.assertRaises(langsvr.InvalidArgumentError) as cm:
            scene.query_embedding(v[: dim - 1])
        self.assertIn(str(dim), cm.exception.message)
        with self.assertRaises(langsvr.InvalidArgumentError):
            scene.query_embedding(np.zeros(dim, dtype=np.float32))

    def test_result_outlives_scene_and_context(self) -> None:
        path = self.tmp / "s.lsvr"
        shared_scene().save(path)
        ctx = langsvr.Context()
        scene = langsvr.Scene.load(ctx, path)
        n = scene.info.num_voxels
        cam = scene.camera(0)
        r = scene.query_text("red ball", camera=cam)
        expected = r.voxel_relevancy
        scene.close()
        ctx.close()
        self.assertTrue(scene.closed)
        with self.assertRaises(ValueError):
            scene.info
        del scene, ctx
        gc.collect()
        np.testing.assert_array_equal(r.voxel_relevancy, expected)
        self.assertEqual(r.voxel_mask.shape, (n,))
        self.assertEqual(r.relevancy_map.shape, (cam.height, cam.width))
        r.save_ply(self.tmp / "after.ply")
        self.assertTrue((self.tmp / "after.ply").exists())
        r.close()
        r.close()  # idempotent
        with self.assertRaises(ValueError):
            r.voxel_relevancy

    def test_threads_match_serial(self) -> None:
        scene = rich_scene()
        cam = scene.camera(2)
        texts = ["red ball", "blue box", "green plant", "floor", "object", "yellow cone", "wall", "sky"]
        serial = {t: scene.query_text(t, camera=cam).voxel_relevancy for t in texts}
        serial_maps = {t: scene.query_text(t, camera=cam).relevancy_map for t in texts}
        errors: List[BaseException] = []
        results: dict = {}
        barrier = threading.Barrier(8)

        def worker(i: int) -> None:
            try:
                barrier.wait()
                for k in range(3):
                    t = texts[(i + k) % len(texts)]
                    r = scene.query_text(t, camera=cam)
                    results[(i, k)] = (t, r.voxel_relevancy, r.relevancy_map)
            except BaseException as e:  # pragma: no cover - reported below
                errors.append(e)

        threads = [threading.Thread(target=worker, args=(i,)) for i in range(8)]
        for th in threads:
            th.start()
        for th in threads:
            th.join(120)
        self.assertFalse(errors, errors)
        self.assertEqual(len(results), 24)
        for t, rel, m in results.values():
            np.testing.assert_array_equal(rel, serial[t], err_msg=t)
            np.testing.assert_array_equal(m, serial_maps[t], err_msg=t)


# The same answers through a plain C program: the binding adds nothing to the C API's numbers.
C_REFERENCE = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "langsvr/langsvr.h"
#define TRY(call) do { if ((call) != LANGSVR_OK) { fprintf(stderr, "%s: %s\n", #call, langsvr_last_error()); return 1; } } while (0)
static int dump(const char* dir, const char* name, const void* data, size_t bytes) {
    char path[4096];
    FILE* f;
    snprintf(path, sizeof path, "%s/%s", dir, name);
    f = fopen(path, "wb");
    if (!f || fwrite(data, 1, bytes, f) != bytes) return 0;
    return fclose(f) == 0;
}
static int answer(const char* dir, const char* tag, langsvr_query_result* r) {
    int32_t w = 0, h = 0;
    uint64_t n = 0;
    double box[9];
    char name[64];
    const float* map = langsvr_query_result_relevancy_map(r, &w, &h);
    const float* vrel = langsvr_query_result_voxel_relevancy(r, &n);
    memset(box, 0, sizeof box);
    langsvr_query_result_best_box(r, box, box + 3, box + 6);
    snprintf(name, sizeof name, "%s_map.f32", tag);
    if (!dump(dir, name, map, (size_t)w * (size_t)h * sizeof(float))) return 0;
    snprintf(name, sizeof name, "%s_voxels.f32", tag);
    if (!dump(dir, name, vrel, (size_t)n * sizeof(float))) return 0;
    snprintf(name, sizeof name, "%s_box.f64", tag);
    return dump(dir, name, box, sizeof box);
}
int main(int argc, char** argv) {
    langsvr_context* ctx = NULL;
    langsvr_scene* scene = NULL;
    langsvr_query_result* r = NULL;
    langsvr_camera cam;
    langsvr_render_buffers b;
    langsvr_query_options o;
    float* rgb;
    float* depth;
    float emb[4096];
    FILE* f;
    size_t dim;
    if (argc != 4) return 2;
    f = fopen(argv[3], "rb");
    if (!f) return 2;
    dim = fread(emb, sizeof(float), 4096, f);
    fclose(f);
    TRY(langsvr_context_create(&ctx, NULL));
    TRY(langsvr_scene_load(&scene, ctx, argv[1]));
    TRY(langsvr_scene_get_camera(scene, 0, &cam));
    rgb = malloc((size_t)cam.width * cam.height * 3 * sizeof(float));
    depth = malloc((size_t)cam.width * cam.height * sizeof(float));
    memset(&b, 0, sizeof b);
    b.struct_size = sizeof b;
    b.channels = LANGSVR_CHANNEL_RGB | LANGSVR_CHANNEL_DEPTH;
    b.rgb = rgb;
    b.depth = depth;
    TRY(langsvr_render(scene, &cam, &b));
    if (!dump(argv[2], "rgb.f32", rgb, (size_t)cam.width * cam.height * 3 * sizeof(float))) return 1;
    if (!dump(argv[2], "depth.f32", depth, (size_t)cam.width * cam.height * sizeof(float))) return 1;
    TRY(langsvr_query_options_init(&o, sizeof o));
    o.camera = &cam;
    TRY(langsvr_query_text(&r, scene, "red ball", &o));
    if (!answer(argv[2], "text", r)) return 1;
    langsvr_query_result_release(r);
    TRY(langsvr_query_embedding(&r, scene, emb, dim, &o));
    if (!answer(argv[2], "embedding", r)) return 1;
    langsvr_query_result_release(r);
    langsvr_scene_release(scene);
    langsvr_context_release(ctx);
    free(rgb);
    free(depth);
    return 0;
}
"""


class TestAgainstC(Base):
    def test_render_and_queries_equal_a_c_program(self) -> None:
        """Renders and answers a text and an embedding query in Python and in a C program over
        the same library and scene file; every array must be bit-identical."""
        library = Path(os.environ["LANGSVR_LIBRARY"])
        scene = shared_scene()
        path = self.tmp / "scene.lsvr"
        scene.save(path)
        loaded = langsvr.Scene.load(scene.context, path)
        emb = np.random.default_rng(7).standard_normal(loaded.info.embedding_dim).astype(np.float32)
        (self.tmp / "emb.f32").write_bytes(emb.tobytes())
        src, exe = self.tmp / "reference.c", self.tmp / "reference"
        src.write_text(C_REFERENCE)
        includes = [REPO / "include", REPO / "build" / "include", library.parent / "include"]
        cmd = ["cc", "-std=c99", "-O1", *[f"-I{p}" for p in includes], str(src), str(library),
               f"-Wl,-rpath,{library.parent}", "-o", str(exe)]
        build = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        if build.returncode != 0:
            self.skipTest(f"cannot build the C reference program: {build.stderr[:500]}")
        out = self.tmp / "c"
        out.mkdir()
        run = subprocess.run([str(exe), str(path), str(out), str(self.tmp / "emb.f32")], capture_output=True,
                             text=True, timeout=300)
        self.assertEqual(run.returncode, 0, run.stderr)

        def read(name: str, dtype: Any = np.float32) -> np.ndarray:
            return np.frombuffer((out / name).read_bytes(), dtype=dtype)

        cam = loaded.camera(0)
        images = loaded.render(cam, ("rgb", "depth"))
        np.testing.assert_array_equal(images["rgb"].ravel(), read("rgb.f32"))
        np.testing.assert_array_equal(images["depth"].ravel(), read("depth.f32"))
        for tag, result in (("text", loaded.query_text("red ball", camera=cam)),
                            ("embedding", loaded.query_embedding(emb, camera=cam))):
            np.testing.assert_array_equal(result.relevancy_map.ravel(), read(f"{tag}_map.f32"))
            np.testing.assert_array_equal(result.voxel_relevancy, read(f"{tag}_voxels.f32"))
            box = result.best_box
            c_box = read(f"{tag}_box.f64", np.float64)
            if box is not None:
                np.testing.assert_array_equal(np.concatenate([np.asarray(v, dtype=np.float64) for v in box]), c_box)


class TestTextEncoderCallback(Base):
    """The Context's text_encoder callable, through the C trampoline."""

    @staticmethod
    def encoder(calls: List[str], fail: Optional[Callable[[str], None]] = None) -> Callable[[str], Any]:
        def encode(text: str) -> Any:
            calls.append(text)
            if fail is not None:
                fail(text)
            seed = zlib.crc32(text.encode("utf-8"))
            return np.random.default_rng(seed).standard_normal(512).astype(np.float32)

        return encode

    def no_encoder_scene_path(self) -> Path:
        """The procedural scene, its text_encoder kind rewritten from "lexicon" to "" (none)."""
        src = self.tmp / "lexicon.lsvr"
        dst = self.tmp / "none.lsvr"
        shared_scene().save(src)
        rewrite_text_encoder_kind(src, dst, b"lexicon", b"")
        return dst

    def test_not_called_for_lexicon_scene(self) -> None:
        calls: List[str] = []
        path = self.tmp / "s.lsvr"
        shared_scene().save(path)
        ctx = langsvr.Context(text_encoder=self.encoder(calls))
        scene = langsvr.Scene.load(ctx, path)
        scene.query_text("red ball", camera=scene.camera(0))
        scene.query_embedding(np.ones(512, dtype=np.float32))
        self.assertEqual(calls, [])

    def test_scene_without_encoder(self) -> None:
        path = self.no_encoder_scene_path()
        scene = langsvr.Scene.load(langsvr.Context(), path)
        self.assertTrue(scene.info.has_language)
        with self.assertRaises(langsvr.UnsupportedError) as cm:
            scene.query_text("red ball")
        self.assertIn("encode", cm.exception.message)

    def test_called_when_needed(self) -> None:
        path = self.no_encoder_scene_path()
        calls: List[str] = []
        ctx = langsvr.Context(text_encoder=self.encoder(calls), text_encoder_dim=512)
        scene = langsvr.Scene.load(ctx, path)
        cam = scene.camera(0)
        r = scene.query_text("red ball", camera=cam)
        self.assertIn("red ball", calls)
        self.assertEqual(r.voxel_relevancy.shape, (scene.info.num_voxels,))
        self.assertEqual(r.relevancy_map.shape, (cam.height, cam.width))
        # Deterministic encoder: the same query gives the same answer.
        np.testing.assert_array_equal(scene.query_text("red ball").voxel_relevancy, r.voxel_relevancy)
        # Embedding queries take the canonical negatives stored in the scene: no encoder call.
        calls.clear()
        scene.query_embedding(np.ones(512, dtype=np.float32))
        self.assertEqual(calls, [])

    def test_exception_propagates(self) -> None:
        path = self.no_encoder_scene_path()
        boom = MyError("encoder down")
        calls: List[str] = []

        def fail(text: str) -> None:
            raise boom

        ctx = langsvr.Context(text_encoder=self.encoder(calls, fail))
        scene = langsvr.Scene.load(ctx, path)
        with self.assertRaises(MyError) as cm:
            scene.query_text("red ball")
        self.assertIs(cm.exception, boom)
        # Embedding queries need no encoder (stored negatives), so the failing one is not called.
        scene.query_embedding(np.ones(512, dtype=np.float32))
        # Nothing stays pending: a later failing call raises its own error.
        with self.assertRaises(langsvr.NotFoundError):
            scene.camera(1000)

    def test_wrong_width_from_encoder(self) -> None:
        path = self.no_encoder_scene_path()
        ctx = langsvr.Context(text_encoder=lambda text: [1.0, 2.0, 3.0])
        scene = langsvr.Scene.load(ctx, path)
        with self.assertRaisesRegex(ValueError, "returned 3 values"):
            scene.query_text("red ball")

    def test_dimension_mismatch_with_scene(self) -> None:
        path = self.no_encoder_scene_path()
        ctx = langsvr.Context(text_encoder=lambda text: np.ones(16), text_encoder_dim=16)
        scene = langsvr.Scene.load(ctx, path)
        with self.assertRaises(langsvr.InvalidArgumentError):
            scene.query_text("red ball")


if __name__ == "__main__":
    unittest.main()
