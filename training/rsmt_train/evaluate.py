"""Evaluation suite: the paper's metrics on what ships, against baselines and ground truth.

    python -m rsmt_train.evaluate --bundle X.rsmt --data DIR [--dataset bandai|100style] --out OUTDIR

Drives the **Rust runtime** through the Python binding (`bindings/python`, package `rsmt`) on
the validation takes of the data given, and writes OUTDIR/report.json, OUTDIR/report.md and
plots. The protocol (windows, conditions, methods, metrics) and its differences from the
reference's `benchmark.py` are in docs/evaluation.md. No torch is needed.

Windows (reference §9): 10 context frames, then L frames whose last is the target (frame
10 + L - 1). A method produces those L frames: the runtime's transition of L model frames, whose
last frame is the network's own attempt at the target.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import features as ft
from . import geometry as g
from . import metrics as mt
from .skeleton import Skeleton

CONTEXT = 10
WINDOW_STEP = 40  # window starts every 40 frames (reference §9)
STYLE_CLIP_FRAMES = 120
DIVERSITY_SEEDS = 10
DIVERSITY_WINDOWS = 200  # diversity samples on at most this many windows per gap (0: all)
METHODS = ("rsmt", "rsmt_gtphase", "interp", "hold", "gt")
METRICS = ("l2p", "l2p_last", "hip_last_cm", "npss", "foot_skate", "diversity", "fmd", "style_acc")
DATASETS = {"bandai": "bandai", "100style": "style100", "style100": "style100"}
ROOT = Path(__file__).resolve().parents[2]


# --- conditions ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class Condition:
    name: str
    gap: int  # L: generated frames; the last one is the attempt at the target (reference §9)
    dt: float = 1.0  # duration scale: the gap becomes round(dt * L) frames, the target stays put
    d: float = 1.0  # target displacement scale (the paper's d)

    @property
    def has_gt(self) -> bool:
        return self.dt == 1.0 and self.d == 1.0

    @property
    def window_frames(self) -> int:
        return CONTEXT + self.gap

    def frames(self, min_frames: int = 1, max_frames: int = 10 ** 6) -> int:
        """Frames a method produces, the last on the target, within the model's duration range."""
        n = int(math.floor(self.dt * self.gap + 0.5))
        return int(min(max(n, min_frames), max_frames))


CONDITIONS = (
    Condition("gap10", 10), Condition("gap20", 20), Condition("gap40", 40),
    Condition("gap40_dt0.5", 40, dt=0.5), Condition("gap40_dt2", 40, dt=2.0),
    Condition("gap40_d2", 40, d=2.0), Condition("gap40_d-1", 40, d=-1.0),
)
CONDITION_BY_NAME = {c.name: c for c in CONDITIONS}
FULL_METRICS = ("l2p", "l2p_last", "hip_last_cm", "npss", "foot_skate")
CONTROL_METRICS = ("l2p_last", "hip_last_cm", "foot_skate")
STYLE_GAP = 40  # style_acc and fmd on the 40-frame gap only (reference: length-40 conditions)


# --- progress -------------------------------------------------------------------------------------

class Progress:
    """tqdm on a terminal, else a line every `every` seconds."""

    def __init__(self, total: int, desc: str, every: float = 10.0, stream=None):
        self.total, self.desc, self.every, self.n = int(total), desc, every, 0
        self.stream = stream or sys.stderr
        self.t0 = self.last = time.time()
        self.bar = None
        if self.stream.isatty():
            try:
                from tqdm import tqdm

                self.bar = tqdm(total=self.total, desc=desc, unit="step", file=self.stream)
            except ImportError:
                pass

    def update(self, k: int = 1):
        self.n += k
        if self.bar is not None:
            self.bar.update(k)
            return
        now = time.time()
        if now - self.last >= self.every:
            self.last = now
            pct = 100.0 * self.n / max(1, self.total)
            print(f"evaluate: {self.desc}: {self.n}/{self.total} ({pct:.0f}%), {now - self.t0:.0f} s",
                  file=self.stream, flush=True)

    def close(self):
        if self.bar is not None:
            self.bar.close()
        else:
            print(f"evaluate: {self.desc}: {self.n}/{self.total} in {time.time() - self.t0:.1f} s",
                  file=self.stream, flush=True)


# --- data -------------------------------------------------------------------------------------------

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


def load_eval_data(dataset: str, data_dir, cache_dir, skel: Skeleton | None = None, scale: float = 100.0) -> EvalData:
    """Preprocess (cached, the training pipeline's own defaults) and check the skeleton.

    A file that cannot be read is skipped with a warning naming it (also on a cache hit, from the
    cache's record); everything else is kept."""
    from .datasets import CONFIGS
    from .preprocess import preprocess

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
    frames, then `gap` frames whose last is the target (reference §9: target index 10 + L - 1)."""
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
    (as the training labels, `train.pae_windows`)."""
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


# --- baselines ----------------------------------------------------------------------------------------------

def interp_method(cd: CondData, skel: Skeleton):
    """Linear hips and slerped local rotations from the last context frame to the target:
    frame k of N (k = 1 .. N) at t = k / N, so the last frame is the target."""
    N = cd.frames
    t = np.arange(1, N + 1) / N  # (N,)
    B, J = cd.ctx_local.shape[:2]
    hip = cd.ctx_hip[:, None] + t[None, :, None] * (cd.target_hip - cd.ctx_hip)[:, None]
    qa = np.broadcast_to(cd.ctx_local[:, None], (B, N, J, 4))
    qb = np.broadcast_to(cd.target_local[:, None], (B, N, J, 4))
    q = g.quat_slerp(qa, qb, np.broadcast_to(t[None, :, None], (B, N, J)))
    return skel.fk(hip, q)


def hold_method(cd: CondData, skel: Skeleton):
    """The last context frame, repeated."""
    N = cd.frames
    gpos, grot = skel.fk(cd.ctx_hip, cd.ctx_local)
    return np.repeat(gpos[:, None], N, axis=1), np.repeat(grot[:, None], N, axis=1)


# --- the runtime driver ---------------------------------------------------------------------------------------

@dataclass
class Job:
    """One transition for the runtime: a character created from `history` (pushed frames), style
    clip `style` (a key of the clip dict), `frames` model frames to `target`."""

    history: np.ndarray  # (10, P)
    target: np.ndarray  # (P,)
    target_prev: np.ndarray  # (P,)
    frames: int
    style: object
    seed: int = 0
    noise_scale: float = 0.0
    phase: np.ndarray | None = None  # initial phase override (rsmt_set_phase)


def binding_available() -> tuple:
    """(True, '') when the `rsmt` Python binding and its library load, else (False, why)."""
    try:
        _import_binding()
        return True, ""
    except Exception as e:  # noqa: BLE001
        return False, f"{type(e).__name__}: {e}"


def _import_binding():
    try:
        import rsmt  # noqa: F401
    except ImportError:
        p = ROOT / "bindings" / "python"
        if (p / "rsmt" / "__init__.py").exists() and str(p) not in sys.path:
            sys.path.insert(0, str(p))
        import rsmt  # noqa: F401
    import rsmt

    for name in ("Model", "Style", "Character", "step_batch"):
        if not hasattr(rsmt, name):
            raise ImportError(f"the rsmt binding has no {name}")
    lib = rsmt.library()  # loads the cdylib ($RSMT_LIB, target/release, target/debug)
    for sym in ("rsmt_create_character", "rsmt_set_target", "rsmt_set_phase", "rsmt_step_batch", "rsmt_create_style"):
        if not hasattr(lib, sym):
            raise ImportError(f"{rsmt.library_path()} has no {sym} (an older build?)")
    return rsmt


def run_rsmt(bundle_path, jobs: list, clips: dict, fps: float, batch: int = 512, backend: str = "rsmt",
             progress: bool = True) -> list:
    """Run every job; returns the generated poses (frames, P) per job, in job order.

    backend "rsmt": the Rust runtime through the `rsmt` binding, characters stepped together with
    `step_batch` (grouped by frames and style length so a batch arrives together).
    backend "reference": the loop of rsmt_train.rollout.ReferenceCharacter vectorised over
    characters, graphs in onnxruntime (for cross-checks and for machines without the library)."""
    if backend == "reference":
        return _run_reference(bundle_path, jobs, clips, progress, batch)
    if backend != "rsmt":
        raise ValueError(f"unknown backend {backend!r}")
    rsmt = _import_binding()
    model = rsmt.Model.load(str(bundle_path))
    styles = {}

    def style_for(key):
        if key not in styles:
            if key[0] == BUILTIN:
                styles[key] = model.builtin_style(key[1])
            else:
                styles[key] = model.create_style(np.ascontiguousarray(clips[key], dtype=np.float32), fps)
        return styles[key]

    def style_len(key):
        return -1 if key[0] == BUILTIN else len(clips[key])

    order = sorted(range(len(jobs)), key=lambda i: (jobs[i].frames, style_len(jobs[i].style)))
    out = [None] * len(jobs)
    bar = Progress(sum(j.frames for j in jobs), "runtime steps") if progress else None
    try:
        for lo in range(0, len(order), batch):
            idx = order[lo:lo + batch]
            chars = []
            try:
                for i in idx:
                    j = jobs[i]
                    ch = rsmt.Character(model, history=np.ascontiguousarray(j.history, dtype=np.float32),
                                        seed=int(j.seed), noise_scale=float(j.noise_scale), style=style_for(j.style))
                    chars.append(ch)
                    if j.phase is not None:
                        ch.set_phase(np.ascontiguousarray(j.phase, dtype=np.float32))
                    ch.set_target(np.ascontiguousarray(j.target, dtype=np.float32), seconds=j.frames / fps,
                                  target_prev=np.ascontiguousarray(j.target_prev, dtype=np.float32))
                n_max = max(jobs[i].frames for i in idx)
                P = len(jobs[idx[0]].target)
                res = np.empty((len(idx), n_max, P), np.float32)
                buf = np.zeros((len(idx), chars[0].pose_floats), np.float32)
                for k in range(n_max):
                    poses, _flags = rsmt.step_batch(chars, out=buf)
                    res[:, k] = poses[:, :P]
                    if bar:
                        bar.update(sum(1 for i in idx if k < jobs[i].frames))
                for r, i in enumerate(idx):
                    out[i] = res[r, :jobs[i].frames].copy()
            finally:
                for ch in chars:
                    ch.close()
    finally:
        for st in styles.values():
            st.close()
        model.close()
        if bar:
            bar.close()
    return out


def _run_reference(bundle_path, jobs, clips, progress=True, batch=512):
    """The reference loop (rsmt_train.rollout.ReferenceCharacter) vectorised over characters:
    the same graphs in onnxruntime, the same features and post-processing, batched. Jobs are
    grouped by frames and style length; ε = N(0, (std·noise_scale)²) from numpy's RNG seeded
    with the job's seed (the runtime draws from its own ChaCha stream)."""
    from .bundle import read_bundle
    from .rollout import ModelInfo, OrtRunner

    b = read_bundle(bundle_path)
    info = ModelInfo(b.manifest)
    runner = OrtRunner(b)
    caches = {}
    for key in {j.style for j in jobs}:
        gpos, grot = ft.pose_to_global(clips[key], info.skel, info.scale)
        caches[key] = runner.run("style", {"clip": ft.style_features(gpos, grot, info.skel)[None]})
    groups = {}
    for i, j in enumerate(jobs):
        groups.setdefault((j.frames, caches[j.style]["film1_keys"].shape[1]), []).append(i)
    out = [None] * len(jobs)
    bar = Progress(sum(j.frames for j in jobs), "reference steps") if progress else None
    for idx in groups.values():
        for lo in range(0, len(idx), batch):
            part = idx[lo:lo + batch]
            res = _reference_group(runner, info, [jobs[i] for i in part], caches, bar)
            for i, r in zip(part, res):
                out[i] = r
    if bar:
        bar.close()
    return out


def _post_batch(p, r6, skel: Skeleton):
    """rsmt_train.post.postprocess over a batch: p (B, 3Jp), r6 (B, 6J) -> X (B, J, 3), q (B, J, 4)."""
    from .post import EPS32, secondary_axis

    B, J = p.shape[0], skel.num_joints
    q = g.sixd_to_quat(r6.reshape(B, J, 6))
    X = np.zeros((B, J, 3))
    X[:, list(skel.pos_joints)] = p.reshape(B, -1, 3)
    predicted = set(skel.pos_joints)
    for j in range(1, J):
        if j not in predicted:
            X[:, j] = X[:, skel.parents[j]] + g.quat_apply(q[:, skel.parents[j]], skel.offsets[j])
    lengths = skel.bone_lengths()
    for j in range(1, J):
        pj = skel.parents[j]
        d = X[:, j] - X[:, pj]
        n = np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), EPS32)
        X[:, j] = X[:, pj] + d / n * lengths[j]
    for j in skel.ik_joints:
        k = skel.children(j)[0]
        d = g.normalize(X[:, k] - X[:, j])
        o = np.broadcast_to(g.normalize(skel.offsets[k]), d.shape)
        a = secondary_axis(skel.offsets[k])
        swing = g.quat_between(o, d)
        t = g.quat_apply(swing, np.broadcast_to(a, d.shape))
        sv = g.quat_apply(q[:, j], np.broadcast_to(a, d.shape))
        sv = sv - np.sum(sv * d, axis=-1, keepdims=True) * d
        q[:, j] = g.normalize(g.quat_mul(g.quat_between(t, sv), swing))
    return skel.fk_from_global(X[:, 0], q), q


def _reference_group(runner, info, jobs, caches, bar):
    skel, scale, d, nz = info.skel, info.scale, info.dims, info.noise
    B, L = len(jobs), jobs[0].frames
    style = {k: np.concatenate([caches[j.style][k] for j in jobs]) for k in caches[jobs[0].style]}
    hist = np.stack([j.history for j in jobs]).astype(np.float64)
    gpos, grot = ft.pose_to_global(hist, skel, scale)  # (B, 10, J, ·)
    yaw, centre = mt.window_frame(gpos[:, -1], skel.facing)

    def canon(gp, gr):
        c = mt.to_window_frame(gp, yaw, centre)
        qy = np.broadcast_to(yaw.reshape((B,) + (1,) * (gr.ndim - 2) + (4,)), gr.shape)
        return ft.pos_rot_features(c, g.quat_mul(qy, gr), skel)

    p, r6 = canon(gpos, grot)
    tg = np.stack([np.stack([j.target_prev, j.target]) for j in jobs]).astype(np.float64)
    tp, tr6 = canon(*ft.pose_to_global(tg, skel, scale))
    s_t = ft.state_features(tp[:, 1], tp[:, 0], tr6[:, 1])
    latent = runner.run("target", {"target": s_t})["target_latent"]
    ctx = np.stack([ft.pae_features(gp, skel) for gp in gpos])
    phase = runner.run("phase", {"context": ctx})["phase"].astype(np.float64)
    for i, j in enumerate(jobs):
        if j.phase is not None:
            phase[i] = np.asarray(j.phase, np.float64).reshape(-1)
    eps = np.stack([np.random.default_rng(j.seed).normal(0.0, nz["std"] * j.noise_scale, 2 * d["enc"])
                    for j in jobs])
    H = d["hidden"]
    h, c = np.zeros((B, H)), np.zeros((B, H))
    fixed = {"target_pos": tp[:, 1], "target_rot": tr6[:, 1], "target_latent": latent, **style}

    def step(pos, vel, rot, ph, h, c, tau):
        lam = ft.noise_lambda(tau, nz["t_zero"], nz["t_period"])
        feeds = {"pos": pos, "vel": vel, "rot": rot, "phase": ph, "h": h, "c": c,
                 "tta_enc": np.broadcast_to(ft.tta_embedding(tau, d["enc"], d["tta_max"]), (B, d["enc"])),
                 "tta_style": np.broadcast_to(ft.tta_embedding(tau, d["style"], d["tta_max"]), (B, d["style"])),
                 "noise": lam * eps, **fixed}
        return runner.run("step", feeds)

    for t in range(1, CONTEXT - 1):
        o = step(p[:, t], p[:, t] - p[:, t - 1], r6[:, t], phase, h, c, L + (CONTEXT - 1) - t)
        h, c = o["h_next"], o["c_next"]
    pos, vel, rot = p[:, -1], p[:, -1] - p[:, -2], r6[:, -1]
    poses = np.empty((B, L, hist.shape[-1]), np.float32)
    inv = g.quat_inv(yaw)
    for k in range(L):
        o = step(pos, vel, rot, phase, h, c, L - k)
        pos, vel, rot = (o[n].astype(np.float64) for n in ("pos_next", "vel_next", "rot_next"))
        phase = o["phase_next"].astype(np.float64)
        h, c = o["h_next"], o["c_next"]
        X, q = _post_batch(pos, rot, skel)
        Xw = g.quat_apply(np.broadcast_to(inv[:, None], X.shape[:-1] + (4,)), X) + centre[:, None]
        qw = g.quat_mul(np.broadcast_to(inv[:, None], q.shape), q)
        poses[:, k] = ft.global_to_pose(Xw, qw, skel, scale)
        if bar:
            bar.update(B)
    return list(poses)


# --- per-window metrics ---------------------------------------------------------------------------------

class Measure:
    """Per-window metric terms of one method on one condition."""

    def __init__(self, cd: CondData, skel: Skeleton, stats_std, classifier=None, ground=0.0):
        self.cd, self.skel, self.std, self.classifier = cd, skel, np.asarray(stats_std, np.float64), classifier
        self.ground = ground  # contact height per foot joint (metrics.contact_heights)
        self.pj = list(skel.pos_joints)
        self.foot = list(skel.foot_joints)

    def canon(self, x):
        return mt.to_window_frame(x, self.cd.yaw, self.cd.centre)

    def __call__(self, gpos, grot, with_style=False) -> dict:
        cd = self.cd
        out = {}
        P = self.canon(gpos[:, :, self.pj])
        if cd.gt_gpos is not None:
            G = self.canon(cd.gt_gpos[:, :, self.pj])
            out["l2p_frames"] = mt.l2p_frames(P, G, self.std)
            out["npss_emd"], out["npss_w"] = mt.npss_quats(cd.gt_grot, grot)
        T = self.canon(cd.target_gpos[:, None, self.pj])
        out["last"] = mt.l2p_frames(P[:, -1:], T, self.std)[:, 0]
        out["hip_last"] = mt.hip_distance_cm(gpos[:, -1, 0], cd.target_hip)
        seq = np.concatenate([cd.ctx_gpos[:, -1:, self.foot], gpos[:, :, self.foot]], axis=1)
        out["skate_num"], out["skate_cnt"] = mt.foot_skate_terms(seq, ground=self.ground)
        if with_style and self.classifier is not None:
            n = self.classifier.clip_frames
            if gpos.shape[1] >= n:
                emb, probs = self.classifier.classify(gpos[:, :n], grot[:, :n], self.skel)
                out["embedding"] = emb
                out["pred_class"] = np.asarray(self.classifier.classes, dtype=object)[np.argmax(probs, axis=-1)]
        return out


def summarise(terms: dict, mask, metrics, gt_terms=None, styles=None, classes=()) -> dict:
    """Aggregate per-window terms over the windows in `mask` into {metric: value}."""
    r = {}
    if not np.any(mask):
        return r
    if "l2p" in metrics and "l2p_frames" in terms:
        r["l2p"] = float(np.mean(terms["l2p_frames"][mask]))
    if "l2p_last" in metrics:
        r["l2p_last"] = float(np.mean(terms["last"][mask]))
    if "hip_last_cm" in metrics:
        r["hip_last_cm"] = float(np.mean(terms["hip_last"][mask]))
    if "npss" in metrics and "npss_emd" in terms:
        r["npss"] = mt.npss_reduce(terms["npss_emd"][mask], terms["npss_w"][mask])
    if "foot_skate" in metrics:
        r["foot_skate"] = mt.foot_skate_reduce(terms["skate_num"][mask], terms["skate_cnt"][mask])
    if "diversity" in metrics and "diversity" in terms:
        dm = mask & np.isfinite(terms["diversity"])  # the windows that have diversity samples
        if np.any(dm):
            r["diversity"] = mt.grouped_mean(terms["diversity"][dm], styles[dm])
    if "style_acc" in metrics and "pred_class" in terms:
        known = mask & np.isin(styles, list(classes))
        if np.any(known):
            r["style_acc"] = mt.style_accuracy(terms["pred_class"][known], styles[known])
    if "fmd" in metrics and "embedding" in terms and gt_terms is not None and "embedding" in gt_terms:
        v, _ = mt.fmd(terms["embedding"][mask], gt_terms["embedding"][mask], styles[mask])
        if np.isfinite(v):
            r["fmd"] = v
    return r


def diversity_subset(n: int, max_windows, seed: int = 0) -> np.ndarray:
    """The windows that get diversity samples: all, or a fixed random subset of `max_windows`."""
    if not max_windows or n <= max_windows:
        return np.arange(n)
    return np.sort(np.random.default_rng([seed, 7]).choice(n, size=max_windows, replace=False))


def metric_set(cond: Condition, method: str) -> tuple:
    if not cond.has_gt:
        return CONTROL_METRICS if method != "gt" else ()
    if method == "gt":
        return ("foot_skate", "style_acc") if cond.gap == STYLE_GAP else ("foot_skate",)
    m = FULL_METRICS
    if method == "rsmt":
        m = m + ("diversity",)
    if cond.gap == STYLE_GAP:
        m = m + ("fmd", "style_acc")
    return m


# --- the whole evaluation -------------------------------------------------------------------------------

def evaluate(bundle_path, data_dir, dataset: str, out_dir, cache_dir=None, backend="rsmt", split="val",
             seed=0, diversity_seeds=DIVERSITY_SEEDS, max_windows=None, batch=512, classifier="default",
             originals_only=False, conditions=None, progress=True, diversity_windows=DIVERSITY_WINDOWS) -> dict:
    from .bundle import read_bundle
    from .rollout import ModelInfo

    t_start = time.time()
    bundle_path = Path(bundle_path)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    b = read_bundle(bundle_path)
    info = ModelInfo(b.manifest)
    skel = info.skel
    std = b.stats["pos_std"]
    cache_dir = Path(cache_dir) if cache_dir else ROOT / "training" / ".cache"
    data = load_eval_data(dataset, data_dir, cache_dir, skel, info.scale)
    prep = data.prep
    if abs(prep.fps - info.fps) > 1e-6:
        raise SystemExit(f"data at {prep.fps} fps, the model at {info.fps}")
    seen_all = set(b.manifest["styles"])
    data_styles = sorted(set(prep.styles))
    seen_styles = [s for s in data_styles if s in seen_all]
    unseen_styles = [s for s in data_styles if s not in seen_all]
    clf = load_classifier(classifier, skel)

    pae_sess = None
    if "pae" in b.graphs:
        import onnxruntime as ort

        so = ort.SessionOptions()
        so.intra_op_num_threads = so.inter_op_num_threads = 1
        pae_sess = ort.InferenceSession(b.graphs["pae"], so, providers=["CPUExecutionProvider"])

    conds = [CONDITION_BY_NAME[c] for c in (conditions or [c.name for c in CONDITIONS])]
    pool = style_clip_pool(data, split, STYLE_CLIP_FRAMES, int(b.manifest.get("style_clip", {}).get("min_frames", 10)))
    lo, hi = info.min_frames, info.max_frames
    windows_by_gap, clips_by_gap = {}, {}
    cds = {}
    for c in conds:
        if c.gap not in windows_by_gap:
            w = limit_windows(make_windows(data, c.gap, split, originals_only), max_windows, seed)
            windows_by_gap[c.gap] = w
            clips_by_gap[c.gap] = assign_style_clips(data, w, pool, split, seed)
        w = windows_by_gap[c.gap]
        if len(w) == 0:
            continue
        cds[c.name] = build_condition(data, c, w, clips_by_gap[c.gap], c.frames(lo, hi), pae_sess)
    if not cds:
        raise SystemExit(f"no evaluation windows: split {split!r} has no take of >= {CONTEXT + 10} frames")

    # contact height of each foot joint: from the ground truth of every evaluated take
    eval_takes = sorted({int(t) for cd in cds.values() for t in cd.windows.take})
    foot = list(skel.foot_joints)
    ground = mt.contact_heights(np.concatenate([data.take(t).gpos[:, foot, 1] for t in eval_takes]))

    # every runtime transition, in one batched run
    clip_poses = {}
    jobs, slots = [], []
    div_sets = {}
    for name, cd in cds.items():
        for i, key in enumerate(cd.clips):
            if key not in clip_poses:
                t, a, n = key
                clip_poses[key] = data.take(t).poses[a:a + n]
        methods = [("rsmt", 0, 0.0, False)]
        if cd.gt_phase is not None:
            methods.append(("rsmt_gtphase", 0, 0.0, True))
        div_idx = None
        if cd.cond.has_gt and "diversity" in metric_set(cd.cond, "rsmt") and diversity_seeds >= 2:
            methods += [(f"div{s}", s, 1.0, False) for s in range(diversity_seeds)]
            div_idx = diversity_subset(len(cd.windows), diversity_windows, seed)
            div_sets[name] = div_idx
        for m, s, ns, use_phase in methods:
            for i in (div_idx if m.startswith("div") else range(len(cd.windows))):
                jobs.append(Job(cd.history[i], cd.target[i], cd.target_prev[i], cd.frames, cd.clips[i],
                                seed=1_000_003 * s + i, noise_scale=ns,
                                phase=cd.gt_phase[i] if use_phase else None))
                slots.append((name, m, i))
    # the built-in style of each seen window's style, by name (the default-model issue's per-style check)
    builtin = set(b.styles) if backend == "rsmt" else set()
    if BUILTIN_COND in cds and builtin:
        cd = cds[BUILTIN_COND]
        for i, st in enumerate(cd.windows.style):
            if st in builtin:
                jobs.append(Job(cd.history[i], cd.target[i], cd.target_prev[i], cd.frames, (BUILTIN, st),
                                seed=i, noise_scale=0.0, phase=None))
                slots.append((BUILTIN_COND, "rsmt_builtin", i))
    print(f"evaluate: {len(jobs)} transitions ({sum(j.frames for j in jobs)} character-steps) over "
          f"{len(cds)} conditions, {len(clip_poses)} style clips; backend {backend}", file=sys.stderr, flush=True)
    t_run = time.time()
    poses = run_rsmt(bundle_path, jobs, clip_poses, info.fps, batch, backend, progress)
    t_run = time.time() - t_run
    gen = {}
    for (name, m, i), p in zip(slots, poses):
        gen.setdefault((name, m), {})[i] = p

    def to_global(d, n):
        arr = np.stack([d[i] for i in range(n)]).astype(np.float64)
        return ft.pose_to_global(arr, skel, info.scale)

    # per-window terms
    terms = {}
    builtin_hip = None
    for name, cd in cds.items():
        B = len(cd.windows)
        meas = Measure(cd, skel, std, clf, ground)
        style_cond = cd.cond.has_gt and cd.cond.gap == STYLE_GAP
        outputs = {}
        for m in ("rsmt", "rsmt_gtphase"):
            if (name, m) in gen:
                outputs[m] = to_global(gen[(name, m)], B)
        if (name, "rsmt_builtin") in gen:
            builtin_hip = builtin_arrival(cd, gen[(name, "rsmt_builtin")], skel, info.scale)
        outputs["interp"] = interp_method(cd, skel)
        outputs["hold"] = hold_method(cd, skel)
        if cd.cond.has_gt:
            outputs["gt"] = (cd.gt_gpos, cd.gt_grot)
        tc = {}
        for m, (gp, gr) in outputs.items():
            tc[m] = meas(gp, gr, with_style=style_cond)
        if (name, "div0") in gen:
            idx = div_sets[name]
            samples = np.stack([ft.pose_to_global(np.stack([gen[(name, f"div{s}")][i] for i in idx]).astype(np.float64),
                                                  skel, info.scale)[0] for s in range(diversity_seeds)])
            d = np.full(B, np.nan)
            d[idx] = mt.diversity_terms(samples)
            tc["rsmt"]["diversity"] = d
        terms[name] = tc

    # aggregate: all, seen, unseen
    def tables(mask_of):
        res = {}
        for name, cd in cds.items():
            mask = mask_of(cd)
            if not np.any(mask):
                continue
            row = {}
            for m, tm in terms[name].items():
                vals = summarise(tm, mask, metric_set(cd.cond, m), terms[name].get("gt"), cd.windows.style,
                                 clf.classes if clf else ())
                if vals:
                    row[m] = vals
            res[name] = {m: row[m] for m in METHODS if m in row}
        return res

    seen_set = set(seen_styles)
    report = {
        "conditions": tables(lambda cd: np.ones(len(cd.windows), bool)),
        "by_group": {
            "seen": {"conditions": tables(lambda cd: np.array([s in seen_set for s in cd.windows.style], bool))},
            "unseen": {"conditions": tables(lambda cd: np.array([s not in seen_set for s in cd.windows.style],
                                                                 bool))},
        },
        "windows": {name: int(len(cd.windows)) for name, cd in cds.items()},
        "data": {"fingerprint": prep.meta.get("fingerprint", ""), "styles": data_styles,
                 "dataset": DATASETS.get(dataset, dataset), "dir": str(data_dir), "split": split,
                 "skipped": data.skipped, "originals_only": bool(originals_only),
                 "windows_by_style": {name: _count(cd.windows.style) for name, cd in cds.items()}},
        "seen_styles": seen_styles,
        "unseen_styles": unseen_styles,
        "by_builtin_style": by_builtin_style(cds.get(BUILTIN_COND), terms.get(BUILTIN_COND, {}), builtin_hip),
        "frames": {name: int(cd.frames) for name, cd in cds.items()},
        "bundle": {"path": str(bundle_path), "name": b.manifest.get("name"),
                   "provenance": {k: b.manifest.get("provenance", {}).get(k)
                                  for k in ("init", "config", "data", "steps", "commit")},
                   "durations": b.manifest.get("durations"), "has_pae": "pae" in b.graphs},
        "backend": backend,
        "classifier": clf.describe() if clf else None,
        "foot_contact_height_cm": {skel.names[j]: float(h) for j, h in zip(foot, ground)},
        "settings": {"seed": seed, "diversity_seeds": diversity_seeds, "diversity_windows": diversity_windows,
                     "max_windows": max_windows,
                     "window_step": WINDOW_STEP, "style_clip_frames": STYLE_CLIP_FRAMES},
        "timing_s": {"runtime": round(t_run, 2), "total": None},
    }
    report["quality_targets"] = quality_targets(report)
    curves = {name: {m: np.mean(t["l2p_frames"], axis=0).tolist() for m, t in terms[name].items() if "l2p_frames" in t}
              for name in cds}
    report["timing_s"]["total"] = round(time.time() - t_start, 2)
    report = _clean(report)
    (out_dir / "report.json").write_text(json.dumps(report, indent=1, allow_nan=False))
    (out_dir / "report.md").write_text(report_markdown(report))
    write_plots(out_dir, report, curves)
    return report


BUILTIN = "builtin"  # style key of a job that uses the bundle's built-in style of that name
BUILTIN_COND = "gap40"


def builtin_arrival(cd: CondData, gen: dict, skel: Skeleton, scale: float) -> dict:
    """{window: hip_last_cm} of the windows run with their style's built-in cache."""
    idx = sorted(gen)
    gpos, _ = ft.pose_to_global(np.stack([gen[i] for i in idx]).astype(np.float64), skel, scale)
    d = mt.hip_distance_cm(gpos[:, -1, 0], cd.target_hip[idx])
    return dict(zip(idx, np.asarray(d, np.float64).tolist()))


def by_builtin_style(cd, terms: dict, builtin_hip: dict | None) -> dict:
    """Per style at gap40: median hip_last_cm with the window's clip (`rsmt`) and with the bundle's
    built-in style of that name (`rsmt_builtin`), and the window count."""
    if cd is None or not builtin_hip:
        return {}
    out = {}
    styles = np.asarray(cd.windows.style)
    for st in sorted(set(styles[list(builtin_hip)])):
        idx = [i for i in builtin_hip if styles[i] == st]
        out[st] = {"windows": len(idx),
                   "rsmt_builtin": {"hip_last_cm_median": float(np.median([builtin_hip[i] for i in idx]))}}
        if "rsmt" in terms:
            out[st]["rsmt"] = {"hip_last_cm_median": float(np.median(np.asarray(terms["rsmt"]["hip_last"])[idx]))}
    return out


def _count(styles) -> dict:
    u, c = np.unique(np.asarray(styles, dtype=str), return_counts=True)
    return {str(a): int(b) for a, b in zip(u, c)}


def _clean(x):
    """NaN/inf -> None, numpy scalars -> Python (JSON without NaN)."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


# --- the style classifier ---------------------------------------------------------------------------

def load_classifier(which, skel: Skeleton):
    """The shipped classifier (or a path); None when absent, switched off, or for another skeleton."""
    if which in (None, "none", ""):
        return None
    from .style_classifier import DEFAULT_ONNX, StyleClassifier

    path = DEFAULT_ONNX if which == "default" else Path(which)
    if not path.exists():
        warnings.warn(f"evaluate: no style classifier at {path}: style_acc and fmd are left out")
        return None
    clf = StyleClassifier(path)
    if not clf.applies_to(skel):
        print(f"evaluate: the style classifier ({path.name}) was trained on another skeleton; "
              "style_acc and fmd are left out", file=sys.stderr)
        return None
    return clf


# --- quality targets ------------------------------------------------------------------------------------

def quality_targets(report: dict) -> list:
    """The issue's targets for the shipped model, each met / not met / n/a (missing numbers)."""
    seen = report["by_group"]["seen"]["conditions"]
    unseen = report["by_group"]["unseen"]["conditions"]

    def get(tab, cond, method, metric):
        v = tab.get(cond, {}).get(method, {}).get(metric)
        return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else v

    out = []

    def add(name, value, bound, ok):
        out.append({"target": name, "value": value, "bound": bound,
                    "status": "n/a" if ok is None else ("met" if ok else "not met")})

    def ratio(a, b, k, name):
        if a is None or b is None:
            add(name, a, None, None)
        else:
            add(name, a, k * b, a <= k * b)

    ratio(get(seen, "gap40", "rsmt", "l2p"), get(seen, "gap40", "interp", "l2p"), 0.7,
          "seen: l2p gap40 <= 0.7 x interp")
    ratio(get(seen, "gap40", "rsmt", "npss"), get(seen, "gap40", "interp", "npss"), 1.0,
          "seen: npss gap40 <= interp")
    ratio(get(seen, "gap40", "rsmt", "foot_skate"), get(seen, "gap40", "gt", "foot_skate"), 1.3,
          "seen: foot_skate gap40 <= 1.3 x gt")
    for c in ("gap40", "gap40_dt0.5", "gap40_dt2", "gap40_d2", "gap40_d-1"):
        v = get(seen, c, "rsmt", "l2p_last")
        add(f"seen: l2p_last {c} <= 0.4", v, 0.4, None if v is None else v <= 0.4)
    ratio(get(seen, "gap40", "rsmt", "l2p"), get(seen, "gap40", "rsmt_gtphase", "l2p"), 1.1,
          "seen: rsmt l2p gap40 <= 1.1 x rsmt_gtphase")
    ratio(get(unseen, "gap40", "rsmt", "l2p"), get(seen, "gap40", "rsmt", "l2p"), 1.3,
          "unseen l2p gap40 <= 1.3 x seen")
    v = get(seen, "gap40", "rsmt", "style_acc")
    add("seen: style_acc gap40 >= 0.7", v, 0.7, None if v is None else v >= 0.7)
    per = report.get("by_builtin_style") or {}
    if per:
        worst = max(per, key=lambda st: per[st]["rsmt_builtin"]["hip_last_cm_median"])
        v = per[worst]["rsmt_builtin"]["hip_last_cm_median"]
        add(f"every built-in style: median hip_last_cm gap40 <= 10 (worst: {worst})", v, 10.0, v <= 10.0)
    return out


# --- report.md and plots --------------------------------------------------------------------------------

def _fmt(v):
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _tables_md(conds: dict, windows: dict) -> list:
    lines = []
    for name in [c.name for c in CONDITIONS]:
        if name not in conds:
            continue
        rows = conds[name]
        cols = [m for m in METRICS if any(m in r for r in rows.values())]
        lines.append(f"**{name}** ({windows.get(name, '?')} windows)\n")
        lines.append("| method | " + " | ".join(cols) + " |")
        lines.append("|---|" + "---|" * len(cols))
        for m in METHODS:
            if m in rows:
                lines.append(f"| {m} | " + " | ".join(_fmt(rows[m].get(c)) for c in cols) + " |")
        lines.append("")
    return lines


def report_markdown(r: dict) -> str:
    bd = r.get("bundle", {})
    L = [f"# Evaluation of `{bd.get('name')}`", "",
         f"Bundle `{bd.get('path')}` (init {bd.get('provenance', {}).get('init')}, config "
         f"{bd.get('provenance', {}).get('config')}), backend **{r.get('backend')}**. "
         f"Data: {r['data'].get('dataset')} at `{r['data'].get('dir')}`, split `{r['data'].get('split')}`, "
         f"fingerprint `{str(r['data'].get('fingerprint'))[:16]}`.",
         f"Seen styles ({len(r['seen_styles'])}): {', '.join(r['seen_styles']) or '–'}. "
         f"Unseen styles ({len(r['unseen_styles'])}): {', '.join(r['unseen_styles']) or '–'}.", ""]
    if r["data"].get("skipped"):
        L += [f"Skipped data files (unreadable): {', '.join(r['data']['skipped'])}", ""]
    L += ["Windows: 10 context frames, a gap of L frames, the target (the frame after the gap). Every method "
          "produces the gap and the arrival frame (frames per condition: "
          + ", ".join(f"{k} {v}" for k, v in r.get("frames", {}).items()) + "). "
          "l2p: normalised positions of the pos joints (bundle statistics), lower is better; npss: ×1 (not ×100); "
          "foot_skate cm/frame; diversity cm²; style_acc a fraction. See docs/evaluation.md.", ""]
    qt = r.get("quality_targets", [])
    if qt:
        L += ["## Quality targets", "", "| target | value | bound | status |", "|---|---|---|---|"]
        for q in qt:
            L.append(f"| {q['target']} | {_fmt(q['value'])} | {_fmt(q['bound'])} | {q['status']} |")
        L.append("")
    L += ["## All styles", ""] + _tables_md(r["conditions"], r["windows"])
    for grp in ("seen", "unseen"):
        c = r["by_group"][grp]["conditions"]
        L += [f"## {grp.capitalize()} styles", ""]
        if c:
            L += _tables_md(c, {k: _group_windows(r, k, grp) for k in c})
        else:
            L += ["(none in this data)", ""]
    per = r.get("by_builtin_style") or {}
    if per:
        L += ["## Arrival per built-in style (gap40)", "",
              "Median distance (cm) of the last frame's hip from the target's, with the window's style clip "
              "(`rsmt`) and with the bundle's built-in style of that name (`rsmt_builtin`).", "",
              "| style | windows | rsmt | rsmt_builtin |", "|---|---|---|---|"]
        for st, v in per.items():
            L.append(f"| {st} | {v['windows']} | {_fmt(v.get('rsmt', {}).get('hip_last_cm_median'))} | "
                     f"{_fmt(v['rsmt_builtin']['hip_last_cm_median'])} |")
        L.append("")
    clf = r.get("classifier")
    if clf:
        L += ["## Style classifier", "",
              f"`{clf.get('path')}`: {len(clf.get('classes', []))} classes, accuracy on real validation clips "
              f"{_fmt(clf.get('accuracy'))} (chance {_fmt(clf.get('chance_level'))}, uniform "
              f"{_fmt(clf.get('chance_uniform'))}), {clf.get('clip_frames')}-frame clips.", ""]
    else:
        L += ["Style classifier: not applied (absent or trained on another skeleton): no style_acc, no fmd.", ""]
    t = r.get("timing_s", {})
    L += [f"Runtime {_fmt(t.get('runtime'))} s, total {_fmt(t.get('total'))} s.", ""]
    return "\n".join(L)


def _group_windows(r, cond, grp):
    styles = set(r["seen_styles"] if grp == "seen" else r["unseen_styles"])
    by = r["data"].get("windows_by_style", {}).get(cond, {})
    return sum(v for k, v in by.items() if k in styles)


def write_plots(out_dir: Path, report: dict, curves: dict):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    written = []
    gaps = [c for c in ("gap10", "gap20", "gap40") if c in curves]
    if gaps:
        fig, axes = plt.subplots(1, len(gaps), figsize=(5 * len(gaps), 3.6), squeeze=False)
        for ax, c in zip(axes[0], gaps):
            for m in METHODS:
                if m in curves[c] and m != "gt":
                    y = curves[c][m]
                    ax.plot(np.arange(1, len(y) + 1), y, label=m)
            ax.set_title(f"{c}: L2P per frame")
            ax.set_xlabel("frame after the context")
            ax.set_ylabel("L2P")
            ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out_dir / "l2p_per_frame.png", dpi=100)
        plt.close(fig)
        written.append(out_dir / "l2p_per_frame.png")
    conds = [c.name for c in CONDITIONS if c.name in report["conditions"]]
    if conds:
        fig, ax = plt.subplots(figsize=(max(6, 1.3 * len(conds)), 3.6))
        width = 0.8 / len(METHODS)
        for k, m in enumerate(METHODS):
            ys = [report["conditions"][c].get(m, {}).get("foot_skate") for c in conds]
            xs = [i + (k - len(METHODS) / 2 + 0.5) * width for i in range(len(conds))]
            ax.bar([x for x, y in zip(xs, ys) if y is not None], [y for y in ys if y is not None], width, label=m)
        ax.set_xticks(range(len(conds)))
        ax.set_xticklabels(conds, fontsize=8)
        ax.set_ylabel("foot skate (cm/frame)")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out_dir / "foot_skate.png", dpi=100)
        plt.close(fig)
        written.append(out_dir / "foot_skate.png")
    return written


# --- CLI -------------------------------------------------------------------------------------------------

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rsmt_train.evaluate", description=__doc__.split("\n")[0],
                                 epilog="Protocol and metrics: docs/evaluation.md")
    ap.add_argument("--bundle", type=Path, required=True, help="the .rsmt bundle to evaluate")
    ap.add_argument("--data", type=Path, default=None, help="data directory (default $RSMT_DATA_DIR or "
                                                            "../shared/data/mocap)")
    ap.add_argument("--dataset", default="bandai", choices=sorted(DATASETS))
    ap.add_argument("--out", type=Path, required=True, help="output directory")
    ap.add_argument("--cache", type=Path, default=None, help="preprocessing cache (default training/.cache)")
    ap.add_argument("--backend", choices=("rsmt", "reference"), default="rsmt",
                    help="rsmt: the Rust runtime via the Python binding (what ships); reference: the Python "
                         "reference loop (rsmt_train.rollout, vectorised, graphs in onnxruntime), for cross-checks")
    ap.add_argument("--split", default="val", help="take split to evaluate on (default val)")
    ap.add_argument("--seed", type=int, default=0, help="style-clip choice and window subsampling")
    ap.add_argument("--diversity-seeds", type=int, default=DIVERSITY_SEEDS, help="noisy samples per window (0: off)")
    ap.add_argument("--diversity-windows", type=int, default=DIVERSITY_WINDOWS,
                    help="diversity on a fixed random subset of at most this many windows per gap (0: all)")
    ap.add_argument("--max-windows", type=int, default=None, help="at most this many windows per gap")
    ap.add_argument("--batch", type=int, default=512, help="characters per step_batch")
    ap.add_argument("--classifier", default="default", help="style classifier ONNX, or 'none'")
    ap.add_argument("--originals-only", action="store_true", help="skip the mirrored and re-timed copies")
    ap.add_argument("--conditions", default="", help="comma-separated subset of " +
                    ", ".join(c.name for c in CONDITIONS))
    a = ap.parse_args(argv)
    from .datasets import default_data_dir

    data = a.data or default_data_dir()
    if a.backend == "rsmt":
        ok, why = binding_available()
        if not ok:
            raise SystemExit(f"the rsmt Python binding is not available ({why}); build the library "
                             "(cargo build --release) or set RSMT_LIB, or use --backend reference")
    conds = [c for c in a.conditions.split(",") if c] or None
    for c in conds or []:
        if c not in CONDITION_BY_NAME:
            raise SystemExit(f"unknown condition {c!r}")
    r = evaluate(a.bundle, data, a.dataset, a.out, a.cache, a.backend, a.split, a.seed, a.diversity_seeds,
                 a.max_windows, a.batch, a.classifier, a.originals_only, conds,
                 diversity_windows=a.diversity_windows)
    print((a.out / "report.md").read_text())
    print(f"wrote {a.out / 'report.json'}, {a.out / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
