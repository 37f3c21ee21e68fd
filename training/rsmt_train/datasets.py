"""Data sets: per-dataset configs and BVH -> `Motion` loading (numpy only).

A `DatasetConfig` says which files to read, which joints to keep, which ancestors of the hips to
fold into them, the position-predicted / foot / facing joints, mirror pairs, frame rates, how
style, content and take come from a file name, and the licence. `load_dataset` turns every file
into a `Motion` on one shared `Skeleton` (joint 0 = hips, parents[j] < j, offsets in cm, +Y up,
right-handed), resampled to `target_fps` (30).

What the data look like (checked on all 530 Bandai Namco files and the 4 100STYLE excerpts):
- Bandai Namco: 22 joints, 6 channels each (X/Y/Z position, Z X Y rotation). `joint_Root` is a
  ground-level root; its rotation channels are 0 in every file and its translation is 0 except in
  4 set-1 `normal` takes (dataset-1_{dash,run,walk-back}_normal_001, walk_normal_002), where it
  carries up to 273 cm of the travel. The Hips position channels hold the hips position relative to
  joint_Root; the Hips OFFSET is an unrelated per-file value (about the first frame) and is ignored.
  On every other joint the position channels are constant and equal to the OFFSET within 9e-6 cm,
  so the OFFSET is the rest offset. The OFFSETs are identical in 526 files; 4 files (the same set-1
  normal takes) have LowerLeg_R = (-39.081, 0, 0) instead of (-39.0811, -0.0023, -0.0402): the
  skeleton takes the per-value median over the files (the majority value), a 0.04 cm difference.
  `_L` joints are on the character's left (in every walk take the L-R hip vector points to the
  left of the travel direction): facing +Z, the character's left is +X.
  The rest pose (all local rotations identity) is not a T-pose: bones lie along the local X axes
  and the right-side joint frames are behaviour-mirrored copies of the left ones (see
  `preprocess.mirror_reflections`). Frames per take: 20 to 481.
- 100STYLE: 23 Xsens joints, root 6 channels (Y X Z), others 3; 60 fps; `Left*` joints are the
  character's left. Frame_Cuts.csv is not in the excerpt: the cut is skipped when it is absent.
"""
from __future__ import annotations

import csv
import glob as _glob
import os
import re
import warnings
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Callable

import numpy as np

from . import geometry as g
from .constants import ROOT
from .bvh import read_bvh
from .skeleton import Motion, Skeleton

STYLE_NAME_RE = re.compile(r"^[a-z0-9][a-z0-9_-]*$")


def default_data_dir() -> Path:
    """$RSMT_DATA_DIR, else <repo root>/../shared/data/mocap."""
    env = os.environ.get("RSMT_DATA_DIR")
    if env:
        return Path(env)
    return ROOT.parent / "shared" / "data" / "mocap"


@dataclass(frozen=True)
class DatasetConfig:
    name: str
    globs: tuple  # file patterns relative to the data dir
    hips: str  # the joint that becomes joint 0
    pos_joints: tuple  # names; the networks predict these positions (hips included); kept in joint order
    foot_joints: tuple  # names: ankles and toes
    facing: tuple  # (left, right) names, e.g. the upper legs
    parse_name: Callable  # relative path (str, '/'-separated) -> dict(style, content, take, set)
    source_fps: float
    target_fps: float = 30.0
    fold_into_hips: tuple = ()  # ancestors of the hips (ground-level roots) folded into the hips
    renames: tuple = ()  # ((file name, new name), ...), applied first
    keep: tuple | None = None  # joint names (after renames) in output order; None = all, file order
    mirror_pairs: tuple | None = None  # ((left, right), ...) names; None = from L/R naming
    hip_height: float | None = None  # offsets[0] = (0, hip_height, 0) cm; None = median of the data
    frame_cuts: str | None = None  # relative path of a 100STYLE-style Frame_Cuts.csv, if any
    licence: str = ""
    ik_joints: tuple = ()  # limb joints re-derived from their child's position in post-processing (bundle.md §6.6)

    def describe(self) -> dict:
        """JSON-able description (callables by qualified name), for fingerprints and provenance."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = f"{v.__module__}.{v.__qualname__}" if callable(v) else v
        return out


# --- name parsing --------------------------------------------------------------------------------

BANDAI_SET1_STYLES = ("normal", "happy", "sad", "angry", "proud", "not-confident", "masculinity", "feminine",
                      "childish", "old", "tired", "active", "musical", "giant", "chimpira")


def parse_bandai_name(rel: str) -> dict:
    """`dataset-N_{content}_{style}_{id}.bvh`. Set-2 styles that also exist in set 1 get `-2`."""
    stem = Path(rel).stem
    parts = stem.split("_")
    if len(parts) != 4 or not re.fullmatch(r"dataset-\d+", parts[0]):
        raise ValueError(f"{rel}: file name is not dataset-N_{{content}}_{{style}}_{{id}}.bvh")
    set_, content, style, take = parts
    style = style.lower()
    if set_ != "dataset-1" and style in BANDAI_SET1_STYLES:
        style = f"{style}-{set_.split('-')[1]}"
    return {"style": style, "content": content.lower(), "take": take, "set": set_}


def parse_style100_name(rel: str) -> dict:
    """`{Style}/{Style}_{CONTENT}.bvh`: style = folder name (lower case), content = the suffix."""
    p = Path(rel)
    style = p.parent.name.lower()
    content = p.stem.rsplit("_", 1)[-1]
    return {"style": style, "content": content, "take": p.stem, "set": "100STYLE"}


# --- the two configs ------------------------------------------------------------------------------

BANDAI = DatasetConfig(
    name="bandai",
    globs=("Bandai-Namco-Research-Motiondataset/Bandai-Namco-Research-Motiondataset-*/data/*.bvh",),
    hips="Hips",
    fold_into_hips=("joint_Root",),
    pos_joints=("Hips", "Head", "UpperArm_L", "UpperArm_R", "LowerArm_L", "LowerArm_R", "Hand_L", "Hand_R",
                "LowerLeg_L", "LowerLeg_R", "Foot_L", "Foot_R", "Toes_L", "Toes_R"),
    foot_joints=("Foot_L", "Toes_L", "Foot_R", "Toes_R"),
    facing=("UpperLeg_L", "UpperLeg_R"),
    ik_joints=("UpperLeg_L", "LowerLeg_L", "Foot_L", "UpperLeg_R", "LowerLeg_R", "Foot_R", "UpperArm_L",
               "LowerArm_L", "UpperArm_R", "LowerArm_R"),
    parse_name=parse_bandai_name,
    source_fps=30.0,
    hip_height=89.4,  # median hips height over all frames of the 530 files, cm
    licence="CC BY-NC 4.0 (Bandai Namco Research Motion Dataset, (c) 2022 Bandai Namco Research Inc.): "
            "non-commercial use only",
)

XSENS23_ORDER = ("Hips", "LeftHip", "LeftKnee", "LeftAnkle", "LeftToe", "RightHip", "RightKnee", "RightAnkle",
                 "RightToe", "Chest", "Chest2", "Chest3", "Chest4", "Neck", "Head", "LeftCollar", "LeftShoulder",
                 "LeftElbow", "LeftWrist", "RightCollar", "RightShoulder", "RightElbow", "RightWrist")

STYLE100 = DatasetConfig(
    name="style100",
    globs=("100STYLE/*/*.bvh",),
    hips="Hips",
    keep=XSENS23_ORDER,  # the 23-joint order of the model's skeleton (docs/bundle.md §3)
    pos_joints=("Hips", "LeftKnee", "LeftAnkle", "LeftToe", "RightKnee", "RightAnkle", "RightToe", "Head",
                "LeftShoulder", "LeftElbow", "LeftWrist", "RightShoulder", "RightElbow", "RightWrist"),
    foot_joints=("LeftAnkle", "LeftToe", "RightAnkle", "RightToe"),
    facing=("LeftHip", "RightHip"),
    ik_joints=("LeftHip", "LeftKnee", "LeftAnkle", "RightHip", "RightKnee", "RightAnkle", "LeftShoulder",
               "LeftElbow", "RightShoulder", "RightElbow"),
    parse_name=parse_style100_name,
    source_fps=60.0,
    hip_height=97.7,  # median hips height of the 4 Neutral excerpts, cm
    frame_cuts="100STYLE/Frame_Cuts.csv",
    licence="CC BY 4.0 (The 100STYLE Dataset - Ian Mason)",
)

CONFIGS = {"bandai": BANDAI, "style100": STYLE100}


# --- helpers ---------------------------------------------------------------------------------------

_LR_PATTERNS = (  # (left, right, where): where is 'suffix', 'prefix' or 'any'
    ("_L", "_R", "suffix"), ("_l", "_r", "suffix"), (".L", ".R", "suffix"), ("Left", "Right", "any"),
    ("left", "right", "any"), ("L_", "R_", "prefix"), ("l_", "r_", "prefix"), ("L", "R", "prefix"),
)


def auto_mirror_pairs(names) -> tuple:
    """Left/right pairs from names (`_L`/`_R`, `Left`/`Right`, `L`/`R` prefixes, ...), left first."""
    names = list(names)
    pairs, used = [], set()
    for n in names:
        if n in used:
            continue
        for left, right, where in _LR_PATTERNS:
            if where == "suffix" and n.endswith(left):
                other = n[: -len(left)] + right
            elif where == "prefix" and n.startswith(left):
                other = right + n[len(left):]
            elif where == "any" and left in n:
                other = n.replace(left, right)
            else:
                continue
            if other in names and other != n and other not in used:
                pairs.append((n, other))
                used.update((n, other))
                break
    return tuple(pairs)


def sample_frames(hip_pos, local_rot, t):
    """Sample a take at fractional frame indices t (K,): lerp the hips, slerp the local rotations."""
    t = np.clip(np.asarray(t, dtype=np.float64), 0.0, hip_pos.shape[0] - 1)
    i0 = np.floor(t).astype(np.int64)
    i1 = np.minimum(i0 + 1, hip_pos.shape[0] - 1)
    w = t - i0
    hip = hip_pos[i0] * (1.0 - w[:, None]) + hip_pos[i1] * w[:, None]
    rot = g.quat_slerp(local_rot[i0], local_rot[i1], np.broadcast_to(w[:, None], (len(t), local_rot.shape[1])))
    return hip, rot


def resample_fps(hip_pos, local_rot, src_fps: float, dst_fps: float):
    """Change the frame rate: keep every k-th frame when src/dst is an integer k, else interpolate."""
    ratio = src_fps / dst_fps
    k = int(round(ratio))
    if k >= 1 and abs(ratio - k) < 1e-3 * k:
        return hip_pos[::k], local_rot[::k]
    T = hip_pos.shape[0]
    t = np.arange(0.0, T - 1 + 1e-9, ratio)
    return sample_frames(hip_pos, local_rot, t)


def read_frame_cuts(path) -> dict:
    """Frame_Cuts.csv -> {(style lower, content): (start, stop)} in source frames, [start, stop)."""
    cuts = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            style = (row.get("STYLE_NAME") or "").strip().lower()
            for key, val in row.items():
                if key and key.endswith("_START"):
                    content = key[: -len("_START")]
                    a, b = val, row.get(content + "_STOP")
                    try:
                        cuts[(style, content)] = (int(float(a)), int(float(b)))
                    except (TypeError, ValueError):
                        pass  # N/A: no such take
    return cuts


def dataset_files(cfg: DatasetConfig, data_dir) -> list:
    """Sorted relative paths ('/'-separated) of the config's files under data_dir."""
    data_dir = Path(data_dir)
    out = set()
    for pat in cfg.globs:
        for p in _glob.glob(str(data_dir / pat)):
            out.add(Path(p).relative_to(data_dir).as_posix())
    return sorted(out)


@dataclass
class _Take:
    hip_pos: np.ndarray
    local_rot: np.ndarray
    names: tuple
    parents: tuple
    offsets: np.ndarray
    meta: dict = field(default_factory=dict)


def convert_bvh(cfg: DatasetConfig, bvh) -> _Take:
    """One BVH (BvhData) -> hips world transform + local rotations of the kept joints (source fps)."""
    names = list(bvh.names)
    ren = dict(cfg.renames)
    names = [ren.get(n, n) for n in names]
    if cfg.hips not in names:
        raise ValueError(f"{bvh.source}: no hips joint {cfg.hips!r}")
    h = names.index(cfg.hips)
    chain = []
    p = int(bvh.parents[h])
    while p >= 0:
        chain.append(p)
        p = int(bvh.parents[p])
    chain = chain[::-1]  # root first
    if {names[a] for a in chain} != set(cfg.fold_into_hips):
        raise ValueError(f"{bvh.source}: hips ancestors {[names[a] for a in chain]} != fold_into_hips "
                         f"{list(cfg.fold_into_hips)}")
    for a in chain:
        kids = [k for k in range(len(names)) if bvh.parents[k] == a]
        if any(k not in chain and k != h for k in kids):
            raise ValueError(f"{bvh.source}: folded joint {names[a]!r} has children besides the hips chain")

    # hips world transform = (folded ancestors) o (hips local), per frame
    T = bvh.num_frames
    pos = np.zeros((T, 3))
    rot = g.quat_identity((T,))
    for a in chain + [h]:
        pos = pos + g.quat_apply(rot, bvh.positions[:, a])
        rot = g.quat_mul(rot, bvh.rotations[:, a])

    # descendants of the hips, file order
    desc = [h]
    for j in range(h + 1, len(names)):
        if int(bvh.parents[j]) in desc:
            desc.append(j)
    if cfg.keep is not None:
        missing = [n for n in cfg.keep if n not in names]
        if missing:
            raise ValueError(f"{bvh.source}: joints {missing} not in the file")
        kept = [names.index(n) for n in cfg.keep]
        if kept[0] != h:
            raise ValueError(f"{bvh.source}: keep must start with the hips {cfg.hips!r}")
    else:
        kept = desc
    kept_set = set(kept)
    for j in kept:
        if j not in desc:
            raise ValueError(f"{bvh.source}: kept joint {names[j]!r} is not below the hips")
    # a kept joint needs a kept parent (a dropped joint in between would lose its rotation)
    for j in kept[1:]:
        if int(bvh.parents[j]) not in kept_set:
            raise ValueError(f"{bvh.source}: cannot drop {names[int(bvh.parents[j])]!r}: {names[j]!r} below it is kept")
    # parents[j] < j: if the keep order violates it, order depth-first, siblings by keep order
    rank = {j: i for i, j in enumerate(kept)}
    par = {j: int(bvh.parents[j]) for j in kept}
    if any(par[j] not in rank or rank[par[j]] >= rank[j] for j in kept[1:]):
        order = []

        def visit(j):
            order.append(j)
            for c in sorted((c for c in kept if par[c] == j), key=rank.get):
                visit(c)

        visit(h)
        kept = order
        rank = {j: i for i, j in enumerate(kept)}
    parents = tuple([-1] + [rank[par[j]] for j in kept[1:]])
    offsets = bvh.offsets[kept].copy()
    local = bvh.rotations[:, kept].copy()
    local[:, 0] = rot
    # how far the translations of the other joints stray from their OFFSET (cm)
    dev = float(np.abs(bvh.positions[:, kept[1:]] - bvh.offsets[None, kept[1:]]).max()) if len(kept) > 1 else 0.0
    return _Take(pos, local, tuple(names[j] for j in kept), parents, offsets,
                 {"translation_dev_cm": dev})


def build_skeleton(cfg: DatasetConfig, names, parents, offsets, hip_height: float) -> Skeleton:
    names = tuple(names)

    def idx(n):
        if n not in names:
            raise ValueError(f"{cfg.name}: joint {n!r} not in the skeleton {names}")
        return names.index(n)

    offsets = np.array(offsets, dtype=np.float64)
    offsets[0] = (0.0, float(hip_height), 0.0)
    pairs = cfg.mirror_pairs if cfg.mirror_pairs is not None else auto_mirror_pairs(names)
    mirror = tuple(sorted((idx(a), idx(b)) for a, b in pairs))
    pos = tuple(sorted(idx(n) for n in cfg.pos_joints))
    foot = tuple(sorted(idx(n) for n in cfg.foot_joints))
    return Skeleton(names=names, parents=tuple(int(p) for p in parents), offsets=offsets, pos_joints=pos,
                    foot_joints=foot, mirror=mirror, facing=(idx(cfg.facing[0]), idx(cfg.facing[1])),
                    ik_joints=tuple(sorted(idx(n) for n in cfg.ik_joints)))


def load_dataset(cfg: DatasetConfig, data_dir=None, files=None) -> list:
    """Read every file of the config into a `Motion` at `cfg.target_fps` on one shared `Skeleton`.

    A file that fails to read or convert is skipped with a warning naming it. The skeleton's
    offsets are the per-value median over the files (offsets[0] = (0, hip_height, 0)).
    Motion.meta: take, set, source (relative path), source_fps, source_frames.
    """
    data_dir = Path(data_dir) if data_dir is not None else default_data_dir()
    files = dataset_files(cfg, data_dir) if files is None else list(files)
    cuts = {}
    if cfg.frame_cuts and (data_dir / cfg.frame_cuts).exists():
        cuts = read_frame_cuts(data_dir / cfg.frame_cuts)
    takes = []
    for rel in files:
        try:
            info = cfg.parse_name(rel)
            if not STYLE_NAME_RE.match(info["style"]):
                raise ValueError(f"style name {info['style']!r} does not match {STYLE_NAME_RE.pattern}")
            b = read_bvh(data_dir / rel)
            t = convert_bvh(cfg, b)
            if takes and (t.names != takes[0][1].names or t.parents != takes[0][1].parents):
                raise ValueError(f"joints {t.names} differ from the first file's {takes[0][1].names}")
            hip, rot = t.hip_pos, t.local_rot
            key = (info["style"], info["content"])
            if cuts:
                if key in cuts:
                    a, z = cuts[key]
                    hip, rot = hip[a:z], rot[a:z]
                else:
                    warnings.warn(f"{cfg.name}: {rel}: no Frame_Cuts row for {key}; using the whole take")
            fps = b.fps
            if abs(fps - cfg.source_fps) > 1e-3 * cfg.source_fps:
                warnings.warn(f"{cfg.name}: {rel}: {fps:.4f} fps, the config says {cfg.source_fps}")
            else:
                fps = cfg.source_fps
            hip, rot = resample_fps(hip, rot, fps, cfg.target_fps)
            if hip.shape[0] < 1:
                raise ValueError("no frames")
            t.hip_pos, t.local_rot = hip, g.quat_unroll(rot, axis=0)
            t.meta.update({"take": info["take"], "set": info["set"], "source": rel, "source_fps": fps,
                           "source_frames": b.num_frames})
            takes.append((info, t))
        except Exception as e:  # noqa: BLE001 - a bad file must not stop the data set
            warnings.warn(f"{cfg.name}: skipping {rel}: {e}")
    if not takes:
        return []
    offs = np.stack([t.offsets for _, t in takes])
    med = np.median(offs, axis=0)
    far = [t.meta["source"] for _, t in takes if np.abs(t.offsets[1:] - med[1:]).max() > 0.5]
    if far:
        warnings.warn(f"{cfg.name}: {len(far)} files have offsets > 0.5 cm from the median, e.g. {far[:3]}")
    hip_h = cfg.hip_height
    if hip_h is None:
        hip_h = float(np.median(np.concatenate([t.hip_pos[:, 1] for _, t in takes])))
    first = takes[0][1]
    skel = build_skeleton(cfg, first.names, first.parents, med, hip_h)
    return [
        Motion(skeleton=skel, hip_pos=t.hip_pos, local_rot=t.local_rot, fps=cfg.target_fps,
               name=Path(t.meta["source"]).stem, style=info["style"], content=info["content"], meta=t.meta)
        for info, t in takes
    ]
