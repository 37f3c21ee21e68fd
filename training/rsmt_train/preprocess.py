"""Preprocessing: mirroring and re-timing augmentation, take splits, windows, a cache, a report.

Units: cm, frames at the data set's target fps (30). Quaternions x, y, z, w; +Y up.
Phase labels are not made here (they come from the phase autoencoder later).

    python -m rsmt_train.preprocess --dataset bandai --data DIR --cache DIR
"""
from __future__ import annotations

import argparse
import ast
import hashlib
import json
import os
import sys
import time
from collections import defaultdict
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import geometry as g
from .constants import CONTEXT
from .datasets import CONFIGS, DatasetConfig, dataset_files, default_data_dir, load_dataset, sample_frames
from .skeleton import Motion, Skeleton

CACHE_VERSION = 1

# --- mirroring (left/right swapped, reflected) ----------------------------------------------------------

# the reflections a joint frame may need: det -1 diagonal sign matrices, as the diagonal
_CANDIDATES = np.array([[-1, 1, 1], [-1, -1, -1], [1, -1, 1], [1, 1, -1]], dtype=np.float64)


def mirror_axis(skeleton: Skeleton) -> int:
    """World axis (0 = x, 2 = z) normal to the symmetry plane: the rest-offset axis with the largest
    summed left/right difference (as the official RSMT code's `BVH_mod.py` does); the up axis (y) is never used."""
    d = np.zeros(3)
    for a, b in skeleton.mirror:
        d += np.abs(skeleton.offsets[a] - skeleton.offsets[b])
    return 0 if d[0] >= d[2] else 2


def mirror_reflections(skeleton: Skeleton, motions=(), axis=None, max_frames=20000) -> np.ndarray:
    """Per-joint frame reflection D_j (J, 3), a det -1 diagonal: the mirrored global rotation of
    joint j is M G_{m(j)} diag(D_j), M the world reflection. D_j maps each child offset of j onto
    the offset of the mirrored child (o_{m(c)} = D_j o_c), which makes mirrored positions exact.
    Where the offsets leave a choice (a bone's twist: single-child and leaf joints), `motions`
    decide: the candidate under which the take is most symmetric about the character's sagittal
    plane, averaged over frames; without motions the parent's choice, else the world reflection.
    Pairs share one D, so mirroring twice is the identity.
    For Xsens rigs every D_j is the world reflection (x); Bandai Namco's right-side frames are
    behaviour-mirrored: D = (-1, -1, -1) on the limbs, (1, -1, 1) at the hips, (1, 1, -1) up the spine.
    """
    J = skeleton.num_joints
    axis = mirror_axis(skeleton) if axis is None else axis
    world = np.ones(3)
    world[axis] = -1.0
    cands = np.concatenate([world[None], [c for c in _CANDIDATES if not np.array_equal(c, world)]])
    mm = skeleton.mirror_map()
    children = [skeleton.children(j) for j in range(J)]

    # data: global rotation matrices and per-frame sagittal reflections
    G = None
    if motions:
        per = max(1, max_frames // max(1, len(motions)))
        Gs, Ms = [], []
        for m in motions:
            step = max(1, m.num_frames // per)
            pos, rot = skeleton.fk(m.hip_pos[::step], m.local_rot[::step])
            lat = pos[:, skeleton.facing[0]] - pos[:, skeleton.facing[1]]
            lat[:, 1] = 0.0
            n = g.normalize(lat)
            Ms.append(np.eye(3) - 2.0 * n[:, :, None] * n[:, None, :])
            Gs.append(g.quat_to_matrix(rot))
        G = np.concatenate(Gs)  # (N, J, 3, 3)
        Mt = np.concatenate(Ms)  # (N, 3, 3)

    D = np.zeros((J, 3))
    for j in range(J):
        if D[j].any():
            continue
        k = mm[j]
        scale = sum(np.linalg.norm(skeleton.offsets[c]) for c in children[j]) + 1e-9
        res = np.array([sum(np.linalg.norm(skeleton.offsets[mm[c]] - d * skeleton.offsets[c]) for c in children[j])
                        for d in cands])
        ok = np.nonzero(res <= res.min() + 0.01 * scale)[0]
        if len(ok) > 1 and G is not None:
            # trace(G_k^T M_t G_j D): 3 for a perfectly symmetric pose
            X = np.einsum("nab,nac,ncd->nbd", G[:, k], Mt, G[:, j]).mean(0)
            score = [np.sum(np.diag(X) * cands[i]) for i in ok]
            best = ok[int(np.argmax(score))]
        elif len(ok) > 1 and j > 0 and any(np.array_equal(cands[i], D[skeleton.parents[j]]) for i in ok):
            best = next(i for i in ok if np.array_equal(cands[i], D[skeleton.parents[j]]))
        else:
            best = ok[0]
        D[j] = D[k] = cands[best]
    return D


def mirror_motion(motion: Motion, reflections=None, axis=None) -> Motion:
    """Swap left and right and reflect across the world plane normal to `axis` (the data augmentation).

    Global rotations become M G_{m(j)} diag(D_j) (see `mirror_reflections`; computed from the
    motion itself when not given), positions M p_{m(j)}; local rotations follow by IK.
    """
    sk = motion.skeleton
    axis = mirror_axis(sk) if axis is None else axis
    D = mirror_reflections(sk, [motion], axis) if reflections is None else np.asarray(reflections)
    w = np.ones(3)
    w[axis] = -1.0
    _, grot = sk.fk(motion.hip_pos, motion.local_rot)
    Gm = g.quat_to_matrix(grot)[:, sk.mirror_map()]
    Gn = w[:, None] * Gm * D[None, :, None, :]  # M @ G @ diag(D_j)
    q = g.matrix_to_quat(Gn)
    local = g.quat_unroll(sk.global_to_local(q), axis=0)
    meta = dict(motion.meta, augment="mirror")
    return replace(motion, hip_pos=motion.hip_pos * w, local_rot=local, name=motion.name + "~mirror", meta=meta)


# --- re-timing (speed changes, as the official RSMT code's `augmentation.py`) ---------------------------------

def retime_motion(motion: Motion, rng: np.random.Generator) -> Motion:
    """Random crop of D in [T/2, T] frames at a random start; speed factor gamma in [1, 2] when
    D < 0.75 T, else [0.5, 1]; resample the crop to floor(D gamma) frames (slerp local rotations,
    lerp the hips) and truncate to T frames. gamma > 1 slows the motion down."""
    T = motion.num_frames
    d = int(rng.integers(T // 2, T + 1)) if T > 1 else T
    d = max(d, 1)
    s = int(rng.integers(0, T - d + 1))
    gamma = 1.0 + rng.random() if d < 0.75 * T else 0.5 + 0.5 * rng.random()
    n = max(1, int(d * gamma))
    t = s + np.arange(n) * (d / n)
    hip, rot = sample_frames(motion.hip_pos, motion.local_rot, np.minimum(t, s + d - 1))
    hip, rot = hip[:T], g.quat_unroll(rot[:T], axis=0)
    meta = dict(motion.meta, augment="retime", retime={"start": s, "crop": d, "gamma": float(gamma)})
    return replace(motion, hip_pos=hip, local_rot=rot, name=motion.name + "~retime", meta=meta)


# --- splits ---------------------------------------------------------------------------------------

def _take_hash(key: str) -> str:
    return hashlib.sha1(key.encode("utf-8")).hexdigest()


def split_takes(motions, val_fraction=0.1, heldout_styles=()) -> list:
    """'train' / 'val' / 'heldout' per take, deterministic (hash of the source file name).

    Per style, the takes with the smallest hashes go to validation: round(val_fraction * n),
    at least one when the style has >= 2 takes, none with 1. Held-out styles are all 'heldout'.
    """
    heldout = set(heldout_styles)
    by_style = defaultdict(list)
    for i, m in enumerate(motions):
        by_style[m.style].append(i)
    out = ["train"] * len(motions)
    for style, idx in by_style.items():
        if style in heldout:
            for i in idx:
                out[i] = "heldout"
            continue
        n = len(idx)
        n_val = 0 if n < 2 else max(1, int(round(val_fraction * n)))
        ranked = sorted(idx, key=lambda i: _take_hash(motions[i].meta.get("source", motions[i].name)))
        for i in ranked[:n_val]:
            out[i] = "val"
    return out


# --- windows (start, length) in frames ----------------------------------------------------------

def _regular(T: int, length: int, step: int, tail: bool) -> list:
    if T < length:
        return []
    starts = list(range(0, T - length + 1, step))
    if tail and starts[-1] + length < T:
        starts.append(T - length)  # one more window flush with the end so the tail is used
    return [(s, length) for s in starts]


def manifold_windows(T: int, length=61, step=40, tail=True) -> list:
    """61-frame windows, step 40, plus one flush with the end of the take."""
    return _regular(T, length, step, tail)


def sampler_window_length(max_transition: int) -> int:
    return CONTEXT + max_transition + 1


def sampler_windows(T: int, max_transition=40, min_transition=10, step=40, tail=True) -> list:
    """Windows of 10 + L + 1 frames for L up to max_transition; a take shorter than that but with
    at least 10 + min_transition + 1 frames gives one window covering the whole take."""
    W = sampler_window_length(max_transition)
    if T >= W:
        return _regular(T, W, step, tail)
    if T >= sampler_window_length(min_transition):
        return [(0, T)]
    return []


def style_clips(T: int, max_len=120, min_len=30, min_whole=10) -> list:
    """Non-overlapping clips of max_len frames; a remainder of >= min_len frames is one more clip;
    a take shorter than max_len is one clip of the whole take if it has >= min_whole frames."""
    if T < max_len:
        return [(0, T)] if T >= min_whole else []
    out = [(s, max_len) for s in range(0, T - max_len + 1, max_len)]
    rest = T - len(out) * max_len
    if rest >= min_len:
        out.append((T - rest, rest))
    return out


# --- prepared data --------------------------------------------------------------------------------

@dataclass
class Prepared:
    """Every take (originals and augmented copies) concatenated, with window indices.

    Frames of take i are hip_pos[take_start[i] : take_start[i] + take_length[i]] (cm, world) and
    local_rot[...] (x y z w); window arrays are (N, 3) int64 rows (take, start, length).
    """

    skeleton: Skeleton
    fps: float
    hip_pos: np.ndarray  # (F, 3) float32
    local_rot: np.ndarray  # (F, J, 4) float32
    take_start: np.ndarray  # (K,) int64
    take_length: np.ndarray  # (K,) int64
    take_style: np.ndarray  # (K,) int64 index into styles
    take_content: np.ndarray  # (K,) int64 index into contents
    take_name: np.ndarray  # (K,) str
    take_id: np.ndarray  # (K,) str, the take id from the file name
    take_source: np.ndarray  # (K,) str, relative source file
    take_split: np.ndarray  # (K,) str: train / val / heldout
    take_augment: np.ndarray  # (K,) str: '' / mirror / retime
    take_origin: np.ndarray  # (K,) int64: index of the original take (itself for originals)
    styles: tuple
    contents: tuple
    manifold_windows: np.ndarray
    sampler_windows: np.ndarray
    style_clips: np.ndarray
    meta: dict = field(default_factory=dict)

    @property
    def num_takes(self) -> int:
        return len(self.take_start)

    def take_frames(self, i: int, start: int = 0, length: int | None = None):
        """(hip_pos (L, 3), local_rot (L, J, 4)) of take i, frames [start, start + length)."""
        n = int(self.take_length[i]) - start if length is None else length
        a = int(self.take_start[i]) + start
        return self.hip_pos[a:a + n], self.local_rot[a:a + n]

    def take(self, i: int) -> Motion:
        hip, rot = self.take_frames(i)
        return Motion(self.skeleton, hip.astype(np.float64), rot.astype(np.float64), self.fps,
                      name=str(self.take_name[i]), style=self.styles[self.take_style[i]],
                      content=self.contents[self.take_content[i]],
                      meta={"take": str(self.take_id[i]), "source": str(self.take_source[i]),
                            "split": str(self.take_split[i]), "augment": str(self.take_augment[i])})

    def windows(self, kind: str, split: str = "train") -> np.ndarray:
        """Rows of `kind` ('manifold', 'sampler', 'style') whose take is in `split`."""
        w = {"manifold": self.manifold_windows, "sampler": self.sampler_windows, "style": self.style_clips}[kind]
        return w[self.take_split[w[:, 0]] == split] if len(w) else w

    # --- storage ---
    _ARRAYS = ("hip_pos", "local_rot", "take_start", "take_length", "take_style", "take_content", "take_name",
               "take_id", "take_source", "take_split", "take_augment", "take_origin", "manifold_windows",
               "sampler_windows", "style_clips")

    def save(self, path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        sk = self.skeleton.to_manifest(1.0)  # model_per_metre 1: offsets stay in cm
        head = {"skeleton": sk, "fps": self.fps, "styles": list(self.styles), "contents": list(self.contents),
                "meta": self.meta}
        tmp = path.with_name(path.name + f".tmp{os.getpid()}.npz")
        np.savez(tmp, header=np.array(json.dumps(head)), **{k: getattr(self, k) for k in self._ARRAYS})
        os.replace(tmp, path)

    @staticmethod
    def load(path) -> "Prepared":
        with np.load(path, allow_pickle=False) as z:
            head = json.loads(str(z["header"]))
            arrays = {k: z[k] for k in Prepared._ARRAYS}
        return Prepared(skeleton=Skeleton.from_manifest(head["skeleton"], 1.0), fps=head["fps"],
                        styles=tuple(head["styles"]), contents=tuple(head["contents"]), meta=head["meta"], **arrays)


def _windows_array(rows) -> np.ndarray:
    return np.asarray(rows, dtype=np.int64).reshape(-1, 3)


def prepare_motions(motions, heldout_styles=(), augment=True, seed=0, val_fraction=0.1, max_transition=40,
                    sampler_step=40, meta=None) -> Prepared:
    """Split, augment (mirror + re-time every non-held-out take; copies keep their take's split),
    and index windows. The mirror frame reflections are fitted once on all original takes."""
    if not motions:
        raise ValueError("no motions")
    sk = motions[0].skeleton
    splits = split_takes(motions, val_fraction, heldout_styles)
    takes = [(m, s, i) for i, (m, s) in enumerate(zip(motions, splits))]
    D = None
    if augment:
        D = mirror_reflections(sk, motions)
        rng = np.random.default_rng(seed)
        extra = []
        for i, (m, s) in enumerate(zip(motions, splits)):
            if s == "heldout":
                continue
            extra.append((mirror_motion(m, D), s, i))
            extra.append((retime_motion(m, rng), s, i))
        takes += extra
    styles = tuple(sorted({m.style for m in motions}))
    contents = tuple(sorted({m.content for m in motions}))
    lengths = np.array([m.num_frames for m, _, _ in takes], dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    mw, sw, sc = [], [], []
    for k, (m, _, _) in enumerate(takes):
        T = m.num_frames
        mw += [(k, a, n) for a, n in manifold_windows(T)]
        s_rows = [(k, a, n) for a, n in sampler_windows(T, max_transition, step=sampler_step)]
        assert T < sampler_window_length(10) or s_rows, f"take {m.name} ({T} frames) has no sampler window"
        sw += s_rows
        sc += [(k, a, n) for a, n in style_clips(T)]
    prep = Prepared(
        skeleton=sk,
        fps=float(motions[0].fps),
        hip_pos=np.concatenate([m.hip_pos for m, _, _ in takes]).astype(np.float32),
        local_rot=np.concatenate([m.local_rot for m, _, _ in takes]).astype(np.float32),
        take_start=starts,
        take_length=lengths,
        take_style=np.array([styles.index(m.style) for m, _, _ in takes], dtype=np.int64),
        take_content=np.array([contents.index(m.content) for m, _, _ in takes], dtype=np.int64),
        take_name=np.array([m.name for m, _, _ in takes], dtype=str),
        take_id=np.array([str(m.meta.get("take", "")) for m, _, _ in takes], dtype=str),
        take_source=np.array([str(m.meta.get("source", "")) for m, _, _ in takes], dtype=str),
        take_split=np.array([s for _, s, _ in takes], dtype=str),
        take_augment=np.array([m.meta.get("augment", "") for m, _, _ in takes], dtype=str),
        take_origin=np.array([i for _, _, i in takes], dtype=np.int64),
        styles=styles,
        contents=contents,
        manifold_windows=_windows_array(mw),
        sampler_windows=_windows_array(sw),
        style_clips=_windows_array(sc),
        meta=dict(meta or {}),
    )
    prep.meta.update({"heldout_styles": list(heldout_styles), "augment": bool(augment), "seed": int(seed),
                      "val_fraction": val_fraction, "max_transition": max_transition, "sampler_step": sampler_step,
                      "mirror_axis": int(mirror_axis(sk)),
                      "mirror_reflections": None if D is None else D.astype(int).tolist()})
    prep.meta = json.loads(json.dumps(prep.meta, default=str))  # as it reads back from the cache
    return prep


PIPELINE_MODULES = ("bvh.py", "constants.py", "datasets.py", "preprocess.py", "geometry.py", "skeleton.py")


def _code_hash(folder: Path | None = None) -> str:
    """The pipeline's code (PIPELINE_MODULES) as syntax trees without docstrings: a code change
    invalidates caches, a comment, docstring or formatting change does not."""
    h = hashlib.sha256()
    for name in PIPELINE_MODULES:
        tree = ast.parse(((folder or Path(__file__).parent) / name).read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            body = getattr(node, "body", None)
            if (isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and body
                    and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
                    and isinstance(body[0].value.value, str)):
                node.body = body[1:] or [ast.Pass()]
        h.update(name.encode() + b"\0" + ast.dump(tree, include_attributes=False).encode())
    return h.hexdigest()


def fingerprint(cfg: DatasetConfig, data_dir, files, **params) -> str:
    """sha256 of the cache version, pipeline code, config, parameters and (file, size) list."""
    data_dir = Path(data_dir)
    desc = {"version": CACHE_VERSION, "code": _code_hash(), "config": cfg.describe(), "params": params,
            "files": [(f, (data_dir / f).stat().st_size) for f in files]}
    return hashlib.sha256(json.dumps(desc, sort_keys=True, default=str).encode()).hexdigest()


def preprocess(cfg: DatasetConfig, data_dir, cache_dir, heldout_styles=(), augment=True, seed=0, val_fraction=0.1,
               max_transition=40, sampler_step=40) -> Prepared:
    """Load, split, augment and window a data set; cached under cache_dir as
    `{cfg.name}-{fingerprint[:16]}.npz`, reloaded when the fingerprint (file list and sizes,
    config, parameters) matches."""
    data_dir = Path(data_dir)
    files = dataset_files(cfg, data_dir)
    if not files:
        raise FileNotFoundError(f"{cfg.name}: no files match {cfg.globs} under {data_dir}")
    params = {"heldout_styles": sorted(heldout_styles), "augment": bool(augment), "seed": int(seed),
              "val_fraction": val_fraction, "max_transition": max_transition, "sampler_step": sampler_step}
    fp = fingerprint(cfg, data_dir, files, **params)
    path = Path(cache_dir) / f"{cfg.name}-{fp[:16]}.npz"
    if path.exists():
        try:
            return Prepared.load(path)
        except Exception:  # noqa: BLE001 - a damaged cache is rebuilt
            pass
    motions = load_dataset(cfg, data_dir, files)
    loaded = {m.meta["source"] for m in motions}
    meta = {"dataset": cfg.name, "licence": cfg.licence, "fingerprint": fp, "files": len(files),
            "files_loaded": len(motions), "skipped": [f for f in files if f not in loaded],
            "config": cfg.describe()}
    prep = prepare_motions(motions, heldout_styles, augment, seed, val_fraction, max_transition, sampler_step,
                           meta=meta)
    prep.save(path)
    return prep


# --- report ---------------------------------------------------------------------------------------

def report(prep: Prepared) -> str:
    """Counts per style and per content: original takes (by split), then frames, manifold windows,
    sampler windows and style clips over all takes including augmented copies."""
    K = prep.num_takes
    orig = prep.take_augment == ""
    cols = ("takes", "train", "val", "heldout", "frames", "manifold", "sampler", "style")

    def counts(key_of_take):
        rows = defaultdict(lambda: dict.fromkeys(cols, 0))
        for k in range(K):
            r = rows[key_of_take(k)]
            if orig[k]:
                r["takes"] += 1
                r[str(prep.take_split[k])] += 1
            r["frames"] += int(prep.take_length[k])
        for name, arr in (("manifold", prep.manifold_windows), ("sampler", prep.sampler_windows),
                          ("style", prep.style_clips)):
            for k in arr[:, 0]:
                rows[key_of_take(int(k))][name] += 1
        return rows

    def table(title, rows):
        w = max([len(title)] + [len(k) for k in rows]) + 2
        lines = [title.ljust(w) + "".join(c.rjust(9) for c in cols)]
        tot = dict.fromkeys(cols, 0)
        for k in sorted(rows):
            lines.append(k.ljust(w) + "".join(str(rows[k][c]).rjust(9) for c in cols))
            for c in cols:
                tot[c] += rows[k][c]
        lines.append("total".ljust(w) + "".join(str(tot[c]).rjust(9) for c in cols))
        return "\n".join(lines)

    by_style = counts(lambda k: prep.styles[prep.take_style[k]])
    by_content = counts(lambda k: prep.contents[prep.take_content[k]])
    m = prep.meta
    head = (f"dataset {m.get('dataset', '?')}: {int(orig.sum())} takes ({m.get('files', '?')} files, "
            f"{len(m.get('skipped', []))} skipped), {K} with augmented copies, {prep.skeleton.num_joints} joints, "
            f"{prep.fps:g} fps; held-out styles {m.get('heldout_styles', [])}; "
            f"sampler windows 10 + L + 1 frames, L <= {m.get('max_transition', '?')}\n"
            "takes/train/val/heldout count original takes; frames and windows include the mirrored and "
            "re-timed copies")
    return head + "\n\n" + table("style", by_style) + "\n\n" + table("content", by_content)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rsmt_train.preprocess", description=__doc__.split("\n")[0])
    ap.add_argument("--dataset", choices=sorted(CONFIGS), default="bandai")
    ap.add_argument("--data", default=None, help="data directory (default: $RSMT_DATA_DIR or ../shared/data/mocap)")
    ap.add_argument("--cache", default=None, help="cache directory (default: training/.cache)")
    ap.add_argument("--heldout", default="", help="comma-separated styles kept out of training")
    ap.add_argument("--no-augment", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-transition", type=int, default=40)
    a = ap.parse_args(argv)
    data = Path(a.data) if a.data else default_data_dir()
    cache = Path(a.cache) if a.cache else Path(__file__).resolve().parents[1] / ".cache"
    t0 = time.time()
    prep = preprocess(CONFIGS[a.dataset], data, cache, heldout_styles=tuple(s for s in a.heldout.split(",") if s),
                      augment=not a.no_augment, seed=a.seed, max_transition=a.max_transition)
    print(report(prep))
    print(f"\n{time.time() - t0:.1f} s; cache {cache}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
