"""Few-shot styles (paper §5.4): fit one new built-in style's cache to a few clips of it.

    python -m rsmt_train.finetune --bundle B.rsmt --clips DIR_OR_BVH... --style NAME --out B2.rsmt

The new style starts as the clips encoded by the bundle's style encoder (AdaIN parameters averaged
over the clips, attention keys and values concatenated, as for every built-in style), then only
those eight tensors are optimised with the sampler's training loss on transitions cut from the
same clips. Every network weight and every other style stays bit-identical; B2 is B plus the new
`style.NAME.*` tensors. The torch networks are rebuilt from B alone (sizes from its provenance,
weights from its graphs, so the fine-tune sees exactly what ships; the clips' phase labels come
from B's `pae` graph in onnxruntime). `--run RUNDIR`, the run B was exported from, is optional:
its phase autoencoder then labels the clips instead.

`--val-clips` scores the plain encoded cache and the fitted one on transitions from other clips of
the style (a 40-frame gap, causal phase, no noise) and prints both losses.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from .batches import SamplerBatches
from .bundle import read_bundle, write_bundle
from .bvh import read_bvh
from .config import ModelConfig
from .constants import CACHE_NAMES, CONTEXT, FPS, MODEL_PER_METRE
from .datasets import CONFIGS as DATASETS
from .datasets import convert_bvh, resample_fps
from .export import combine_style_caches, encode_take
from .geometry import quat_unroll
from .layout import Layout
from .losses import LossGeometry, sampler_rollout, tta_tables
from .nets import Model
from .preprocess import prepare_motions
from .runs import init_from_bundle, load_run_model
from .skeleton import Motion, Skeleton
from .stages import compute_labels
from .train_data import train_data

STYLE_NAME_CHARS = set("abcdefghijklmnopqrstuvwxyz0123456789-_")


def bvh_files(paths) -> list:
    out = []
    for p in map(Path, paths):
        if p.is_dir():
            out += sorted(p.rglob("*.bvh"))
        elif p.suffix.lower() == ".bvh":
            out.append(p)
        else:
            raise SystemExit(f"{p}: not a BVH file or a directory")
    if not out:
        raise SystemExit(f"no BVH files in {', '.join(map(str, paths))}")
    return out


def load_clips(files, dataset: str, skel: Skeleton, style: str, min_frames: int):
    """BVH files -> TrainData on the model's skeleton (a file that can't be used is skipped, named)."""
    cfg = DATASETS[dataset]
    motions = []
    for f in files:
        try:
            b = read_bvh(f)
            t = convert_bvh(cfg, b)
            if tuple(t.names) != tuple(skel.names):
                raise ValueError(f"joints {list(t.names)} are not the model's {list(skel.names)}")
            hip, rot = resample_fps(t.hip_pos, t.local_rot, b.fps, cfg.target_fps)
            if hip.shape[0] < min_frames:
                raise ValueError(f"{hip.shape[0]} frames at {cfg.target_fps} fps; at least {min_frames} needed")
            motions.append(Motion(skeleton=skel, hip_pos=hip, local_rot=quat_unroll(rot, axis=0), fps=cfg.target_fps,
                                  name=f.stem, style=style, content="clip",
                                  meta={"take": f.stem, "set": "finetune", "source": str(f)}))
        except Exception as e:  # noqa: BLE001 - report the file and go on with the others
            print(f"finetune: skipping {f}: {e}", file=sys.stderr)
    if not motions:
        raise SystemExit("finetune: none of the clips could be used")
    prep = prepare_motions(motions, augment=False, val_fraction=0.0)
    data = train_data(prep)
    data.train_takes = np.arange(prep.num_takes)
    return data


def model_from_bundle(bundle, path) -> Model:
    """The torch networks of a bundle, rebuilt from it alone: the sizes its provenance records and
    every weight of its style, target, step and phase graphs. The phase autoencoder and the manifold's
    encoder are not in a bundle and stay untrained (`bundle_phase_vector` labels phases instead)."""
    prov = bundle.manifest.get("provenance") or {}
    values = prov.get("config_values")
    if not isinstance(values, dict):
        raise SystemExit(f"{path}: the manifest records no network sizes (provenance.config_values); "
                         "pass --run, the training run it was exported from")
    dims = bundle.manifest["dims"]
    model = Model(Layout(int(dims["joints"]), int(dims["pos_joints"])), ModelConfig.from_dict(values), FPS)
    state = model.state_dict()
    # the manifold's encoder trains the decoder only and is not shipped
    want = [k for k, v in state.items() if k.split(".")[0] in ("sampler", "phase_estimator", "manifold")
            and not k.startswith("manifold.encoder.") and v.is_floating_point()]
    with torch.no_grad():
        for k in want:
            state[k].fill_(float("nan"))  # what the bundle does not overwrite stays NaN
    init_from_bundle(model, path)
    missed = [k for k in want if torch.isnan(state[k]).any()]
    if missed:
        raise SystemExit(f"{path}: {len(missed)} network tensors are not in its graphs (e.g. {missed[:3]}); "
                         "pass --run, the training run it was exported from")
    return model.eval()


def bundle_phase_vector(bundle):
    """windows (N, 3J, W) -> (phase (N, 2P), amplitude (N, P)) by the bundle's `pae` graph in onnxruntime."""
    if "pae" not in bundle.graphs:
        raise SystemExit("the bundle has no `pae` graph to label the clips' phases: pass --run, the training run "
                         "it was exported from")
    import onnxruntime as ort  # slow to import, and only this path needs it

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(bundle.graphs["pae"], opts, providers=["CPUExecutionProvider"])

    def phase_vector(x):
        out = dict(zip([o.name for o in sess.get_outputs()],
                       sess.run(None, {"window": np.ascontiguousarray(x.cpu().numpy(), dtype=np.float32)})))
        return out["phase"], out["amplitude"]
    return phase_vector


def encode_clips(model, data) -> dict:
    """The clips encoded and combined as every built-in style is (export.combine_style_caches)."""
    return combine_style_caches([encode_take(model, data, t) for t in range(data.prep.num_takes)])


def score(model, geo, tables, data, cache: dict, batches: int, gap: int) -> float:
    """Mean sampler loss over fixed-seed transitions of `data` with the given style cache."""
    b = SamplerBatches(data, data.train_takes, np.random.default_rng(7), model.cfg, 16)
    tensors = [torch.from_numpy(np.asarray(cache[k])) for k in CACHE_NAMES]
    with torch.no_grad():
        return float(np.mean([float(sampler_rollout(model, geo, tables, b.sample(gap), est_prob=1.0, noise=False,
                                                    caches=tensors)["loss"]) for _ in range(batches)]))


def finetune(model, data, init: dict, steps: int, lr: float, batch: int, seed: int, max_gap: int, log=print) -> dict:
    """Optimise the eight cache tensors (and nothing else) on transitions cut from `data`."""
    for p in model.parameters():
        p.requires_grad_(False)
    model.train()
    params = [torch.nn.Parameter(torch.from_numpy(np.array(init[k], dtype=np.float32))) for k in CACHE_NAMES]
    opt = torch.optim.Adam(params, lr=lr)
    rng = np.random.default_rng(seed)
    geo = LossGeometry(data.skel)
    tables = tta_tables(model.cfg, model.cfg.max_frames + 10)
    b = SamplerBatches(data, data.train_takes, rng, model.cfg, batch)
    lo = model.cfg.min_frames
    t0 = time.time()
    for step in range(steps):
        L = int(rng.integers(lo, max(lo, max_gap) + 1))
        out = sampler_rollout(model, geo, tables, b.sample(L), caches=params)
        opt.zero_grad(set_to_none=True)
        out["loss"].backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        if step % 25 == 0 or step == steps - 1:
            log(f"finetune: step {step + 1}/{steps} loss {float(out['loss'].detach()):.4f} ({time.time() - t0:.0f} s)")
    model.eval()
    return {k: p.detach().numpy().astype(np.float32) for k, p in zip(CACHE_NAMES, params)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bundle", type=Path, required=True)
    ap.add_argument("--run", type=Path, help="the training run the bundle was exported from (optional: its phase "
                    "autoencoder labels the clips; without it the bundle's own graphs do everything)")
    ap.add_argument("--clips", nargs="+", required=True, help="BVH files or directories of the new style")
    ap.add_argument("--style", required=True, help="the new built-in style's name (lower-case, unique)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--dataset", default="bandai", help="the data set config whose joint mapping the clips use")
    ap.add_argument("--val-clips", nargs="+", help="other clips of the style to score before and after")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--max-gap", type=int, default=40, help="longest transition cut from the clips, frames")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--replace", action="store_true", help="overwrite a built-in style of the same name")
    ap.add_argument("--report", type=Path, help="write the losses and settings as JSON")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)

    name = args.style
    if not name or set(name) - STYLE_NAME_CHARS:
        raise SystemExit(f"style name {name!r}: use lower-case letters, digits, '-' and '_'")
    bundle = read_bundle(args.bundle)
    if name in bundle.styles and not args.replace:
        raise SystemExit(f"{args.bundle} already has a style {name!r} (pass --replace to overwrite it)")
    if args.run:
        model, phase_vector = load_run_model(args.run), None
        if init_from_bundle(model, args.bundle) == 0:
            raise SystemExit(f"{args.bundle}: no weights fit the networks of {args.run}")
    else:
        model, phase_vector = model_from_bundle(bundle, args.bundle), bundle_phase_vector(bundle)
    skel = Skeleton.from_manifest(bundle.manifest["skeleton"], MODEL_PER_METRE)
    need = CONTEXT + model.cfg.min_frames
    data = load_clips(bvh_files(args.clips), args.dataset, skel, name, need)
    data.labels = compute_labels(model, data, phase_vector)
    init = encode_clips(model, data)
    fitted = finetune(model, data, init, args.steps, args.lr, args.batch, args.seed, args.max_gap)

    geo = LossGeometry(skel)
    tables = tta_tables(model.cfg, model.cfg.max_frames + 10)
    gap = min(40, int(data.prep.take_length.max()) - CONTEXT)
    report = {"style": name, "clips": [str(s) for s in data.prep.take_source], "steps": args.steps, "lr": args.lr,
              "batch": args.batch,
              "train_loss_encoded": score(model, geo, tables, data, init, 4, gap),
              "train_loss_finetuned": score(model, geo, tables, data, fitted, 4, gap)}
    print(f"finetune: loss on the clips {report['train_loss_encoded']:.4f} encoded -> "
          f"{report['train_loss_finetuned']:.4f} fine-tuned")
    if args.val_clips:
        val = load_clips(bvh_files(args.val_clips), args.dataset, skel, name, CONTEXT + 40)
        val.labels = compute_labels(model, val, phase_vector)
        report["val_clips"] = [str(s) for s in val.prep.take_source]
        report["val_loss_encoded"] = score(model, geo, tables, val, init, 8, 40)
        report["val_loss_finetuned"] = score(model, geo, tables, val, fitted, 8, 40)
        print(f"finetune: validation loss {report['val_loss_encoded']:.4f} encoded -> "
              f"{report['val_loss_finetuned']:.4f} fine-tuned")
    bundle.styles[name] = fitted  # batch-1 shapes, as encoded
    prov = bundle.manifest.get("provenance")
    if isinstance(prov, dict):
        prov.setdefault("finetuned_styles", {})[name] = {
            "clips": [Path(s).name for s in data.prep.take_source], "steps": args.steps, "lr": args.lr}
    write_bundle(args.out, bundle)
    print(f"finetune: wrote {args.out} with style {name!r} ({len(bundle.styles)} styles)")
    if args.report:
        args.report.write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
