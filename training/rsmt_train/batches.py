"""The stages' training batches as torch tensors, cut from `train_data.TrainData` (labels attached).

Positions are cm in each window's canonical frame (docs/bundle.md §6.3), flat and joint-major as
in nets.py; phases are the PAE labels.
"""
from __future__ import annotations

import numpy as np
import torch

from . import augment
from .config import ModelConfig
from .constants import CONTEXT, FPS, STYLE_CLIP_FRAMES
from .train_data import TrainData, canonical_batch, sample_windows


def estimator_batch(data: TrainData, rng, takes, B: int):
    """Phase estimator: (context (B, 9, 3J) displacements ending at the last context frame, its phase)."""
    t, s = sample_windows(data, rng, takes, CONTEXT, B)
    f = data.prep.take_start[t] + s + CONTEXT - 1  # the last context frame
    ctx = np.stack([data.pae[f - 8 + k] for k in range(9)], axis=1)  # displacements ending at f-8 .. f
    return torch.from_numpy(ctx), torch.from_numpy(data.labels["phase"][f])


def manifold_batch(data: TrainData, rng, takes, B: int, T: int, turn_prob: float = 0.0):
    """Manifold: T-frame windows (canonical frame at frame 1): p (B, T, 3Jp), r6 (B, T, 6J), phase.
    `turn_prob`: share of windows turned after frame 1 (augment.turn_warp; 0 draws nothing)."""
    t, s = sample_windows(data, rng, takes, T, B)
    turn = augment.turn_angles(rng, B, T - 2, FPS, turn_prob) if turn_prob > 0 else None
    p, r6 = canonical_batch(data, t, s, T, ref=1, turn=turn)
    f = (data.prep.take_start[t] + s)[:, None] + np.arange(T)[None]
    return torch.from_numpy(p), torch.from_numpy(r6), torch.from_numpy(data.labels["phase"][f])


class SamplerBatches:
    """Batches of one style: windows of 10 + L frames, and style clips from other takes. `rng`
    draws them unless `sample` is given one. `per_clip`: windows that read one style clip (the batch
    has ceil(B / per_clip) clips; window b reads clip b % clips, of another origin than every
    window reading it)."""

    def __init__(self, data: TrainData, takes, rng, cfg: ModelConfig, B: int, clip_frames=STYLE_CLIP_FRAMES,
                 turn_prob: float = 0.0, per_clip: int = 1):
        self.data, self.rng, self.cfg, self.B, self.clip_frames = data, rng, cfg, B, clip_frames
        self.turn_prob = turn_prob  # share of windows turned after the context (augment.turn_warp)
        if per_clip < 1:
            raise SystemExit(f"windows per style clip: {per_clip} is not a positive number")
        self.clips = -(-B // per_clip)
        styles = data.prep.take_style[takes]
        self.by_style = {int(s): takes[styles == s] for s in np.unique(styles)}
        # style clips may come from any take of the style, of any split the style's training uses
        self.styles = sorted(self.by_style)

    def sample(self, L: int, style=None, rng=None):
        """(p, r6, labels, PAE context, style clips, L, style): L clamped to the style's takes."""
        d, rng = self.data, rng or self.rng
        s = rng.choice(self.styles) if style is None else style
        takes = self.by_style[s]
        longest = int(d.prep.take_length[takes].max())
        L = min(L, longest - CONTEXT)
        L = max(L, 1)
        t, st = sample_windows(d, rng, takes, CONTEXT + L, self.B)
        turn = augment.turn_angles(rng, self.B, L, FPS, self.turn_prob) if self.turn_prob > 0 else None
        p, r6 = canonical_batch(d, t, st, CONTEXT + L, ref=CONTEXT - 1, turn=turn)
        f = (d.prep.take_start[t] + st)[:, None] + np.arange(CONTEXT + L)[None]
        lab = {k: torch.from_numpy(v[f]) for k, v in d.labels.items()}
        ctx = np.stack([d.pae[f[:, 1 + k]] for k in range(9)], axis=1)
        # style clips: other takes of the style where possible, the same length for the batch
        Ls = min(self.clip_frames, int(d.prep.take_length[takes].max()))
        clips = []
        for b in range(self.clips):
            readers = d.prep.take_origin[t[b::self.clips]]
            cand = takes[(d.prep.take_length[takes] >= Ls) & ~np.isin(d.prep.take_origin[takes], readers)]
            if len(cand) == 0:
                cand = takes[d.prep.take_length[takes] >= Ls]
            ct = int(rng.choice(cand))
            a = int(rng.integers(0, d.prep.take_length[ct] - Ls + 1))
            clips.append(d.style_feat[ct][:, a:a + Ls - 1])
        return (torch.from_numpy(p), torch.from_numpy(r6), lab, torch.from_numpy(ctx),
                torch.from_numpy(np.stack(clips)), L, s)
