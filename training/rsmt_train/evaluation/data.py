"""Evaluation data: prepared takes on the evaluation skeleton, windows, style clips, and the
per-condition arrays every method and metric reads (numpy)."""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import features as ft
from .. import metrics as mt
from ..constants import CONTEXT, MODEL_PER_METRE, STYLE_CLIP_FRAMES
from ..datasets import CONFIGS
from ..preprocess import preprocess
from ..skeleton import Skeleton
from .protocol import DATASETS, WINDOW_STEP, Condition


# --- takes ------------------------------------------------------------------------------------------

@dataclass
class TakeArrays:
    gpos: np.ndarray  # (T, J, 3) world cm
    grot: np.ndarray  # (T, J, 4) world global rotations
    hip: np.ndarray  # (T, 3) cm
    local: np.ndarray  # (T, J, 4) local rotations, joint 0 world
    poses: np.ndarray  # (T, 10 + 4J) metres, native (bundle.md §6.1)
    pae: np.ndarray  # (T, 3J): displacement ending at each frame (row 0 repeats row 1)


@dataclass
class EvalData:
    """Prepared takes (rsmt_train.preprocess) with per-take arrays on the evaluation skeleton."""

    prep: object  # preprocess.Prepared
    skel: Skeleton  # the skeleton every method is measured on (the bundle's when one is given)
    scale: float  # model units per metre
    skipped: list = field(default_factory=list)
    _takes: dict = field(default_factory=dict)

    def take(self, i: int) -> TakeArrays:
        i = int(i)
        if i not in self._takes:
            hip, rot = self.prep.take_frames(i)
            hip = hip.astype(np.float64)
            rot = rot.astype(np.float64)
            gpos, grot = self.skel.fk(hip, rot)
            poses = ft.global_to_pose(gpos, grot, self.skel, self.scale)
            d = ft.pae_features(gpos, self.skel) if len(hip) > 1 else np.zeros((1, 3 * self.skel.num_joints))
            pae = np.concatenate([d[:1], d], axis=0)
            self._takes[i] = TakeArrays(gpos, grot, hip, rot, poses, pae)
        return self._takes[i]

    def style_of(self, i: int) -> str:
        return self.prep.styles[int(self.prep.take_style[int(i)])]


def load_eval_data(dataset: str, data_dir, cache_dir, skel: Skeleton | None = None,
                   scale: float = MODEL_PER_METRE) -> EvalData:
    """Preprocess (cached, the training pipeline's own defaults) and check the skeleton.

    A file that cannot be read is skipped with a warning naming it (also on a cache hit, from the
    cache's record); everything else is kept."""
    name = DATASETS.get(dataset, dataset)
    if name not in CONFIGS:
        raise SystemExit(f"unknown dataset {dataset!r}; choose one of {', '.join(sorted(DATASETS))}")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        prep = preprocess(CONFIGS[name], Path(data_dir), Path(cache_dir))
    said = []
    for w in caught:
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        said.append(str(w.message))
    skipped = list(prep.meta.get("skipped", []))
    for f in skipped:
        if not any(f in s for s in said):
            warnings.warn(f"evaluate: data file {f} could not be read and was skipped (cached)")
    if skel is None:
        skel = prep.skeleton
    elif tuple(skel.names) != tuple(prep.skeleton.names) or tuple(skel.parents) != tuple(prep.skeleton.parents):
        raise SystemExit(f"the data's skeleton ({len(prep.skeleton.names)} joints: {prep.skeleton.names[:4]}...) "
                         f"is not the bundle's ({len(skel.names)} joints: {skel.names[:4]}...); "
                         "evaluate on data of the skeleton the model was trained on")
    return EvalData(prep, skel, scale, skipped)


# --- windows and style clips -------------------------------------------------------------------------

@dataclass
class Windows:
    take: np.ndarray  # (B,) take index
    start: np.ndarray  # (B,) first context frame in the take
    style: np.ndarray  # (B,) style names

    def __len__(self):
        return len(self.take)

    def subset(self, idx):
        return Windows(self.take[idx], self.start[idx], self.style[idx])


def make_windows(data: EvalData, gap: int, split: str = "val", originals_only: bool = False,
                 step: int = WINDOW_STEP) -> Windows:
    """Windows of 10 + gap frames starting every `step` frames in the takes of `split`: 10 context
    frames, then `gap` frames whose last is the target (docs/evaluation.md: target index 10 + L - 1)."""
    prep = data.prep
    W = CONTEXT + gap
    takes, starts = [], []
    for i in range(prep.num_takes):
        if prep.take_split[i] != split or (originals_only and prep.take_augment[i]):
            continue
        T = int(prep.take_length[i])
        for s in range(0, T - W + 1, step):
            takes.append(i)
            starts.append(s)
    takes = np.asarray(takes, dtype=np.int64)
    return Windows(takes, np.asarray(starts, dtype=np.int64),
                   np.array([data.style_of(t) for t in takes], dtype=object))


def limit_windows(w: Windows, max_windows: int | None, seed: int = 0) -> Windows:
    if not max_windows or len(w) <= max_windows:
        return w
    idx = np.sort(np.random.default_rng(seed).choice(len(w), size=max_windows, replace=False))
    return w.subset(idx)


def style_clip_pool(data: EvalData, split: str = "val", frames: int = STYLE_CLIP_FRAMES, min_frames: int = 10):
    """Per style, candidate clips (take, start, length): the middle `frames` frames of every take
    of the style that is not a re-timed copy, or the whole take if shorter (>= min_frames)."""
    prep = data.prep
    pool = {}
    for i in range(prep.num_takes):
        if prep.take_augment[i] == "retime":
            continue
        T = int(prep.take_length[i])
        if T < min_frames:
            continue
        n = min(frames, T)
        pool.setdefault(data.style_of(i), []).append((i, (T - n) // 2, n, str(prep.take_split[i])))
    return pool


def assign_style_clips(data: EvalData, w: Windows, pool: dict, split: str = "val", seed: int = 0) -> list:
    """One clip per window, drawn with a seeded RNG per (take, start): from other takes of the same
    style (another original take, not a copy of the window's), of `split` where there are any, else
    of any split; the window's own take only when the style has no other."""
    prep = data.prep
    out = []
    for t, s, st in zip(w.take, w.start, w.style):
        origin = prep.take_origin[t]
        cands = [c for c in pool.get(st, []) if prep.take_origin[c[0]] != origin]
        same = [c for c in cands if c[3] == split]
        cands = same or cands or [c for c in pool.get(st, [])]
        if not cands:
            raise SystemExit(f"style {st!r} has no style clip")
        rng = np.random.default_rng([seed, int(t), int(s)])
        c = cands[int(rng.integers(len(cands)))]
        out.append(c[:3])
    return out


# --- per-condition window arrays ------------------------------------------------------------------------

@dataclass
class CondData:
    cond: Condition
    windows: Windows
    frames: int  # N: frames a method produces
    history: np.ndarray  # (B, 10, P) poses of the context
    target: np.ndarray  # (B, P)
    target_prev: np.ndarray  # (B, P)
    ctx_gpos: np.ndarray  # (B, 10, J, 3)
    ctx_hip: np.ndarray  # (B, 3) last context frame
    ctx_local: np.ndarray  # (B, J, 4) last context frame
    target_gpos: np.ndarray  # (B, J, 3) (moved under d)
    target_hip: np.ndarray  # (B, 3)
    target_local: np.ndarray  # (B, J, 4)
    yaw: np.ndarray  # (B, 4) L2P frame (ground-truth frame 10)
    centre: np.ndarray  # (B, 3)
    clips: list  # (take, start, length) style clip per window
    gt_gpos: np.ndarray | None = None  # (B, N, J, 3) frames 10 .. 10 + L
    gt_grot: np.ndarray | None = None
    gt_phase: np.ndarray | None = None  # (B, 2P) PAE phase at the last context frame


def pae_window(data: EvalData, take: int, centre: int, width: int = 61) -> np.ndarray:
    """(3J, width) displacement window centred on a frame, edge-padded, mean removed per channel
    (as the training labels, `train_data.pae_windows`)."""
    a = data.take(take)
    half = width // 2
    idx = np.clip(np.arange(centre - half, centre + half + 1), 0, len(a.pae) - 1)
    x = a.pae[idx].T
    return x - x.mean(axis=1, keepdims=True)


def build_condition(data: EvalData, cond: Condition, w: Windows, clips: list, frames: int,
                    pae_session=None) -> CondData:
    skel, scale = data.skel, data.scale
    L = cond.gap
    tgt = CONTEXT + L - 1  # the target frame; the hip shift of d is measured against frame 10
    hist, tp, tpp, cg, ch, cl, tg, th, tl, g10, ggp, ggr = ([] for _ in range(12))
    for t, s in zip(w.take, w.start):
        a = data.take(t)
        s = int(s)
        hist.append(a.poses[s:s + CONTEXT])
        shift = np.zeros(3)
        if cond.d != 1.0:
            dv = (cond.d - 1.0) * (a.hip[s + tgt] - a.hip[s + CONTEXT])
            shift[[0, 2]] = dv[[0, 2]]
        tpos = a.gpos[s + tgt - 1:s + tgt + 1] + shift
        tpose = ft.global_to_pose(tpos, a.grot[s + tgt - 1:s + tgt + 1], skel, scale)
        tpp.append(tpose[0])
        tp.append(tpose[1])
        cg.append(a.gpos[s:s + CONTEXT])
        ch.append(a.hip[s + CONTEXT - 1])
        cl.append(a.local[s + CONTEXT - 1])
        tg.append(tpos[1])
        th.append(a.hip[s + tgt] + shift)
        tl.append(a.local[s + tgt])
        g10.append(a.gpos[s + CONTEXT])
        if cond.has_gt:
            ggp.append(a.gpos[s + CONTEXT:s + CONTEXT + frames])
            ggr.append(a.grot[s + CONTEXT:s + CONTEXT + frames])
    yaw, centre = mt.window_frame(np.stack(g10), skel.facing)
    cd = CondData(cond, w, frames, np.stack(hist), np.stack(tp), np.stack(tpp), np.stack(cg), np.stack(ch),
                  np.stack(cl), np.stack(tg), np.stack(th), np.stack(tl), yaw, centre, clips)
    if cond.has_gt:
        cd.gt_gpos, cd.gt_grot = np.stack(ggp), np.stack(ggr)
    if pae_session is not None:
        x = np.stack([pae_window(data, t, int(s) + CONTEXT - 1) for t, s in zip(w.take, w.start)])
        out = []
        for i in range(0, len(x), 512):
            out.append(pae_session.run(["phase"], {"window": x[i:i + 512].astype(np.float32)})[0])
        cd.gt_phase = np.concatenate(out).astype(np.float64)
    return cd
