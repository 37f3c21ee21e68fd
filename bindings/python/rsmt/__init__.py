"""Python binding of rsmt, real-time stylized motion transitions, over its C API (ctypes).

Poses are numpy ``float32`` arrays of ``10 + 4*J`` floats (``Model.pose_floats``): root position
(3), root rotation quaternion x y z w (4), hips position relative to the root in the root's
frame (3), then one local rotation quaternion per joint in model joint order. Arrays of poses
are ``(frames, pose_floats)``. Every pose in and out of a character is in its coordinate
convention (``"native"``: right-handed, +Y up, +Z front, metres; ``"unity"``, ``"unreal"``
(centimetres), ``"godot"``). Durations are in seconds.

Library lookup: ``$RSMT_LIB`` (a path to ``librsmt.so``), else the library installed inside
this package (``pip install bindings/python`` builds it into the wheel), else the repository's
``target/release/librsmt.so``, else the newer of ``target/debug/librsmt.so`` and
``target/debug/deps/librsmt.so`` (``cargo test`` updates only the latter). Build it with
``cargo build`` (or ``cargo build --release``).

Baking to files: :func:`bake` runs the ``rsmt bake`` tool (installed with the wheel, or the
repository's build) and writes BVH or glTF, on the model's skeleton or onto your own skinned
character (``rig="hero.glb"``).

Retargeting: :meth:`Model.retarget` matches a user rig (bone names, parents, rest local
rotations and offsets) to the model's joints; a :class:`Character` created with
``retarget=`` takes and gives rig poses (``10 + 4*K`` floats for K bones), and
:meth:`Retarget.to_rig` / :meth:`Retarget.from_rig` convert poses offline.

Also: :meth:`Character.pose` (the current pose without stepping), :meth:`Character.place`
(spawn or teleport), :meth:`Character.arrival` (how far the last arrival ended from its target),
:meth:`Character.prepare` / :func:`prepare_batch` (a new target's re-plan on a worker thread,
before the next step), :meth:`Model.joint_offsets` (the skeleton's rest offsets),
:func:`convert_pose` (a pose from one convention into another) and :func:`advance_batch`
(:meth:`Character.advance` for many characters at once).

Every failing call raises :class:`RsmtError` with the status number, its name and the
library's detailed message. Objects own C handles: close them with ``close()`` or use them as
context managers; the garbage collector closes forgotten ones.

Threading: different characters may be used from different threads; one character must not be
used by two threads at once (that raises ``RsmtError`` with status ``BUSY``).

Example::

    import rsmt
    with rsmt.Model.load("tests/fixtures/tiny.rsmt") as model:
        ch = model.character(start="walk", seed=1)
        pose, flags = ch.step()
        target = pose.copy(); target[2] += 1.5
        ch.set_target(target, seconds=1.0, root_velocity=(0, 0, 1))
        while not flags & rsmt.FLAG_ARRIVED:
            pose, flags = ch.step()
"""
from __future__ import annotations

import ctypes
import json
import os
import struct
from ctypes import POINTER, byref, c_char, c_char_p, c_float, c_int32, c_size_t, c_uint32, c_uint64, c_void_p
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Optional, Sequence, Union

import numpy as np

__all__ = [
    "RsmtError", "Model", "ModelInfo", "Style", "Character", "Retarget", "Arrival", "step_batch", "advance_batch",
    "BatchJob",
    "prepare_batch", "convert_pose", "library", "library_path", "bake", "BakeError", "tool_path",
    "FLAG_IN_TRANSITION", "FLAG_ARRIVED", "FLAG_CLAMPED", "FLAG_HOLDING", "FLAG_OUT_OF_RANGE",
    "CONVENTION_NATIVE", "CONVENTION_UNITY", "CONVENTION_UNREAL", "CONVENTION_GODOT", "STATUS",
]

FLAG_IN_TRANSITION = 1
FLAG_ARRIVED = 2
FLAG_CLAMPED = 4
FLAG_HOLDING = 8
#: Some joint's rotation is farther from the training rotations than any training frame, by over
#: 15 degrees (the pose may be broken); only models with ``info.has_pose_range`` raise it.
FLAG_OUT_OF_RANGE = 16

CONVENTION_NATIVE = 0
CONVENTION_UNITY = 1
CONVENTION_UNREAL = 2
CONVENTION_GODOT = 3
_CONVENTIONS = {"native": 0, "unity": 1, "unreal": 2, "godot": 3}

_TARGET_USE_ROOT_VELOCITY = 1

#: Status numbers by name (``rsmt_status`` in rsmt.h).
STATUS = {
    "OK": 0, "NULL_ARGUMENT": 100, "INVALID_ARGUMENT": 101, "NOT_FINITE": 102, "BUFFER_TOO_SMALL": 103,
    "WRONG_SIZE": 104, "STALE_HANDLE": 200, "WRONG_HANDLE_KIND": 201, "NULL_HANDLE": 202,
    "VERSION_MISMATCH": 300, "BUNDLE_FORMAT": 301, "BUNDLE_CONTRACT": 302, "SKELETON_MISMATCH": 303,
    "IO": 304, "INFERENCE": 400, "PARTIAL": 401, "BUSY": 402, "UNSUPPORTED": 500, "PANIC": 900,
    "POISONED": 901,
}
_STATUS_NAMES = {v: k for k, v in STATUS.items()}

_ABI_MAJOR = 1
#: The structs and functions below are ABI 1.6's (the batch jobs; ABI 1.5's ``rsmt_advance_batch``,
#: the ``rsmt_get_model_*`` getters, ...).
_ABI_MINOR = 6


class RsmtError(Exception):
    """A failing rsmt call. ``status`` is the ``rsmt_status`` number, ``name`` its name
    (``"WRONG_SIZE"``, ...), ``message`` the library's detailed message. A failing
    :func:`step_batch` or :func:`advance_batch` also carries ``statuses`` (one per character),
    ``poses`` and ``flags``."""

    def __init__(self, status: int, message: str, call: str = ""):
        self.status = int(status)
        self.name = _STATUS_NAMES.get(self.status, str(self.status))
        self.message = message
        self.call = call
        self.statuses = None
        self.poses = None
        self.flags = None
        where = f"{call}: " if call else ""
        super().__init__(f"{where}RSMT_STATUS_{self.name} ({self.status}): {message}")


# --- C structs (must match include/rsmt.h) --------------------------------------------------------

class _ModelInfo(ctypes.Structure):
    _fields_ = [(n, c_uint32) for n in ("struct_size", "joint_count", "pos_joint_count", "pose_floats")] + [
        ("fps", c_float)] + [(n, c_uint32) for n in (
            "min_duration_frames", "max_duration_frames", "min_style_clip_frames", "max_style_clip_frames",
            "style_count", "start_count", "min_start_frames", "phase_channels", "has_pae", "weights",
            "bundle_format", "verified", "has_pose_range")]


class _Arrival(ctypes.Structure):
    _fields_ = [("struct_size", c_uint32), ("arrived", c_uint32), ("root_distance", c_float),
                ("facing_error", c_float), ("max_joint_angle", c_float), ("joint", c_uint32)]


class _ModelOptions(ctypes.Structure):
    _fields_ = [("struct_size", c_uint32), ("weights", c_uint32)]


#: ``rsmt_model_options.weights`` (``RSMT_WEIGHTS_*``) by name.
WEIGHTS = {"f32": 0, "f16": 1, "bf16": 2}


def _options(weights: str) -> "_ModelOptions":
    if weights not in WEIGHTS:
        raise ValueError(f"weights={weights!r}: expected one of {', '.join(WEIGHTS)}")
    o = _ModelOptions()
    o.struct_size = ctypes.sizeof(_ModelOptions)
    _call("rsmt_model_options_default", byref(o))
    o.weights = WEIGHTS[weights]
    return o


class _ClipView(ctypes.Structure):
    _fields_ = [("struct_size", c_uint32), ("frames", c_uint32), ("pose_floats", c_uint32), ("fps", c_float),
                ("poses", POINTER(c_float)), ("convention", c_uint32), ("retarget", c_uint64)]


class _CharacterDesc(ctypes.Structure):
    _fields_ = [("struct_size", c_uint32), ("convention", c_uint32), ("start_name", c_char_p),
                ("history", POINTER(c_float)), ("history_frames", c_uint32), ("pose_floats", c_uint32),
                ("seed", c_uint64), ("style", c_uint64), ("noise_scale", c_float), ("retarget", c_uint64)]


class _RigDesc(ctypes.Structure):
    _fields_ = [("struct_size", c_uint32), ("convention", c_uint32), ("bone_count", c_uint32),
                ("pair_count", c_uint32), ("bone_names", POINTER(c_char_p)), ("parents", POINTER(c_int32)),
                ("rest_rotations", POINTER(c_float)), ("rest_offsets", POINTER(c_float)),
                ("pairs", POINTER(c_char_p)), ("scale", c_float), ("reserved", c_uint32),
                ("reference", c_uint32)]


class _RetargetInfo(ctypes.Structure):
    _fields_ = [(n, c_uint32) for n in ("struct_size", "bone_count", "pose_floats", "matched_bones",
                                        "hips_bone")] + [("scale", c_float), ("reference", c_uint32)]


class _TargetDesc(ctypes.Structure):
    _fields_ = [("struct_size", c_uint32), ("flags", c_uint32), ("pose_floats", c_uint32), ("seconds", c_float),
                ("target", POINTER(c_float)), ("target_prev", POINTER(c_float)), ("root_velocity", c_float * 3)]


# --- the library ----------------------------------------------------------------------------------

def _repo_root() -> Path:
    return Path(__file__).resolve().parents[3]


def library_path() -> Path:
    """Where the shared library is looked for (see the module doc); raises ``OSError`` if none."""
    env = os.environ.get("RSMT_LIB")
    if env:
        p = Path(env)
        if not p.is_file():
            raise OSError(f"RSMT_LIB={env} is not a file")
        return p
    # A wheel carries the library as the extension file rsmt/_librsmt*.
    packaged = sorted(Path(__file__).resolve().parent.glob("_librsmt*"))
    if packaged:
        return packaged[0]
    names = ["librsmt.so", "librsmt.dylib", "rsmt.dll"]
    root = _repo_root()
    tried = []

    def first(d):
        for n in names:
            p = root / d / n
            tried.append(str(p))
            if p.is_file():
                return p
        return None

    release = first("target/release")
    if release is not None:
        return release
    # `cargo build` writes target/debug/, `cargo test` only target/debug/deps/: take the newer.
    debug = [p for p in (first("target/debug"), first("target/debug/deps")) if p is not None]
    if debug:
        return max(debug, key=lambda p: p.stat().st_mtime)
    raise OSError("librsmt not found: build it with `cargo build` in the repository, or set RSMT_LIB "
                  f"to its path (tried {', '.join(tried[::3])})")


_lib = None


def _declare(lib):
    u32, sz, st = c_uint32, c_size_t, c_uint32
    h = c_uint64
    fp, fpm = POINTER(c_float), POINTER(c_float)
    sigs = {
        "rsmt_abi_version": ([], u32),
        "rsmt_version_string": ([], c_char_p),
        "rsmt_status_string": ([u32], c_char_p),
        "rsmt_last_error": ([POINTER(c_char), sz, POINTER(sz)], st),
        "rsmt_load_model": ([c_char_p, POINTER(h)], st),
        "rsmt_load_model_from_memory": ([c_void_p, sz, POINTER(h)], st),
        "rsmt_load_default_model": ([POINTER(h)], st),
        "rsmt_model_options_default": ([POINTER(_ModelOptions)], st),
        "rsmt_load_model_with_options": ([c_char_p, POINTER(_ModelOptions), POINTER(h)], st),
        "rsmt_load_model_from_memory_with_options": ([c_void_p, sz, POINTER(_ModelOptions), POINTER(h)], st),
        "rsmt_load_default_model_with_options": ([POINTER(_ModelOptions), POINTER(h)], st),
        "rsmt_destroy_model": ([h], st),
        "rsmt_destroy_all": ([], st),
        "rsmt_get_model_info": ([h, POINTER(_ModelInfo)], st),
        "rsmt_get_model_joint_name": ([h, u32, POINTER(c_char), sz, POINTER(sz)], st),
        "rsmt_get_model_style_name": ([h, u32, POINTER(c_char), sz, POINTER(sz)], st),
        "rsmt_get_model_start_name": ([h, u32, POINTER(c_char), sz, POINTER(sz)], st),
        "rsmt_get_model_name": ([h, POINTER(c_char), sz, POINTER(sz)], st),
        "rsmt_get_model_licence": ([h, POINTER(c_char), sz, POINTER(sz)], st),
        "rsmt_get_model_joint_parents": ([h, POINTER(c_int32), sz, POINTER(sz)], st),
        "rsmt_get_model_joint_offsets": ([h, u32, fpm, sz, POINTER(sz)], st),
        "rsmt_convert_pose": ([u32, u32, fp, fpm, sz], st),
        "rsmt_create_style": ([h, POINTER(_ClipView), POINTER(h)], st),
        "rsmt_get_builtin_style": ([h, c_char_p, POINTER(h)], st),
        "rsmt_destroy_style": ([h], st),
        "rsmt_character_desc_default": ([POINTER(_CharacterDesc)], st),
        "rsmt_create_character": ([h, POINTER(_CharacterDesc), POINTER(h)], st),
        "rsmt_destroy_character": ([h], st),
        "rsmt_set_style": ([h, h], st),
        "rsmt_set_style_clip": ([h, POINTER(_ClipView)], st),
        "rsmt_target_desc_default": ([POINTER(_TargetDesc)], st),
        "rsmt_set_target": ([h, POINTER(_TargetDesc)], st),
        "rsmt_set_phase": ([h, fp, sz], st),
        "rsmt_push_frame": ([h, fp, sz], st),
        "rsmt_step": ([h, fpm, sz, POINTER(u32)], st),
        "rsmt_advance": ([h, c_float, fpm, sz, POINTER(u32)], st),
        "rsmt_get_root_motion": ([h, fpm, fpm], st),
        "rsmt_get_frames_left": ([h, POINTER(u32)], st),
        "rsmt_get_pose": ([h, fpm, sz], st),
        "rsmt_place_character": ([h, fp, fp], st),
        "rsmt_get_arrival": ([h, POINTER(_Arrival)], st),
        "rsmt_prepare_target": ([h], st),
        "rsmt_prepare_batch": ([POINTER(h), sz, POINTER(u32)], st),
        "rsmt_save_state": ([h, c_void_p, sz, POINTER(sz)], st),
        "rsmt_restore_state": ([h, c_void_p, sz], st),
        "rsmt_step_batch": ([POINTER(h), sz, fpm, sz, POINTER(u32), POINTER(u32)], st),
        "rsmt_advance_batch": ([POINTER(h), sz, c_float, fpm, sz, POINTER(u32), POINTER(u32)], st),
        "rsmt_create_batch_job": ([POINTER(h)], st),
        "rsmt_destroy_batch_job": ([h], st),
        "rsmt_prepare_step_job": ([h, POINTER(h), sz, sz, POINTER(u32)], st),
        "rsmt_prepare_advance_job": ([h, POINTER(h), sz, c_float, sz, POINTER(u32)], st),
        "rsmt_run_job_part": ([h, u32], st),
        "rsmt_finish_job": ([h, fpm, POINTER(u32), POINTER(u32)], st),
        "rsmt_rig_desc_default": ([POINTER(_RigDesc)], st),
        "rsmt_create_retarget": ([h, POINTER(_RigDesc), POINTER(h)], st),
        "rsmt_destroy_retarget": ([h], st),
        "rsmt_get_retarget_info": ([h, POINTER(_RetargetInfo)], st),
        "rsmt_get_retarget_bone_joint": ([h, u32, POINTER(c_int32)], st),
        "rsmt_retarget_to_rig": ([h, u32, fp, sz, fpm, sz], st),
        "rsmt_retarget_from_rig": ([h, u32, fp, sz, fpm, sz], st),
    }
    for name, (args, res) in sigs.items():
        try:
            f = getattr(lib, name)
        except AttributeError:
            raise OSError(f"{lib._name} has no `{name}`: the library is older than this binding; "
                          "rebuild it (cargo build) or point RSMT_LIB at a current one") from None
        f.argtypes = args
        f.restype = res


def library():
    """The loaded ``ctypes.CDLL`` (loaded on first use; checks the ABI version)."""
    global _lib
    if _lib is None:
        path = library_path()
        lib = ctypes.CDLL(str(path))
        _declare(lib)
        abi = lib.rsmt_abi_version()
        if abi >> 16 != _ABI_MAJOR or abi & 0xFFFF < _ABI_MINOR:
            raise OSError(f"{path}: ABI version {abi >> 16}.{abi & 0xFFFF}, this binding needs "
                          f"{_ABI_MAJOR}.{_ABI_MINOR} or a later {_ABI_MAJOR}.x")
        _lib = lib
    return _lib


def version() -> str:
    """The library's version string, e.g. ``"0.1.0 (tract-onnx 0.23.10)"``."""
    return library().rsmt_version_string().decode()


def _last_error() -> str:
    lib = library()
    needed = c_size_t(0)
    lib.rsmt_last_error(None, 0, byref(needed))
    buf = ctypes.create_string_buffer(max(needed.value, 1))
    lib.rsmt_last_error(buf, len(buf), byref(needed))
    return buf.value.decode("utf-8", "replace")


def _check(status: int, call: str = ""):
    if status != 0:
        raise RsmtError(status, _last_error(), call)


def _call(name: str, *args):
    _check(getattr(library(), name)(*args), name)


def _string(fn, *args) -> str:
    needed = c_size_t(0)
    s = fn(*args, None, 0, byref(needed))
    if s not in (0, STATUS["BUFFER_TOO_SMALL"]):
        _check(s, fn.__name__)
    buf = ctypes.create_string_buffer(needed.value)
    _check(fn(*args, buf, len(buf), byref(needed)), fn.__name__)
    return buf.value.decode("utf-8")


def _f32(a, what: str, shape_last: Optional[int] = None) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float32)
    if shape_last is not None and (a.ndim == 0 or a.shape[-1] != shape_last):
        # The library checks sizes too; this gives a clearer message for numpy shapes.
        raise RsmtError(STATUS["WRONG_SIZE"], f"{what}: shape {a.shape}, expected (..., {shape_last})")
    return a


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(POINTER(c_float))


_REFERENCES = {"auto": 0, "upright": 1, "model_rest": 2}


def _convention(c: Union[str, int]) -> int:
    if isinstance(c, str):
        try:
            return _CONVENTIONS[c.lower()]
        except KeyError:
            raise ValueError(f"unknown convention {c!r}; one of {sorted(_CONVENTIONS)}") from None
    return int(c)


def _manifest_from_bytes(data: bytes) -> Optional[dict]:
    """The bundle manifest from a safetensors header (stdlib only), or None."""
    try:
        n = struct.unpack("<Q", data[:8])[0]
        header = json.loads(data[8:8 + n])
        return json.loads(header["__metadata__"]["rsmt.manifest"])
    except Exception:
        return None


class _Handle:
    _destroy = ""

    def __init__(self, handle: int):
        self._h = int(handle)

    @property
    def handle(self) -> int:
        """The raw 64-bit handle (0 once closed)."""
        return self._h

    def _live(self) -> int:
        if not self._h:
            raise RsmtError(STATUS["NULL_HANDLE"], f"this {type(self).__name__} is closed")
        return self._h

    def close(self):
        """Destroys the C object (idempotent). A handle already made stale by
        ``rsmt_destroy_all`` is ignored."""
        h, self._h = self._h, 0
        if h and _lib is not None:
            s = getattr(_lib, self._destroy)(h)
            if s not in (0, STATUS["STALE_HANDLE"]):
                _check(s, self._destroy)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


@dataclass(frozen=True)
class ModelInfo:
    """Facts about a model (``rsmt_model_info``)."""
    joint_count: int
    pos_joint_count: int
    pose_floats: int
    fps: float
    min_duration_frames: int
    max_duration_frames: int
    min_style_clip_frames: int
    max_style_clip_frames: int
    style_count: int
    start_count: int
    min_start_frames: int
    phase_channels: int
    has_pae: bool
    #: How the model holds its weight matrices: ``"f32"``, ``"f16"`` or ``"bf16"``.
    weights: str
    #: The bundle's format version (docs/bundle.md): 1 or 2.
    bundle_format: int
    #: Every tensor matched its SHA-256 digest at load (format 2); False for format 1 (no digests).
    verified: bool
    #: The bundle records its training rotations, so steps can raise ``FLAG_OUT_OF_RANGE``.
    has_pose_range: bool


@dataclass(frozen=True)
class Arrival:
    """How far a transition's last pose ended from its target (:meth:`Character.arrival`).
    Nothing snaps the pose onto the target: check these numbers when a game needs it exactly."""
    #: Distance between the arrival pose's root and the target's, metres (whatever the convention).
    root_distance: float
    #: Angle between their root headings about the up axis, radians in [0, pi].
    facing_error: float
    #: The largest angle between a joint's local rotation and the target's, radians in [0, pi] ...
    max_joint_angle: float
    #: ... and that joint (model joint order).
    joint: int


class Model(_Handle):
    """An immutable network bundle. Load with :meth:`load`, :meth:`from_bytes` or :meth:`default`
    (tens to hundreds of milliseconds)."""
    _destroy = "rsmt_destroy_model"

    def __init__(self, handle: int, manifest: Optional[dict] = None):
        super().__init__(handle)
        #: The bundle manifest (JSON) when loaded from a path or bytes; None for the default model.
        self.manifest = manifest
        raw = _ModelInfo()
        raw.struct_size = ctypes.sizeof(_ModelInfo)
        _call("rsmt_get_model_info", self._h, byref(raw))
        fields = {f: getattr(raw, f) for f, _ in _ModelInfo._fields_ if f != "struct_size"}
        for flag in ("has_pae", "verified", "has_pose_range"):
            fields[flag] = bool(fields[flag])
        fields["weights"] = {v: k for k, v in WEIGHTS.items()}.get(fields["weights"], str(fields["weights"]))
        #: :class:`ModelInfo`.
        self.info = ModelInfo(**fields)

    @classmethod
    def load(cls, path: Union[str, os.PathLike], weights: str = "f32") -> "Model":
        """Loads a ``.rsmt`` bundle file. ``weights``: how the networks hold their weight matrices,
        ``"f32"`` (the reference), or ``"f16"``/``"bf16"`` (half the memory and the bytes a step
        reads; joints drift under 1 cm over 40 frames)."""
        o = _options(weights)
        h = c_uint64(0)
        _call("rsmt_load_model_with_options", os.fsencode(path), byref(o), byref(h))
        try:
            with open(path, "rb") as f:
                head = f.read(8)
                manifest = _manifest_from_bytes(head + f.read(struct.unpack("<Q", head)[0]))
        except (OSError, struct.error):
            manifest = None
        return cls(h.value, manifest)

    @classmethod
    def from_bytes(cls, data: bytes, weights: str = "f32") -> "Model":
        """Loads a bundle from memory (copied); ``weights`` as in :meth:`load`."""
        data = bytes(data)
        o = _options(weights)
        h = c_uint64(0)
        _call("rsmt_load_model_from_memory_with_options", data, len(data), byref(o), byref(h))
        return cls(h.value, _manifest_from_bytes(data))

    @classmethod
    def default(cls, weights: str = "f32") -> "Model":
        """The model embedded in the library (raises ``RsmtError`` UNSUPPORTED if none);
        ``weights`` as in :meth:`load`."""
        o = _options(weights)
        h = c_uint64(0)
        _call("rsmt_load_default_model_with_options", byref(o), byref(h))
        return cls(h.value)

    @property
    def pose_floats(self) -> int:
        return self.info.pose_floats

    @property
    def fps(self) -> float:
        return self.info.fps

    @property
    def name(self) -> str:
        return _string(library().rsmt_get_model_name, self._live())

    @property
    def licence(self) -> str:
        """What the weights, styles and clips may be used for."""
        return _string(library().rsmt_get_model_licence, self._live())

    @property
    def joint_names(self) -> list:
        lib = library()
        return [_string(lib.rsmt_get_model_joint_name, self._live(), i) for i in range(self.info.joint_count)]

    @property
    def parents(self) -> np.ndarray:
        """Parent index of every joint (``-1`` for joint 0)."""
        out = np.zeros(self.info.joint_count, dtype=np.int32)
        needed = c_size_t(0)
        _call("rsmt_get_model_joint_parents", self._live(), out.ctypes.data_as(POINTER(c_int32)), len(out),
              byref(needed))
        return out

    def joint_offsets(self, convention: Union[str, int] = "native") -> np.ndarray:
        """Every joint's rest offset from its parent, ``(joint_count, 3)`` in ``convention``'s axes
        and units (bundle order); row 0 is the hips' rest position above the root. With
        :attr:`parents` and :attr:`joint_names`, the model's skeleton."""
        out = np.zeros((self.info.joint_count, 3), dtype=np.float32)
        needed = c_size_t(0)
        _call("rsmt_get_model_joint_offsets", self._live(), _convention(convention), _ptr(out), out.size, byref(needed))
        return out

    @property
    def styles(self) -> list:
        """Built-in style names."""
        lib = library()
        return [_string(lib.rsmt_get_model_style_name, self._live(), i) for i in range(self.info.style_count)]

    @property
    def starts(self) -> list:
        """Built-in start clip names."""
        lib = library()
        return [_string(lib.rsmt_get_model_start_name, self._live(), i) for i in range(self.info.start_count)]

    def builtin_style(self, name: str) -> "Style":
        """A built-in style by name (unknown names raise with the list of names)."""
        h = c_uint64(0)
        _call("rsmt_get_builtin_style", self._live(), name.encode(), byref(h))
        return Style(h.value, self)

    def create_style(self, clip, fps: Optional[float] = None, convention: Union[str, int] = "native",
                     retarget: Optional["Retarget"] = None) -> "Style":
        """Encodes a clip of poses ``(frames, pose_floats)`` at ``fps`` (default: the model's) into a
        shareable style. With ``retarget`` the clip holds rig poses ``(frames, retarget.pose_floats)``."""
        view, keep = _clip_view(clip, self.pose_floats, fps or self.fps, convention, retarget)
        h = c_uint64(0)
        _call("rsmt_create_style", self._live(), byref(view), byref(h))
        del keep
        return Style(h.value, self)

    def character(self, **kw) -> "Character":
        """``Character(self, **kw)``."""
        return Character(self, **kw)

    def retarget(self, names: Sequence[str], parents, rest_rotations, rest_offsets,
                 convention: Union[str, int] = "native", scale: Optional[float] = None,
                 pairs: Optional[Sequence[Sequence[str]]] = None, reference: str = "auto") -> "Retarget":
        """Matches a user rig to this model's joints: :class:`Retarget` (see there)."""
        return Retarget(self, names, parents, rest_rotations, rest_offsets, convention, scale, pairs,
                        reference)

    def __repr__(self):
        return f"<rsmt.Model handle={self._h:#x} joints={self.info.joint_count} fps={self.info.fps}>"


def _clip_view(clip, pose_floats: int, fps: float, convention, retarget=None):
    if retarget is not None:
        pose_floats = retarget.pose_floats
    a = _f32(clip, "clip", pose_floats)
    if a.ndim != 2:
        raise RsmtError(STATUS["WRONG_SIZE"], f"clip: shape {a.shape}, expected (frames, {pose_floats})")
    v = _ClipView()
    v.struct_size = ctypes.sizeof(_ClipView)
    v.frames = a.shape[0]
    v.pose_floats = a.shape[1]
    v.fps = float(fps)
    v.poses = _ptr(a)
    v.convention = _convention(convention)
    v.retarget = 0 if retarget is None else retarget._live()
    return v, a


class Style(_Handle):
    """An encoded style: immutable, shareable by any number of characters of its model."""
    _destroy = "rsmt_destroy_style"

    def __init__(self, handle: int, model: Optional[Model] = None):
        super().__init__(handle)
        self.model = model


class Character(_Handle):
    """One animated character.

    ``start``: a built-in start clip name; or ``history``: at least 10 poses
    ``(frames, pose_floats)`` in ``convention``; with neither, the model's first start clip.
    ``seed`` seeds the noise; ``noise_scale`` 0 gives the most likely motion, 1 the trained
    distribution; ``style`` a :class:`Style` (default: the model's first built-in style).
    ``retarget``: a :class:`Retarget` of the model; then every pose in and out (``history``,
    targets, pushed frames, steps) is a rig pose of ``retarget.pose_floats`` floats, and
    ``pose_floats`` is that.
    """
    _destroy = "rsmt_destroy_character"

    def __init__(self, model: Model, start: Optional[str] = None, history=None, seed: int = 0,
                 convention: Union[str, int] = "native", noise_scale: float = 1.0, style: Optional[Style] = None,
                 retarget: Optional["Retarget"] = None):
        lib = library()
        d = _CharacterDesc()
        d.struct_size = ctypes.sizeof(_CharacterDesc)
        _check(lib.rsmt_character_desc_default(byref(d)), "rsmt_character_desc_default")
        d.convention = _convention(convention)
        d.seed = int(seed) & 0xFFFF_FFFF_FFFF_FFFF
        d.noise_scale = float(noise_scale)
        keep = None
        n = model.pose_floats if retarget is None else retarget.pose_floats
        if retarget is not None:
            d.retarget = retarget._live()
        if start is not None:
            d.start_name = start.encode()
        if history is not None:
            keep = _f32(history, "history", n)
            keep = keep.reshape(-1, n)
            d.history = _ptr(keep)
            d.history_frames = keep.shape[0]
            d.pose_floats = keep.shape[1]
        if style is not None:
            d.style = style._live()
        h = c_uint64(0)
        _check(lib.rsmt_create_character(model._live(), byref(d), byref(h)), "rsmt_create_character")
        super().__init__(h.value)
        del keep
        self.model = model
        self.retarget = retarget
        self.pose_floats = n
        self.convention = d.convention
        self._out = np.zeros(self.pose_floats, dtype=np.float32)
        self._flags = c_uint32(0)

    def set_style(self, style: Style):
        """Attaches ``style`` from the next step on (also mid-transition)."""
        _call("rsmt_set_style", self._live(), style._live())

    def set_style_clip(self, clip, fps: Optional[float] = None, convention: Union[str, int, None] = None,
                       retarget: Union["Retarget", None, bool] = True):
        """Encodes ``clip`` ``(frames, pose_floats)`` into a style the character owns and attaches it.
        ``convention`` defaults to the character's; the clip is in the character's layout (its
        rig when it has a retarget map) unless ``retarget`` names another map, or is ``None``
        for model-joint poses."""
        conv = self.convention if convention is None else convention
        rt = self.retarget if retarget is True else retarget
        view, keep = _clip_view(clip, self.model.pose_floats, fps or self.model.fps, conv, rt)
        _call("rsmt_set_style_clip", self._live(), byref(view))
        del keep

    def set_target(self, target, seconds: float = 1.0, target_prev=None, root_velocity: Optional[Sequence[float]] = None):
        """Plans a transition to the pose ``target`` over ``seconds`` (rounded to model frames and
        clamped to the model's range). The target's motion: ``target_prev`` (the pose one model
        frame before it), or ``root_velocity`` (engine units per second), or a still target."""
        t = _f32(target, "target").reshape(-1)
        d = _TargetDesc()
        d.struct_size = ctypes.sizeof(_TargetDesc)
        _check(library().rsmt_target_desc_default(byref(d)), "rsmt_target_desc_default")
        d.pose_floats = t.shape[0]
        d.seconds = float(seconds)
        d.target = _ptr(t)
        p = None
        if target_prev is not None:
            p = _f32(target_prev, "target_prev").reshape(-1)
            if p.shape != t.shape:
                raise RsmtError(STATUS["WRONG_SIZE"], f"target_prev: {p.shape[0]} floats, target {t.shape[0]}")
            d.target_prev = _ptr(p)
        if root_velocity is not None:
            v = [float(x) for x in root_velocity]
            if len(v) != 3:
                raise RsmtError(STATUS["WRONG_SIZE"], f"root_velocity: {len(v)} values, expected 3")
            d.flags |= _TARGET_USE_ROOT_VELOCITY
            d.root_velocity[:] = v
        _call("rsmt_set_target", self._live(), byref(d))
        del t, p

    def set_phase(self, phase):
        """Overrides the initial phase (``2 * phase_channels`` floats) of the next transition."""
        a = _f32(phase, "phase").reshape(-1)
        _call("rsmt_set_phase", self._live(), _ptr(a), a.shape[0])

    def push_frame(self, pose):
        """Appends engine-animated poses (one ``(pose_floats,)`` or many ``(k, pose_floats)``)
        to the history; ends any transition."""
        a = _f32(pose, "pose")
        rows = a.reshape(-1, a.shape[-1]) if a.ndim > 1 else a.reshape(1, -1)
        if rows.shape[-1] == self.pose_floats and not np.isfinite(rows).all():
            # Checked up front so that a bad pose in a block pushes none of it.
            raise RsmtError(STATUS["NOT_FINITE"], "pose: a value is NaN or infinite", "rsmt_push_frame")
        for p in rows:
            _call("rsmt_push_frame", self._live(), _ptr(p), p.shape[0])

    def step(self, out: Optional[np.ndarray] = None):
        """Advances one model frame: returns ``(pose, flags)``. ``out``, a C-contiguous float32
        array of ``pose_floats``, receives the pose when given (else a new array is returned)."""
        o = np.empty(self.pose_floats, dtype=np.float32) if out is None else out
        if o.dtype != np.float32 or not o.flags.c_contiguous:
            raise ValueError("out must be a C-contiguous float32 array")
        _call("rsmt_step", self._live(), _ptr(o), o.size, byref(self._flags))
        return o, self._flags.value

    def advance(self, dt: float):
        """Advances by ``dt`` seconds of engine time, interpolating between model frames:
        returns ``(pose, flags)``."""
        o = np.empty(self.pose_floats, dtype=np.float32)
        _call("rsmt_advance", self._live(), float(dt), _ptr(o), o.size, byref(self._flags))
        return o, self._flags.value

    def root_motion(self):
        """``(delta_pos (3,), delta_rot (4,) x y z w)`` of the root between the last two emitted poses."""
        dp = np.zeros(3, dtype=np.float32)
        dr = np.zeros(4, dtype=np.float32)
        _call("rsmt_get_root_motion", self._live(), _ptr(dp), _ptr(dr))
        return dp, dr

    @property
    def frames_left(self) -> int:
        """Model frames until the step flagged ARRIVED; 0 when holding."""
        v = c_uint32(0)
        _call("rsmt_get_frames_left", self._live(), byref(v))
        return v.value

    def pose(self, out: Optional[np.ndarray] = None) -> np.ndarray:
        """The current pose (what the last :meth:`step` returned, or the newest history pose
        before any step; not :meth:`advance`'s interpolation), without stepping. ``out`` as in
        :meth:`step`."""
        o = np.empty(self.pose_floats, dtype=np.float32) if out is None else out
        if o.dtype != np.float32 or not o.flags.c_contiguous:
            raise ValueError("out must be a C-contiguous float32 array")
        _call("rsmt_get_pose", self._live(), _ptr(o), o.size)
        return o

    def place(self, position: Sequence[float], rotation: Sequence[float] = (0.0, 0.0, 0.0, 1.0)):
        """Moves and turns the whole history rigidly so that the root stands at ``position``
        (3 floats) facing the heading of ``rotation`` (x y z w; only its turn about the up axis is
        used), in the character's convention and units: spawning, teleporting. Refused
        (``INVALID_ARGUMENT``) during a transition or with a target pending."""
        p = _f32(position, "position").reshape(-1)
        r = _f32(rotation, "rotation").reshape(-1)
        if p.shape != (3,) or r.shape != (4,):
            raise RsmtError(STATUS["WRONG_SIZE"], f"position: {p.size} floats (3), rotation: {r.size} floats (4)",
                            "rsmt_place_character")
        _call("rsmt_place_character", self._live(), _ptr(p), _ptr(r))

    def arrival(self) -> Optional[Arrival]:
        """The residual of the last arrival since the last :meth:`set_target` (:class:`Arrival`),
        or None when the character has not arrived since then."""
        a = _Arrival()
        a.struct_size = ctypes.sizeof(_Arrival)
        _call("rsmt_get_arrival", self._live(), byref(a))
        if not a.arrived:
            return None
        return Arrival(a.root_distance, a.facing_error, a.max_joint_angle, a.joint)

    def prepare(self):
        """Does a pending target's re-plan now, on this thread (a worker), so that the next step
        costs a steady step; the poses are the ones it would have had without it. Nothing to do
        when no target is pending; on error the target stays pending."""
        _call("rsmt_prepare_target", self._live())

    def save(self) -> bytes:
        """The whole state as a versioned blob."""
        lib = library()
        needed = c_size_t(0)
        s = lib.rsmt_save_state(self._live(), None, 0, byref(needed))
        if s != STATUS["BUFFER_TOO_SMALL"]:  # ABI 1.4's size query returns OK, older ones this
            _check(s, "rsmt_save_state")
        buf = ctypes.create_string_buffer(needed.value)
        _check(lib.rsmt_save_state(self._h, buf, len(buf), byref(needed)), "rsmt_save_state")
        return buf.raw[:needed.value]

    def restore(self, blob: bytes):
        """Restores a blob of :meth:`save` (same model); on error the character is unchanged."""
        blob = bytes(blob)
        _call("rsmt_restore_state", self._live(), blob, len(blob))

    def __repr__(self):
        return f"<rsmt.Character handle={self._h:#x}>"


class Retarget(_Handle):
    """A user rig matched to a model's joints (``rsmt_create_retarget``): immutable, shareable by
    any number of characters of the model (``Character(..., retarget=...)``).

    The rig: ``names`` (K unique bone names), ``parents`` (K ints, -1 for a bone without a
    parent; any order), ``rest_rotations`` ``(K, 4)`` each bone's rest local rotation x y z w,
    ``rest_offsets`` ``(K, 3)`` its rest local position (relative to its parent; a bone without a
    parent relative to the character's root), all in ``convention``. Bones are matched to the
    model's joints by name (Mixamo, UE Mannequin, Unity / Godot humanoid, 100STYLE and Bandai
    Namco names; the spine spread between hips and neck; then equal names); ``pairs``
    ``[(model joint, rig bone), ...]`` are matched first. Bones without a joint keep their rest
    pose. ``scale`` is rig lengths per model length (default: the hip heights' ratio).
    ``reference`` is the model posture the rest pose is matched against, which sets each bone's
    roll about its own axis: ``"upright"`` (the model standing: rigs resting in a T- or A-pose),
    ``"model_rest"`` (the model skeleton's rest: rigs built from the model's own skeleton) or
    ``"auto"`` (the default: whichever is nearer the rig's rest pose); :attr:`reference` says
    which was used.

    A rig pose has ``pose_floats = 10 + 4*K`` floats: root position, root rotation, the rig
    hips bone's local position (``hips_bone``), then one local rotation per rig bone.
    """
    _destroy = "rsmt_destroy_retarget"

    def __init__(self, model: Model, names: Sequence[str], parents, rest_rotations, rest_offsets,
                 convention: Union[str, int] = "native", scale: Optional[float] = None,
                 pairs: Optional[Sequence[Sequence[str]]] = None, reference: str = "auto"):
        lib = library()
        if reference not in _REFERENCES:
            raise ValueError(f"unknown reference {reference!r}; one of {list(_REFERENCES)}")
        names = [str(n) for n in names]
        k = len(names)
        par = np.ascontiguousarray(parents, dtype=np.int32).reshape(-1)
        rot = _f32(rest_rotations, "rest_rotations", 4).reshape(-1, 4)
        off = _f32(rest_offsets, "rest_offsets", 3).reshape(-1, 3)
        if not (len(par) == len(rot) == len(off) == k):
            raise RsmtError(STATUS["WRONG_SIZE"], f"rig of {k} names: {len(par)} parents, "
                            f"{len(rot)} rest rotations, {len(off)} rest offsets")
        name_bytes = (c_char_p * max(k, 1))(*[n.encode() for n in names])
        flat_pairs = [s.encode() for p in (pairs or []) for s in p]
        if len(flat_pairs) % 2:
            raise ValueError("pairs: each pair is (model joint name, rig bone name)")
        pair_bytes = (c_char_p * max(len(flat_pairs), 1))(*flat_pairs)
        d = _RigDesc()
        d.struct_size = ctypes.sizeof(_RigDesc)
        _check(lib.rsmt_rig_desc_default(byref(d)), "rsmt_rig_desc_default")
        d.convention = _convention(convention)
        d.bone_count = k
        d.bone_names = name_bytes
        d.parents = par.ctypes.data_as(POINTER(c_int32))
        d.rest_rotations = _ptr(rot)
        d.rest_offsets = _ptr(off)
        d.pair_count = len(flat_pairs) // 2
        d.pairs = pair_bytes if flat_pairs else None
        d.scale = 0.0 if scale is None else float(scale)
        d.reference = _REFERENCES[reference]
        h = c_uint64(0)
        _check(lib.rsmt_create_retarget(model._live(), byref(d), byref(h)), "rsmt_create_retarget")
        super().__init__(h.value)
        self.model = model
        #: The rig's bone names, rig order.
        self.names = names
        raw = _RetargetInfo()
        raw.struct_size = ctypes.sizeof(_RetargetInfo)
        _call("rsmt_get_retarget_info", self._h, byref(raw))
        self.bone_count = raw.bone_count
        self.pose_floats = raw.pose_floats
        self.matched_bones = raw.matched_bones
        self.hips_bone = raw.hips_bone
        self.scale = raw.scale
        #: The reference in use, ``"upright"`` or ``"model_rest"``.
        self.reference = {v: k for k, v in _REFERENCES.items()}[raw.reference]

    @property
    def bone_joints(self) -> np.ndarray:
        """The model joint driving each rig bone (``-1``: the bone keeps its rest pose)."""
        out = np.zeros(self.bone_count, dtype=np.int32)
        v = c_int32(0)
        for b in range(self.bone_count):
            _call("rsmt_get_retarget_bone_joint", self._live(), b, byref(v))
            out[b] = v.value
        return out

    def _convert(self, fn: str, poses, n_in: int, n_out: int, convention) -> np.ndarray:
        a = _f32(poses, "poses", n_in)
        rows = a.reshape(-1, n_in)
        out = np.empty((len(rows), n_out), dtype=np.float32)
        conv = _convention(convention)
        for i, r in enumerate(rows):
            _call(fn, self._live(), conv, _ptr(r), n_in, _ptr(out[i]), n_out)
        return out.reshape(a.shape[:-1] + (n_out,))

    def to_rig(self, model_poses, convention: Union[str, int] = "native") -> np.ndarray:
        """Model poses ``(..., model.pose_floats)`` → rig poses ``(..., pose_floats)``, both in
        ``convention`` (what a character with this map emits)."""
        return self._convert("rsmt_retarget_to_rig", model_poses, self.model.pose_floats, self.pose_floats,
                             convention)

    def from_rig(self, rig_poses, convention: Union[str, int] = "native") -> np.ndarray:
        """Rig poses → model poses (model joints without a bone get their rest rotation)."""
        return self._convert("rsmt_retarget_from_rig", rig_poses, self.pose_floats, self.model.pose_floats,
                             convention)

    def __repr__(self):
        return f"<rsmt.Retarget handle={self._h:#x} bones={self.bone_count} matched={self.matched_bones}>"


def step_batch(characters: Iterable[Character], out: Optional[np.ndarray] = None, workers: int = 1):
    """Steps every character one model frame, one network run per model: returns
    ``(poses (k, n), flags (k,))`` with ``n`` the largest ``pose_floats``. When some characters
    fail, raises :class:`RsmtError` (``PARTIAL``, or the failure's status when none stepped) whose
    ``statuses``, ``poses`` and ``flags`` hold the per-character results; the others stepped.
    With ``workers`` > 1 the batch runs in parts on a pool of that many threads
    (:class:`BatchJob`), with the same bits."""
    chars = list(characters)
    if workers > 1:
        with BatchJob() as job:
            return job.step(chars, workers=workers, out=out)
    return _batch("rsmt_step_batch", chars, out)


def advance_batch(characters: Iterable[Character], dt: float, out: Optional[np.ndarray] = None,
                  workers: int = 1):
    """Advances every character by ``dt`` seconds of engine time, as :meth:`Character.advance`
    would one by one: the characters due a model frame step together, and each pose is
    interpolated between that character's last two model frames. Returns and raises as
    :func:`step_batch`, ``workers`` too."""
    chars = list(characters)
    if workers > 1:
        with BatchJob() as job:
            return job.advance(chars, dt, workers=workers, out=out)
    return _batch("rsmt_advance_batch", chars, out, c_float(dt))


def _outputs(chars: Sequence[Character], out: Optional[np.ndarray]):
    """The poses array of a batch of ``chars`` (``out`` checked, or a new one), its floats per
    pose, and zeroed flags and statuses."""
    k = len(chars)
    n = max((c.pose_floats for c in chars), default=0)
    poses = np.zeros((k, n), dtype=np.float32) if out is None else out
    if poses.dtype != np.float32 or poses.shape != (k, n) or not poses.flags.c_contiguous:
        raise ValueError(f"out must be a C-contiguous float32 array of shape ({k}, {n})")
    return poses, n, np.zeros(k, dtype=np.uint32), np.zeros(k, dtype=np.uint32)


def _batch_result(s: int, fn: str, poses, flags, statuses):
    if s != 0:
        e = RsmtError(s, _last_error(), fn)
        e.statuses, e.poses, e.flags = statuses, poses, flags
        raise e
    return poses, flags


def _batch(fn: str, chars: Sequence[Character], out: Optional[np.ndarray], *args):
    """One batch call ``fn(handles, k, *args, poses, n, flags, statuses)``."""
    poses, n, flags, statuses = _outputs(chars, out)
    s = getattr(library(), fn)(_handles(chars), len(chars), *args, _ptr(poses), n,
                               flags.ctypes.data_as(POINTER(c_uint32)),
                               statuses.ctypes.data_as(POINTER(c_uint32)))
    return _batch_result(s, fn, poses, flags, statuses)


class BatchJob(_Handle):
    """One batch step or advance run in parts on worker threads (``rsmt_batch_job``, ABI 1.6),
    with the bits of :func:`step_batch` / :func:`advance_batch`: the library cuts the batch into
    parts from the batch alone and starts no thread. :meth:`step` and :meth:`advance` run the
    parts on a ``concurrent.futures`` executor (ctypes releases the GIL during each part, so the
    parts run in parallel); or call :meth:`prepare_step` / :meth:`prepare_advance` (the part
    count), :meth:`run_part` once per part from any threads, and :meth:`finish`. Between prepare
    and finish the characters are held by the job (busy for every other call). Keep one for a
    batch stepped frame after frame: its buffers inside the library are reused."""
    _destroy = "rsmt_destroy_batch_job"

    def __init__(self):
        h = c_uint64(0)
        _call("rsmt_create_batch_job", byref(h))
        super().__init__(h.value)
        self._chars: Sequence[Character] = []
        self._fn = ""
        #: Parts of the prepared batch.
        self.parts = 0

    def _prepare(self, fn: str, chars: Sequence[Character], *args) -> int:
        n = max((c.pose_floats for c in chars), default=0)
        parts = c_uint32(0)
        _call(fn, self._live(), _handles(chars), len(chars), *args, n, byref(parts))
        self._chars, self._fn, self.parts = list(chars), fn, parts.value
        return self.parts

    def prepare_step(self, characters: Iterable[Character]) -> int:
        """Holds the characters and cuts one model frame of each into parts; returns the count."""
        return self._prepare("rsmt_prepare_step_job", list(characters))

    def prepare_advance(self, characters: Iterable[Character], dt: float) -> int:
        """As :meth:`prepare_step`, for an advance by ``dt`` seconds of engine time."""
        return self._prepare("rsmt_prepare_advance_job", list(characters), c_float(dt))

    def run_part(self, i: int) -> int:
        """Runs part ``i`` on the calling thread; returns its status (0: OK) and never raises: a
        failed part's characters are reported again by :meth:`finish`."""
        return library().rsmt_run_job_part(self._live(), i)

    def finish(self, out: Optional[np.ndarray] = None):
        """Ends the batch once every part has run: returns and raises as :func:`step_batch`.
        Finishing before every part ran raises ``INVALID_ARGUMENT`` (the job stays prepared)."""
        poses, _, flags, statuses = _outputs(self._chars, out)
        s = library().rsmt_finish_job(self._live(), _ptr(poses), flags.ctypes.data_as(POINTER(c_uint32)),
                                      statuses.ctypes.data_as(POINTER(c_uint32)))
        if s != 0 and not statuses.any():
            _check(s, "rsmt_finish_job")  # nothing written: misuse, the job is still prepared
        self._chars, self.parts = [], 0
        return _batch_result(s, self._fn, poses, flags, statuses)

    def _run(self, executor, workers: Optional[int]):
        if executor is not None:
            list(executor.map(self.run_part, range(self.parts)))
            return
        from concurrent.futures import ThreadPoolExecutor
        with ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 1) as ex:
            list(ex.map(self.run_part, range(self.parts)))

    def step(self, characters: Iterable[Character], executor=None, workers: Optional[int] = None,
             out: Optional[np.ndarray] = None):
        """:func:`step_batch` with the parts on ``executor`` (a ``concurrent.futures`` executor),
        or on a new thread pool of ``workers`` threads (default: one per CPU)."""
        self.prepare_step(characters)
        self._run(executor, workers)
        return self.finish(out)

    def advance(self, characters: Iterable[Character], dt: float, executor=None,
                workers: Optional[int] = None, out: Optional[np.ndarray] = None):
        """:func:`advance_batch` with the parts on ``executor`` or a pool, as :meth:`step`."""
        self.prepare_advance(characters, dt)
        self._run(executor, workers)
        return self.finish(out)

    def __repr__(self):
        return f"<rsmt.BatchJob handle={self._h:#x} parts={self.parts}>"


def _handles(chars: Sequence[Character]):
    return (c_uint64 * max(len(chars), 1))(*[c._live() for c in chars])


def prepare_batch(characters: Iterable[Character]):
    """:meth:`Character.prepare` for many characters at once (one run of each network per
    model), e.g. on a worker thread between ``set_target`` and the next step. Characters without a
    pending target are left alone. When some fail, raises :class:`RsmtError` (``PARTIAL``, or the
    failure's status when none was prepared) whose ``statuses`` holds one status per character; a
    failed character's target stays pending."""
    chars = list(characters)
    statuses = np.zeros(len(chars), dtype=np.uint32)
    s = library().rsmt_prepare_batch(_handles(chars), len(chars), statuses.ctypes.data_as(POINTER(c_uint32)))
    if s != 0:
        e = RsmtError(s, _last_error(), "rsmt_prepare_batch")
        e.statuses = statuses
        raise e


def convert_pose(poses, from_convention: Union[str, int], to_convention: Union[str, int]) -> np.ndarray:
    """Converts poses ``(..., n)`` (``n = 10 + 4*k`` for a skeleton of k joints) from one
    coordinate convention into another: positions change axes and units, rotations axes and
    handedness; joint order and rest poses are untouched (:class:`Retarget` maps between
    skeletons). Returns a new array of the same shape."""
    a = _f32(poses, "poses")
    if a.ndim == 0:
        raise RsmtError(STATUS["WRONG_SIZE"], "poses: a scalar, expected (..., n)", "rsmt_convert_pose")
    rows = a.reshape(-1, a.shape[-1])
    out = np.empty_like(rows)
    src, dst = _convention(from_convention), _convention(to_convention)
    for i, r in enumerate(rows):
        _call("rsmt_convert_pose", src, dst, _ptr(r), _ptr(out[i]), r.shape[0])
    return out.reshape(a.shape)


# --- baking to files (the rsmt tool) ----------------------------------------------------------------

class BakeError(Exception):
    """``rsmt bake`` failed. ``code`` is its exit code (2: a bad argument or input file, 1:
    anything else), ``message`` its one-line error."""

    def __init__(self, code: int, message: str):
        self.code = code
        self.message = message
        super().__init__(f"rsmt bake (exit {code}): {message}")


def tool_path() -> Path:
    """The ``rsmt`` command-line tool: ``$RSMT_BIN``, else the one installed beside this
    package's interpreter (the wheel's), else the newer of the repository's ``target/release``
    and ``target/debug`` builds (a stale release build must not shadow a fresh debug one).
    Raises ``OSError`` if none."""
    import sysconfig
    env = os.environ.get("RSMT_BIN")
    if env:
        if not Path(env).is_file():
            raise OSError(f"RSMT_BIN={env} is not a file")
        return Path(env)
    exe = "rsmt.exe" if os.name == "nt" else "rsmt"
    installed = Path(sysconfig.get_path("scripts")) / exe
    if installed.is_file():
        return installed
    builds = [_repo_root() / "target" / d / exe for d in ("release", "debug")]
    found = [p for p in builds if p.is_file()]
    if found:
        return max(found, key=lambda p: p.stat().st_mtime)
    candidates = [installed] + builds
    raise OSError("the rsmt tool was not found: install the package (pip install bindings/python), "
                  "build it with `cargo build` in the repository, or set RSMT_BIN "
                  f"(tried {', '.join(map(str, candidates))})")


def _move(m) -> str:
    return ",".join(f"{float(x):g}" for x in m)


def bake(out: Union[str, Path], *, rig: Union[str, Path, None] = None, skin: Optional[str] = None,
         bundle: Union[str, Path, None] = None, start: Optional[str] = None,
         start_clip: Union[str, Path, None] = None, start_frame: Optional[int] = None,
         target_move: Optional[Sequence[float]] = None, target_clip: Union[str, Path, None] = None,
         target_frame: Optional[int] = None, seconds: Optional[float] = None, style: Optional[str] = None,
         style_clip: Union[str, Path, None] = None, style_frames: Optional[Sequence[Optional[int]]] = None,
         then: Iterable[Sequence[float]] = (), seed: int = 0, noise: float = 1.0, fps: Optional[float] = None,
         weights: str = "f32", mesh: bool = True, preview: Union[str, Path, None] = None) -> str:
    """Bake a transition (or a chain) into ``out`` with ``rsmt bake``; returns its one-line summary.

    ``out`` is ``.bvh`` (the model's skeleton, cm), ``.glb`` or ``.gltf`` (glTF 2.0: the model's
    skeleton with a generated body unless ``mesh=False``, or with ``rig`` your skinned character,
    the file given back with one animation added; ``skin`` picks one of several skins). Starts,
    targets and style clips are built-in names or files (``.bvh`` or glTF animations, read through
    their skin). ``target_move`` and each ``then`` are ``(dx, dz, yaw_deg)`` in the character's own
    frame (metres left and forward, degrees left), ``then`` items optionally with a duration in
    seconds. The other arguments are the tool's options of the same names (``rsmt bake --help``);
    ``bundle`` defaults to the model embedded in the tool. Raises :class:`BakeError` with the
    tool's message on failure.
    """
    import subprocess
    args = [str(tool_path()), "bake", "--out", str(out), "--seed", str(int(seed)), "--noise", f"{float(noise):g}",
            "--weights", weights]
    opts = {"--rig": rig, "--skin": skin, "--bundle": bundle, "--start": start, "--start-clip": start_clip,
            "--start-frame": start_frame, "--target-clip": target_clip, "--target-frame": target_frame,
            "--seconds": seconds, "--style": style, "--style-clip": style_clip, "--fps": fps, "--preview": preview}
    for flag, v in opts.items():
        if v is not None:
            args += [flag, f"{v:g}" if isinstance(v, float) else str(v)]
    if target_move is not None:
        args += ["--target-move", _move(target_move)]
    if style_frames is not None:
        a, b = style_frames
        args += ["--style-frames", f"{'' if a is None else a}:{'' if b is None else b}"]
    for t in then:
        args += ["--then", _move(t)]
    if not mesh:
        args.append("--no-mesh")
    r = subprocess.run(args, capture_output=True, text=True)
    if r.returncode != 0:
        lines = [ln for ln in r.stderr.splitlines() if ln.startswith("error: ")]
        raise BakeError(r.returncode, lines[-1][7:] if lines else r.stderr.strip())
    return r.stdout.strip()
