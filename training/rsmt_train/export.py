"""Export a model to a `.rsmt` bundle (docs/bundle.md): the graphs (graphs.py), a built-in style
per training style, the start clips and the statistics, with the manifest.

    python -m rsmt_train.export --config tiny --init random --seed 0 --out tests/fixtures/tiny.rsmt
    python -m rsmt_train.export --config compact --run runs/compact --f16 --out models/default.rsmt
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

from . import features as ft
from .bundle import Bundle, write_bundle
from .config import ModelConfig, get_config
from .constants import (CACHE_NAMES, FPS, MODEL_PER_METRE, NOISE_STD, NOISE_T_PERIOD, NOISE_T_ZERO,
                        STYLE_CLIP_FRAMES)
from .datasets import CONFIGS as DATASETS
from .graphs import export_all, round_weights_f16
from .nets import Layout, Model, init_random
from .official import official_state_dict
from .rot_stats import rot_stats_from_poses, training_rot_stats
from .runs import STAGES, checkpoint_exists, load_checkpoint, load_run_model
from .skeleton import Skeleton, xsens23
from .synthetic import synthetic_walk
from .train_data import TrainData, canonical_batch, load_data

STYLE_CLIPS_PER_CACHE = 1  # clips combined into one built-in style cache (each adds 111 attention frames, ~0.45 MB at compact size)


# --- manifest and random bundles -------------------------------------------------------------------

def git_commit() -> str:
    try:
        return subprocess.check_output(["git", "rev-parse", "--short", "HEAD"], stderr=subprocess.DEVNULL,
                                       cwd=Path(__file__).parent).decode().strip()
    except Exception:  # noqa: BLE001
        return "unknown"


def build_manifest(cfg: ModelConfig, skel: Skeleton, name: str, precision: str, provenance: dict, licence: str):
    return {
        "name": name,
        "fps": FPS,
        "units": {"model_per_metre": MODEL_PER_METRE},
        "skeleton": skel.to_manifest(MODEL_PER_METRE),
        "dims": {
            "joints": skel.num_joints, "pos_joints": skel.num_pos_joints, "phase": cfg.phase, "latent": cfg.latent,
            "enc": cfg.enc, "style": cfg.style, "hidden": cfg.hidden, "tta_max": cfg.tta_max,
        },
        "durations": {"min_frames": cfg.min_frames, "max_frames": cfg.max_frames},
        "noise": {"std": NOISE_STD, "t_zero": NOISE_T_ZERO, "t_period": NOISE_T_PERIOD},
        "style_clip": {"min_frames": 10, "max_frames": 2000},
        "graphs": {},
        "styles": [],
        "starts": [],
        "precision": precision,
        "provenance": provenance,
        "licence": licence,
    }


def style_caches(model: Model, skel: Skeleton, clip_poses) -> dict:
    gpos, grot = ft.pose_to_global(clip_poses, skel, MODEL_PER_METRE)
    x = torch.from_numpy(ft.style_features(gpos, grot, skel)[None]).float()
    with torch.no_grad():
        out = model.sampler.encode_style(x)
    return {n: t.numpy() for n, t in zip(CACHE_NAMES, out)}


def motion_poses(motion) -> np.ndarray:
    gpos, grot = motion.fk()
    return ft.global_to_pose(gpos, grot, motion.skeleton, MODEL_PER_METRE)


def random_model(cfg: ModelConfig, seed: int, f16: bool = False, skel: Skeleton | None = None):
    """The random-weight model of `random_bundle`, rebuilt exactly from (config, seed, f16).

    Returns (model, skeleton, style clip poses, start clip poses).
    """
    skel = skel or xsens23()
    torch.manual_seed(seed)
    model = Model(Layout(skel.num_joints, skel.num_pos_joints), cfg, FPS)
    init_random(model, seed)
    walk = synthetic_walk(skel, 120)
    start = motion_poses(synthetic_walk(skel, 30, phase0=0.3))
    # style input statistics from the synthetic clip, so the random style encoder sees O(1) inputs
    gpos, grot = walk.fk()
    mean, std = ft.style_stats([ft.style_features(gpos, grot, skel)])
    model.sampler.style_encoder.mean.copy_(torch.from_numpy(mean).float())
    model.sampler.style_encoder.std.copy_(torch.from_numpy(std).float())
    if f16:
        round_weights_f16(model)
    return model, skel, motion_poses(walk), start


def random_bundle(cfg: ModelConfig, seed: int, f16: bool = False, skel: Skeleton | None = None):
    """A random-weight model on the test skeleton with one synthetic style and start clip.

    Returns (bundle, model); `model` is what the bundle's graphs compute (rounded to f16 if f16).
    """
    model, skel, walk, start = random_model(cfg, seed, f16, skel)
    provenance = {"init": "random", "seed": seed, "config": cfg.name, "config_values": cfg.to_dict(),
                  "data": "none (synthetic walk)", "files": 0, "steps": {}, "losses": {}, "commit": git_commit()}
    manifest = build_manifest(cfg, skel, f"{cfg.name}-random", "f16" if f16 else "f32", provenance,
                              "MIT OR Apache-2.0 (random weights, no training data)")
    stats = {"pos_mean": np.zeros((skel.num_pos_joints, 3), np.float32),
             "pos_std": np.full((skel.num_pos_joints, 3), 10.0, np.float32),
             # no training data: the rotation ranges (docs/bundle.md §5.1) of the start clip
             **rot_stats_from_poses([np.asarray(start, np.float32)], skel.num_joints)}
    graphs = export_all(model, f16)
    bundle = Bundle(manifest, graphs, stats, {"neutral": style_caches(model, skel, walk)}, {"walk": start})
    return bundle, model



# --- trained runs: built-in styles, starts, statistics ---------------------------------------------

def combine_style_caches(caches: list) -> dict:
    """One built-in style from several encoded clips: AdaIN parameters averaged, attention keys and
    values concatenated along the style-frame axis (the attention then spans every clip's frames)."""
    out = {}
    for name in CACHE_NAMES:
        arrs = [c[name] for c in caches]
        if name.endswith(("keys", "values")):
            out[name] = np.concatenate(arrs, axis=1)
        else:
            out[name] = np.mean(arrs, axis=0)
    return out


def builtin_styles(model: Model, data: TrainData) -> dict:
    """A cache per training style from its longest training takes (STYLE_CLIPS_PER_CACHE clips)."""
    styles = {}
    for si, name in enumerate(data.prep.styles):
        takes = [t for t in data.train_takes if data.prep.take_style[t] == si and not data.prep.take_augment[t]]
        if not takes:
            continue
        takes.sort(key=lambda t: -int(data.prep.take_length[t]))
        styles[name] = combine_style_caches([encode_take(model, data, t) for t in takes[:STYLE_CLIPS_PER_CACHE]])
    return styles


def encode_take(model: Model, data: TrainData, t: int) -> dict:
    """The style caches of the middle STYLE_CLIP_FRAMES frames of take t (batch 1)."""
    n = int(data.prep.take_length[t])
    L = min(STYLE_CLIP_FRAMES, n)
    a = (n - L) // 2
    x = torch.from_numpy(data.style_feat[t][None, :, a:a + L - 1])
    with torch.no_grad():
        return {k: v.numpy() for k, v in zip(CACHE_NAMES, model.sampler.encode_style(x))}


def builtin_starts(data: TrainData) -> dict:
    """`stand`: the stillest 12 frames of any original `normal` walk take; `walk`: 30 frames from
    the middle of the longest one. Poses in metres, native convention."""
    normal = [i for i, s in enumerate(data.prep.styles) if s.startswith("normal")]
    takes = [t for t in range(data.prep.num_takes) if data.prep.take_style[t] in normal
             and not data.prep.take_augment[t] and data.prep.contents[data.prep.take_content[t]] == "walk"]
    if not takes:
        takes = [t for t in range(data.prep.num_takes) if not data.prep.take_augment[t]]
    skel = data.skel

    def poses(t, a, n):
        f = int(data.prep.take_start[t]) + a + np.arange(n)
        return ft.global_to_pose(data.gpos[f].astype(np.float64), data.grot[f].astype(np.float64), skel,
                                MODEL_PER_METRE)

    best = None
    for t in takes:
        a0, n = int(data.prep.take_start[t]), int(data.prep.take_length[t])
        hip = data.gpos[a0:a0 + n, 0]
        speed = np.linalg.norm(np.diff(hip[:, [0, 2]], axis=0), axis=-1)
        for a in range(0, n - 12):
            v = float(speed[a:a + 11].mean())
            if best is None or v < best[0]:
                best = (v, t, a)
    longest = max(takes, key=lambda t: int(data.prep.take_length[t]))
    n = int(data.prep.take_length[longest])
    return {"stand": poses(best[1], best[2], 12), "walk": poses(longest, max(0, n // 2 - 15), min(30, n))}


def l2p_stats(data: TrainData):
    """Mean and std per pos joint and axis of canonical positions (ref frame 10) over the training
    split's manifold windows (docs/bundle.md §5)."""
    w = data.prep.windows("manifold", "train")
    acc = []
    for i in range(0, len(w), 256):
        rows = w[i:i + 256]
        rows = rows[rows[:, 2] >= 11]
        if len(rows) == 0:
            continue
        L = int(rows[:, 2].min())
        p, _ = canonical_batch(data, rows[:, 0], rows[:, 1], L, ref=10)
        acc.append(p.reshape(-1, p.shape[-1]))
    x = np.concatenate(acc).astype(np.float64)
    Jp = data.skel.num_pos_joints
    return x.mean(0).reshape(Jp, 3).astype(np.float32), np.maximum(x.std(0), 1e-3).reshape(Jp, 3).astype(np.float32)


def bundle_from_run(run_dir: Path, cfg: ModelConfig | None, f16: bool = False):
    """Export a trained run: every graph, a style per training style, start clips, statistics."""
    run_dir = Path(run_dir)
    meta = json.loads((run_dir / "config.json").read_text())
    run_cfg = ModelConfig.from_dict(meta["config"])
    if cfg is not None and cfg.name != run_cfg.name:
        raise SystemExit(f"{run_dir} holds a {run_cfg.name!r} model, not {cfg.name!r}")
    dmeta = json.loads((run_dir / "data.json").read_text())
    data = load_data(dmeta["dataset"], Path(dmeta["data"]), Path(dmeta.get("pack", run_dir.parent / ".cache")),
                     [s for s in dmeta.get("heldout", "").split(",") if s])
    model = load_run_model(run_dir, f16=f16)
    steps, losses = {}, {}
    for s in STAGES:
        ck = run_dir / f"{s}.pt"
        if checkpoint_exists(ck):
            st = load_checkpoint(ck)
            steps[s] = st["step"]
            if st["history"]:
                losses[s] = {k: round(v, 5) for k, v in st["history"][-1].items() if k not in ("step", "time", "cpu")}
    provenance = {"init": "trained", "run": str(run_dir), "config": run_cfg.name, "config_values": run_cfg.to_dict(),
                  "data": dmeta["dataset"], "files": dmeta["files"], "heldout": dmeta.get("heldout", ""),
                  "data_fingerprint": dmeta.get("fingerprint", ""), "steps": steps, "losses": losses,
                  "commit": git_commit()}
    manifest = build_manifest(run_cfg, data.skel, f"{run_cfg.name}-{dmeta['dataset']}", "f16" if f16 else "f32",
                              provenance, DATASETS[dmeta["dataset"]].licence)
    mean, std = l2p_stats(data)
    graphs = export_all(model, f16)
    stats = {"pos_mean": mean, "pos_std": std, **training_rot_stats(data)}  # rotation ranges: docs/bundle.md §5.1
    bundle = Bundle(manifest, graphs, stats, builtin_styles(model, data), builtin_starts(data))
    return bundle, model


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", required=True)
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--run", type=Path, help="training run directory")
    src.add_argument("--init", choices=["random"], help="random weights (fixtures, tests)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--f16", action="store_true", help="store weights as f16 (a Cast to f32 follows each)")
    ap.add_argument("--f16-styles", action="store_true",
                    help="store the built-in style caches as f16 too (bundle format 2; half their size)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--official-state-dict", type=Path, help="also write the official implementation's layout")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    cfg = get_config(args.config)
    if args.init == "random":
        bundle, model = random_bundle(cfg, args.seed, args.f16)
    else:
        bundle, model = bundle_from_run(args.run, cfg, args.f16)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    data = write_bundle(args.out, bundle, f16_styles=args.f16_styles)
    if args.official_state_dict:
        torch.save(official_state_dict(model), args.official_state_dict)
    print(f"wrote {args.out} ({len(data) / 1e6:.2f} MB): {json.dumps(bundle.manifest['name'])}, "
          f"graphs {', '.join(bundle.graphs)}, styles {bundle.manifest['styles']}, starts {bundle.manifest['starts']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
