"""Export a model to a `.rsmt` bundle (docs/bundle.md).

    python -m rsmt_train.export --config tiny --init random --seed 0 --out tests/fixtures/tiny.rsmt
    python -m rsmt_train.export --config compact --run runs/compact --f16 --out models/default.rsmt

Graphs are exported with the dynamo exporter at opset 18, one file each, with a symbolic batch
named `batch` (and `frames` for the style clip). Measured in training-stack.md: opset 17 breaks
the LSTMCell export, and `external_data=False` keeps each graph one self-contained blob.
"""
from __future__ import annotations

import argparse
import io
import logging
import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import torch

from . import features as ft
from .bundle import CACHE_NAMES, Bundle, write_bundle
from .rot_stats import rot_stats_from_poses
from .config import ModelConfig, get_config
from .nets import Layout, Model, init_random
from .skeleton import Skeleton, xsens23
from .synthetic import synthetic_walk

logging.getLogger("torch.onnx").setLevel(logging.ERROR)

OPSET = 18
MODEL_PER_METRE = 100.0
FPS = 30.0


# --- graph wrappers (the exact I/O of docs/bundle.md §4) --------------------------------------

class StyleGraph(torch.nn.Module):
    def __init__(self, model: Model):
        super().__init__()
        self.sampler = model.sampler

    def forward(self, clip):
        return self.sampler.encode_style(clip)


class TargetGraph(torch.nn.Module):
    def __init__(self, model: Model):
        super().__init__()
        self.sampler = model.sampler

    def forward(self, target):
        return self.sampler.encode_target(target)


class StepGraph(torch.nn.Module):
    def __init__(self, model: Model):
        super().__init__()
        self.sampler = model.sampler

    def forward(self, pos, vel, rot, phase, h, c, target_pos, target_rot, target_latent, tta_enc, tta_style, noise,
                film1_gamma, film1_beta, film1_keys, film1_values, film2_gamma, film2_beta, film2_keys,
                film2_values):
        out = self.sampler.step(pos, vel, rot, phase, h, c, target_pos, target_rot, target_latent, tta_enc,
                                tta_style, noise, film1_gamma, film1_beta, film1_keys, film1_values, film2_gamma,
                                film2_beta, film2_keys, film2_values)
        return out[:6]


class PhaseGraph(torch.nn.Module):
    def __init__(self, model: Model):
        super().__init__()
        self.est = model.phase_estimator

    def forward(self, context):
        return self.est(context)


class PaeGraph(torch.nn.Module):
    def __init__(self, model: Model):
        super().__init__()
        self.pae = model.pae

    def forward(self, window):
        return self.pae.phase_vector(window)


def example_inputs(model: Model, batch: int = 2, style_frames: int = 40):
    """Random example inputs per graph, in docs/bundle.md order."""
    L, c = model.layout, model.cfg
    g = torch.Generator().manual_seed(1)

    def r(*s):
        return torch.randn(*s, generator=g)

    with torch.no_grad():
        clip = r(batch, L.style_channels, style_frames + 8)
        caches = model.sampler.encode_style(clip)
    step = (r(batch, 3 * L.pos_joints), r(batch, 3 * L.pos_joints), r(batch, 6 * L.joints), r(batch, 2 * c.phase),
            r(batch, c.hidden), r(batch, c.hidden), r(batch, 3 * L.pos_joints), r(batch, 6 * L.joints),
            r(batch, c.enc), r(batch, c.enc), r(batch, c.style), r(batch, 2 * c.enc)) + tuple(caches)
    return {
        "style": (clip,),
        "target": (r(batch, L.state),),
        "step": step,
        "phase": (r(batch, 9, L.pae_channels),),
        "pae": (r(batch, L.pae_channels, c.pae_window),),
    }


STEP_INPUT_NAMES = ["pos", "vel", "rot", "phase", "h", "c", "target_pos", "target_rot", "target_latent", "tta_enc",
                    "tta_style", "noise"] + list(CACHE_NAMES)
IO_NAMES = {
    "style": (["clip"], list(CACHE_NAMES)),
    "target": (["target"], ["target_latent"]),
    "step": (STEP_INPUT_NAMES, ["pos_next", "vel_next", "rot_next", "phase_next", "h_next", "c_next"]),
    "phase": (["context"], ["phase"]),
    "pae": (["window"], ["phase", "amplitude", "frequency"]),
}
WRAPPERS = {"style": StyleGraph, "target": TargetGraph, "step": StepGraph, "phase": PhaseGraph, "pae": PaeGraph}


def export_graph(model: Model, name: str) -> bytes:
    """One graph as ONNX bytes (opset 18, symbolic batch)."""
    from torch.export import Dim

    wrapper = WRAPPERS[name](model).eval()
    args = example_inputs(model)[name]
    ins, outs = IO_NAMES[name]
    batch = Dim("batch", min=1, max=4096)
    dyn = {n: {0: batch} for n in ins}
    if name == "style":
        dyn["clip"] = {0: batch, 2: Dim("frames", min=9, max=4096)}
    if name == "step":
        sf = Dim("style_frames", min=1, max=4096)
        for n in ("film1_keys", "film1_values", "film2_keys", "film2_values"):
            dyn[n] = {0: batch, 1: sf}
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        prog = torch.onnx.export(wrapper, args, dynamo=True, opset_version=OPSET, external_data=False,
                                 input_names=ins, output_names=outs, dynamic_shapes={k: dyn[k] for k in ins},
                                 verbose=False, report=False)
    buf = io.BytesIO()
    prog.save(buf)
    return name_initializers(buf.getvalue(), model)


TRANSPOSED = "__T"  # initializer-name suffix: the tensor is the named parameter transposed


def name_initializers(onnx_bytes: bytes, model: Model) -> bytes:
    """Give the initializers that dynamo renamed (transposed weights become `t_3`, reshaped buffers
    `unsqueeze_1`) the name of the parameter they hold, with TRANSPOSED appended when transposed,
    so that training can restore a model from a bundle (`train --init-from`; the manifold encoder is
    training-only and in no graph, so it is the one part a bundle cannot restore). A tensor is named
    only when exactly one parameter holds those values; the graph computes the same either way."""
    import onnx
    from onnx import numpy_helper

    m = onnx.load_from_string(onnx_bytes)
    g = m.graph
    state, seen = {}, set()
    for k, v in model.state_dict(keep_vars=True).items():  # a shared module's tensors once
        if v.is_floating_point() and v.data_ptr() not in seen:
            seen.add(v.data_ptr())
            state[k] = v.detach().cpu().numpy()
    taken = {i.name for i in g.initializer}
    rename = {}
    for init in g.initializer:
        if init.name in state:
            continue
        arr = numpy_helper.to_array(init)
        if arr.dtype != np.float32 or arr.size < 2:
            continue
        hits = []
        for k, v in state.items():
            if v.size != arr.size:
                continue
            if arr.shape == v.shape and np.array_equal(arr, v):
                hits.append(k)
            elif v.ndim == 2 and arr.shape == v.T.shape and np.array_equal(arr, v.T):
                hits.append(k + TRANSPOSED)
            elif v.ndim != 2 and arr.shape != v.shape and np.array_equal(arr.reshape(-1), v.reshape(-1)):
                hits.append(k)  # a reshaped buffer (e.g. a per-channel mean unsqueezed to (1, C, 1))
        if len(hits) == 1 and hits[0] not in taken:
            rename[init.name] = hits[0]
            taken.add(hits[0])
    if not rename:
        return onnx_bytes
    for init in g.initializer:
        init.name = rename.get(init.name, init.name)
    for node in g.node:
        for i, x in enumerate(node.input):
            if x in rename:
                node.input[i] = rename[x]
    onnx.checker.check_model(m)
    return m.SerializeToString()


def to_f16_storage(onnx_bytes: bytes) -> bytes:
    """f32 initializers -> f16 initializers each followed by a Cast to f32 (DESIGN §2)."""
    import onnx
    from onnx import helper, numpy_helper

    m = onnx.load_from_string(onnx_bytes)
    g = m.graph
    new_inits, casts = [], []
    for init in g.initializer:
        if init.data_type == onnx.TensorProto.FLOAT and np.prod(init.dims) >= 16:
            arr = numpy_helper.to_array(init).astype(np.float16)
            half = numpy_helper.from_array(arr, init.name + "__f16")
            new_inits.append(half)
            casts.append(helper.make_node("Cast", [half.name], [init.name], to=onnx.TensorProto.FLOAT,
                                          name=init.name + "__cast"))
        else:
            new_inits.append(init)
    del g.initializer[:]
    g.initializer.extend(new_inits)
    nodes = list(g.node)
    del g.node[:]
    g.node.extend(casts + nodes)
    onnx.checker.check_model(m)
    return m.SerializeToString()


F16_GRAPHS = ("style", "target", "step", "phase")  # the offline `pae` graph stays f32 (its DFT needs it)


def round_weights_f16(model: Model):
    """Round every weight the f16 export stores to f16 (the reference the f16 bundle is held to)."""
    with torch.no_grad():
        for name, p in list(model.named_parameters()) + list(model.named_buffers()):
            if p.dtype == torch.float32 and p.numel() >= 16 and not name.startswith("pae."):
                p.copy_(p.half().float())
    return model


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
        "noise": {"std": 0.5, "t_zero": 5, "t_period": 30},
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


def export_all(model: Model, f16: bool) -> dict:
    graphs = {}
    for name in ("style", "target", "step", "phase", "pae"):
        data = export_graph(model, name)
        graphs[name] = to_f16_storage(data) if f16 and name in F16_GRAPHS else data
    return graphs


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
        from .train import bundle_from_run

        bundle, model = bundle_from_run(args.run, cfg, args.f16)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    data = write_bundle(args.out, bundle, f16_styles=args.f16_styles)
    if args.official_state_dict:
        from .official import official_state_dict

        torch.save(official_state_dict(model), args.official_state_dict)
    print(f"wrote {args.out} ({len(data) / 1e6:.2f} MB): {json.dumps(bundle.manifest['name'])}, "
          f"graphs {', '.join(bundle.graphs)}, styles {bundle.manifest['styles']}, starts {bundle.manifest['starts']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
