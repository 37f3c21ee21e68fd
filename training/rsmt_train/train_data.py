"""Training data: prepared takes with their global poses, PAE inputs, style features and phase
labels, and the windows the stages cut from them (numpy, no torch; `batches.py` makes tensors).

Frames of all takes are stacked: take t covers rows `prep.take_start[t]` .. `+ take_length[t]`.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import augment
from . import features as ft
from . import geometry as g
from .constants import UP
from .datasets import CONFIGS as DATASETS
from .pack import load_pack
from .preprocess import Prepared, preprocess


@dataclass
class TrainData:
    """Prepared takes plus per-frame global positions/rotations (world, cm), float32."""

    prep: Prepared
    gpos: np.ndarray  # (F, J, 3)
    grot: np.ndarray  # (F, J, 4)
    pae: np.ndarray  # (F, 3J): displacement ending at each frame (row 0 of a take repeats row 1)
    style_feat: list  # per take: (C, T-1) un-normalised style-encoder columns
    train_takes: np.ndarray
    val_takes: np.ndarray
    labels: dict | None = None  # "phase" (F, 2P), "amp" (F, P), "freq" (F, P)
    pae_state: dict | None = None  # a data pack's phase autoencoder (state dict key -> array), which made `labels`

    @property
    def skel(self):
        return self.prep.skeleton


def load_data(dataset: str, data_dir: Path, cache: Path, heldout=()) -> TrainData:
    """The data set from its preprocessing cache directory, or from a data pack when `cache` is a
    file (rsmt_train.pack; its labels come with it)."""
    if Path(cache).is_file():
        prep, labels, pae = load_pack(cache)
        if prep.meta.get("dataset", dataset) != dataset or sorted(prep.meta["heldout_styles"]) != sorted(heldout):
            raise SystemExit(f"{cache} holds {prep.meta.get('dataset')} with held-out styles "
                             f"{prep.meta['heldout_styles']}, not {dataset} with {list(heldout)}")
        data = train_data(prep)
        data.labels, data.pae_state = labels, pae
        return data
    cfg = DATASETS[dataset]
    return train_data(preprocess(cfg, data_dir, cache, heldout_styles=tuple(heldout)))


def train_data(prep: Prepared) -> TrainData:
    """Global positions and rotations, PAE inputs and style features of every prepared take."""
    skel = prep.skeleton
    gpos = np.empty(prep.hip_pos.shape[:1] + (skel.num_joints, 3), np.float32)
    grot = np.empty(prep.local_rot.shape, np.float32)
    pae = np.empty((gpos.shape[0], 3 * skel.num_joints), np.float32)
    style_feat = []
    for i in range(prep.num_takes):
        a, n = int(prep.take_start[i]), int(prep.take_length[i])
        hip, rot = prep.take_frames(i)
        p, q = skel.fk(hip.astype(np.float64), rot.astype(np.float64))
        gpos[a:a + n], grot[a:a + n] = p, q
        d = ft.pae_features(p, skel)
        pae[a + 1:a + n] = d
        pae[a] = d[0]
        style_feat.append(ft.style_features(p, q, skel).astype(np.float32))
    split = prep.take_split
    return TrainData(prep, gpos, grot, pae, style_feat, np.flatnonzero(split == "train"),
                     np.flatnonzero(split == "val"))


def load_labels(data: TrainData, run_dir: Path):
    """Attach the phase labels of a run (RUNDIR/labels.npz, the `label` stage's output) to `data`;
    without them, a data pack's labels stay."""
    f = Path(run_dir) / "labels.npz"
    if not f.exists() and data.labels is not None:
        return
    if not f.exists():
        raise SystemExit(f"{f} is missing: run the `label` stage first")
    z = np.load(f)
    data.labels = {k: z[k] for k in ("phase", "amp", "freq")}
    if data.labels["phase"].shape[0] != data.gpos.shape[0]:
        raise SystemExit("labels.npz does not match the data: re-run `label`")


def canonical_batch(data: TrainData, takes, starts, length: int, ref: int, turn=None):
    """Windows [start, start+length) of takes in each window's canonical frame (ref frame `ref`).
    `turn` (B,) radians: each window's frames after `ref` turned by that much (augment.turn_warp,
    about the planted feet).

    Returns p (B, T, 3Jp), r6 (B, T, 6J) as float32 numpy, cm.
    """
    skel = data.skel
    idx = (data.prep.take_start[takes] + starts)[:, None] + np.arange(length)[None]
    gp = data.gpos[idx].astype(np.float64)  # (B, T, J, 3)
    gr = data.grot[idx].astype(np.float64)
    if turn is not None:
        gp, gr = augment.turn_warp(gp, gr, turn, context=ref + 1, feet=skel.foot_joints)
    ref_pos = gp[:, ref]
    l, r = ref_pos[:, skel.facing[0]], ref_pos[:, skel.facing[1]]
    yaw = g.yaw_to_align(np.cross(r - l, UP), np.array([1.0, 0.0, 0.0]))  # (B, 4)
    centre = ref_pos[:, 0] * np.array([1.0, 0.0, 1.0])
    yb = np.broadcast_to(yaw[:, None, None], gp.shape[:-1] + (4,))
    cp = g.quat_apply(yb, gp - centre[:, None, None])
    cr = g.quat_mul(yb, gr)
    p, r6 = ft.pos_rot_features(cp, cr, skel)
    return p.astype(np.float32), r6.astype(np.float32)


def sample_windows(data: TrainData, rng, takes, length: int, n: int):
    """n random (take, start) with the take at least `length` frames long."""
    lens = data.prep.take_length[takes]
    ok = takes[lens >= length]
    if len(ok) == 0:
        raise ValueError(f"no take has {length} frames")
    t = rng.choice(ok, size=n)
    s = (rng.random(n) * (data.prep.take_length[t] - length + 1)).astype(np.int64)
    return t, s


def pae_windows(data: TrainData, takes, centres, width: int):
    """(B, 3J, width) displacement windows centred on frames, edge-padded, mean removed per channel."""
    half = width // 2
    out = np.empty((len(takes), data.pae.shape[1], width), np.float32)
    for b, (t, c) in enumerate(zip(takes, centres)):
        a, n = int(data.prep.take_start[t]), int(data.prep.take_length[t])
        idx = np.clip(np.arange(c - half, c + half + 1), 0, n - 1) + a
        w = data.pae[idx].T
        out[b] = w - w.mean(axis=1, keepdims=True)
    return out
