"""The manifold's rotation drift: how far the decoder lets each joint turn away from its parent.

The decoder adds 6D rotation increments frame after frame (docs/bundle.md §4.3) while the hip rotation
is given; errors accumulate as joints turning away from the hips, which shows as a bent spine or a
turned head long before positions look wrong. Teacher-forced on its own encoder's latents and the
data's hip motion and phases (the manifold stage's roll-out, z = μ), over windows longer than it
was trained on, this measures per joint and frame the angle between the generated local rotation
(parent-relative) and the data's.

    python -m rsmt_train.drift --run runs/campaign [--frames 42] [--windows 64]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from . import geometry as g
from .batches import manifold_batch
from .datasets import CONFIGS as DATASETS
from .datasets import default_data_dir
from .runs import load_run_model
from .train_data import load_data, load_labels


def teacher_forced_rotations(model, p, r6, phase) -> torch.Tensor:
    """The manifold roll-out of frames 2..T-1 from frames 0, 1 (as `losses.manifold_rollout`, with
    z the encoder's mean): generated global 6D rotations (B, T-2, 6J), canonical frame."""
    enc, dec = model.manifold.encoder, model.manifold.decoder
    Jp = model.layout.pos_joints
    cur_p, cur_v, cur_r = p[:, 1], p[:, 1] - p[:, 0], r6[:, 1]
    out = []
    for t in range(1, p.shape[1] - 1):
        nxt_p, nxt_v, nxt_r = p[:, t + 1], p[:, t + 1] - p[:, t], r6[:, t + 1]
        rel = cur_p - cur_p[:, 0:3].repeat(1, Jp)
        nrel = nxt_p - nxt_p[:, 0:3].repeat(1, Jp)
        mu, _ = enc(torch.cat([rel, nrel, cur_v, nxt_v, cur_r, nxt_r], dim=-1))
        vh, rh = nxt_v[:, 0:3], nxt_r[:, 0:6]
        d = dec(phase[:, t + 1], mu, torch.cat([rel, cur_v, vh, cur_r, rh], dim=-1))
        dp = torch.cat([vh, d[:, 3:3 * Jp]], dim=-1)
        cur_p, cur_v = cur_p + dp, dp
        cur_r = torch.cat([rh, cur_r[:, 6:] + d[:, 3 * Jp + 6:]], dim=-1)
        out.append(cur_r)
    return torch.stack(out, 1)


def local_rotations(r6, parents) -> np.ndarray:
    """Global 6D rotations (..., 6J) -> local rotation matrices (..., J, 3, 3) (joint 0 kept global)."""
    r6 = np.asarray(r6, np.float64)
    R = g.sixd_to_matrix(r6.reshape(r6.shape[:-1] + (len(parents), 6)))
    L = R.copy()
    for j, pj in enumerate(parents):
        if pj >= 0:
            L[..., j, :, :] = np.swapaxes(R[..., pj, :, :], -1, -2) @ R[..., j, :, :]
    return L


def angle_between(A, B) -> np.ndarray:
    """Rotation angle (degrees) of Aᵀ B for rotation matrices (..., 3, 3)."""
    c = (np.trace(np.swapaxes(A, -1, -2) @ B, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def drift(model, data, takes, frames: int = 42, windows: int = 64, seed: int = 0) -> dict:
    """Per joint and generated frame, the median angle between generated and data local rotations."""
    rng = np.random.default_rng(seed)
    with torch.no_grad():
        p, r6, phase = manifold_batch(data, rng, takes, windows, frames)
        gen = teacher_forced_rotations(model, p, r6, phase).numpy()
    parents = list(data.skel.parents)
    err = angle_between(local_rotations(gen, parents), local_rotations(r6[:, 2:].numpy(), parents))  # (B, T-2, J)
    med = np.median(err, axis=0)  # (T-2, J)
    names = list(data.skel.names)
    last = med[-1]
    return {"frames": frames - 2, "windows": windows,
            "median_deg_by_frame": {n: med[:, j].round(2).tolist() for j, n in enumerate(names)},
            "median_deg_last": {n: round(float(last[j]), 2) for j, n in enumerate(names)},
            "p90_deg_last": {n: round(float(np.percentile(err[:, -1, j], 90)), 2) for j, n in enumerate(names)}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rsmt_train.drift", description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", type=Path, required=True, help="run directory (its latest checkpoint, its labels)")
    ap.add_argument("--data", type=Path, default=default_data_dir())
    ap.add_argument("--dataset", default="bandai", choices=sorted(DATASETS))
    ap.add_argument("--cache", type=Path, default=None, help="preprocessing cache (default RUNDIR/../.cache)")
    ap.add_argument("--split", default="val", choices=("val", "train"))
    ap.add_argument("--frames", type=int, default=42, help="window length (the first two start the roll-out)")
    ap.add_argument("--windows", type=int, default=64)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    data = load_data(a.dataset, a.data, a.cache or a.run.parent / ".cache")
    load_labels(data, a.run)
    model = load_run_model(a.run)
    r = drift(model, data, data.val_takes if a.split == "val" else data.train_takes, a.frames, a.windows, a.seed)
    worst = sorted(r["median_deg_last"].items(), key=lambda kv: -kv[1])[:6]
    print(f"local rotation error at generated frame {r['frames']} (median over {r['windows']} {a.split} windows): "
          + ", ".join(f"{n} {v:.1f}°" for n, v in worst))
    print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
