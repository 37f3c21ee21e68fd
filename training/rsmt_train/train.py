"""Training CLI: the five stages, in order, each resumable from its checkpoint in RUNDIR.

    python -m rsmt_train.train phase           --config compact --data DIR --run runs/compact --steps 3000
    python -m rsmt_train.train label           --config compact --data DIR --run runs/compact
    python -m rsmt_train.train phase-estimator --config compact --data DIR --run runs/compact --steps 3000
    python -m rsmt_train.train manifold        --config compact --data DIR --run runs/compact --steps 20000
    python -m rsmt_train.train sampler         --config compact --data DIR --run runs/compact --steps 20000

Each stage starts from the previous stage's final weights (RUNDIR/<stage>.pt), or from a bundle
(`--init-from X.rsmt`, whose ONNX initializers carry every weight the runtime uses). Checkpoints
are written every `--checkpoint-every` seconds and at the end; re-running a stage resumes it.
Loss curves go to RUNDIR/<stage>_loss.png and RUNDIR/log.jsonl.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from . import augment
from . import features as ft
from . import geometry as g
from .config import ModelConfig, get_config
from .datasets import CONFIGS as DATASETS
from .layout import Layout
from .nets import CACHE_NAMES, Model, layer_norm  # noqa: F401  (layer_norm re-exported for tests)
from .preprocess import Prepared, preprocess

STAGES = ("phase", "label", "phase-estimator", "manifold", "sampler")
POS_SCALE = 21.0  # reference §1.2: position losses divide by a mean bone length of 21 cm
FPS = 30.0
# Manifold training windows: the reference's 26 frames (24 predicted); longer windows make the
# decoder's accumulated rotation drift part of the loss.
MANIFOLD_FRAMES = 26


# --- data ---------------------------------------------------------------------------------------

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

    @property
    def skel(self):
        return self.prep.skeleton


def load_data(dataset: str, data_dir: Path, cache: Path, heldout=()) -> TrainData:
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
    yaw = g.yaw_to_align(np.cross(r - l, ft.UP), np.array([1.0, 0.0, 0.0]))  # (B, 4)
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


# --- torch geometry for losses -------------------------------------------------------------------

def sixd_to_matrix_t(r6):
    a1, a2 = r6[..., 0:3], r6[..., 3:6]
    b1 = F.normalize(a1, dim=-1)
    b2 = F.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-2)


def full_positions(p_flat, r6_flat, skel, offsets_t, pos_index):
    """All joint positions: predicted for pos joints, FK from the parent for the others (cm)."""
    J = skel.num_joints
    shp = p_flat.shape[:-1]
    p = p_flat.reshape(shp + (-1, 3))
    R = sixd_to_matrix_t(r6_flat.reshape(shp + (J, 6)))
    X = [None] * J
    for i, j in enumerate(skel.pos_joints):
        X[j] = p[..., i, :]
    for j in range(1, J):
        if X[j] is None:
            pj = skel.parents[j]
            X[j] = X[pj] + torch.einsum("...ij,j->...i", R[..., pj, :, :], offsets_t[j])
    return torch.stack(X, dim=-2)


def foot_contact_loss(v_pred, v_gt):
    """Reference §4 L_foot on foot-joint velocities (..., K, 3), raw cm/frame."""
    speed = torch.linalg.vector_norm(v_gt, dim=-1)
    x = torch.clamp(2.0 * (speed - 0.5), 0.0, 1.0)
    delta = torch.where(speed < 0.5, torch.ones_like(speed), 2 * x ** 3 - 3 * x ** 2 + 1)
    delta = torch.where(speed > 1.0, torch.zeros_like(speed), delta)
    n = (delta >= 0.01).sum().clamp(min=1)
    return (delta * ((v_pred ** 2).sum(-1) + 1e-6)).sum() / n


# --- checkpoints and logs ------------------------------------------------------------------------

class Run:
    def __init__(self, path: Path, cfg: ModelConfig, layout: Layout):
        self.path, self.cfg, self.layout = path, cfg, layout
        path.mkdir(parents=True, exist_ok=True)
        meta = path / "config.json"
        if meta.exists():
            saved = json.loads(meta.read_text())
            if saved["config"] != cfg.to_dict():
                raise SystemExit(f"{path} was trained with another config; use a new --run directory")
        else:
            meta.write_text(json.dumps({"config": cfg.to_dict(), "layout": [layout.joints, layout.pos_joints]},
                                       indent=1))

    def ckpt(self, stage):
        return self.path / f"{stage}.pt"

    def latest_model_state(self, stage):
        """The weights a stage starts from: its own checkpoint, else the latest earlier stage's."""
        order = [s for s in STAGES if s != "label"]
        i = order.index(stage)
        for s in reversed(order[: i + 1]):
            if self.ckpt(s).exists():
                return torch.load(self.ckpt(s), map_location="cpu", weights_only=False), s
        return None, None

    def log(self, rec: dict):
        with open(self.path / "log.jsonl", "a") as f:
            f.write(json.dumps(rec) + "\n")


def init_from_bundle(model: Model, bundle_path: Path) -> int:
    """Copy every ONNX initializer of a bundle whose name is a model parameter (shape-matched).

    The phase autoencoder is never read back: its exported convolutions carry their batch norms
    folded in under the same names, so copying them would apply each norm twice. A run that needs
    the PAE keeps `phase.pt` (or retrains the phase stage, a few minutes)."""
    import onnx
    from onnx import numpy_helper

    from .bundle import read_bundle
    from .export import TRANSPOSED

    b = read_bundle(bundle_path)
    # graph initializer prefix -> model key prefix (export.name_initializers names by model key)
    prefixes = {"sampler.": "sampler.", "est.": "phase_estimator.", "phase_estimator.": "phase_estimator.",
                "manifold.": "manifold."}
    state = model.state_dict()
    n = 0
    for data in b.graphs.values():
        m = onnx.load_from_string(data)
        for init in m.graph.initializer:
            name = init.name[:-5] if init.name.endswith("__f16") else init.name
            transposed = name.endswith(TRANSPOSED)
            name = name[:-len(TRANSPOSED)] if transposed else name
            for src, dst in prefixes.items():
                if name.startswith(src):
                    key = dst + name[len(src):]
                    if key in state:
                        arr = torch.from_numpy(numpy_helper.to_array(init).astype(np.float32).copy())
                        if transposed:
                            arr = arr.T
                        elif arr.shape != state[key].shape and arr.numel() == state[key].numel() \
                                and state[key].dim() != 2:
                            arr = arr.reshape(state[key].shape)  # an unsqueezed buffer
                        if arr.shape == state[key].shape:
                            state[key].copy_(arr)
                            n += 1
    model.load_state_dict(state)
    return n


def adopt_manifold(model: Model, ckpt: Path) -> int:
    """Replace the manifold (VAE) weights with a checkpoint's (e.g. another run's manifold.pt, a
    longer-trained decoder); the sampler then continues against the new decoder."""
    src = torch.load(ckpt, map_location="cpu", weights_only=False)["model"]
    state = model.state_dict()
    keys = [k for k in src if k.startswith("manifold.")]
    for k in keys:
        if k not in state or state[k].shape != src[k].shape:
            raise SystemExit(f"{ckpt}: {k} does not fit this config's manifold")
        state[k].copy_(src[k])
    if not keys:
        raise SystemExit(f"{ckpt} holds no manifold weights")
    model.load_state_dict(state)
    return len(keys)


def share_phase(model: Model, run: Run, other: Path) -> int:
    """Copy the phase autoencoder and phase estimator weights, and the labels, of another run."""
    ck = other / "phase-estimator.pt"
    if not ck.exists() or not (other / "labels.npz").exists():
        raise SystemExit(f"{other} has no finished phase-estimator stage and labels")
    src = torch.load(ck, map_location="cpu", weights_only=False)["model"]
    state = model.state_dict()
    keys = [k for k in src if k.startswith(("pae.", "phase_estimator."))]
    for k in keys:
        if k not in state or state[k].shape != src[k].shape:
            raise SystemExit(f"{other}: {k} does not fit this config's phase networks")
        state[k].copy_(src[k])
    model.load_state_dict(state)
    if not (run.path / "labels.npz").exists():
        shutil.copyfile(other / "labels.npz", run.path / "labels.npz")
    return len(keys)


def plot_losses(run: Run, stage: str, history: list):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    if not history:
        return
    steps = [h["step"] for h in history]
    fig, ax = plt.subplots(figsize=(7, 4))
    for key in history[-1]:
        if key in ("step", "time", "lr"):
            continue
        ax.plot(steps, [h.get(key, np.nan) for h in history], label=key)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_title(f"{stage} losses ({run.cfg.name})")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(run.path / f"{stage.replace('-', '_')}_loss.png", dpi=110)
    plt.close(fig)


class Trainer:
    """The shared loop: resume, step, log, checkpoint by wall time, plot."""

    def __init__(self, run: Run, stage: str, model: Model, params, steps: int, lr: float, args, sched=None,
                 weight_decay=0.0):
        self.run, self.stage, self.model, self.steps = run, stage, model, steps
        self.params = [p for p in params if p.requires_grad]
        self.opt = torch.optim.Adam(self.params, lr=lr, betas=(0.5, 0.9), amsgrad=True, weight_decay=weight_decay)
        self.sched = sched
        self.lr = lr
        self.step = 0
        self.history = []
        self.args = args
        ck = run.ckpt(stage)
        if ck.exists():
            st = torch.load(ck, map_location="cpu", weights_only=False)
            model.load_state_dict(st["model"])
            if "opt" in st and not st.get("done"):
                self.opt.load_state_dict(st["opt"])
            self.step, self.history = st["step"], st["history"]
            print(f"{stage}: resumed at step {self.step} from {ck}")

    def lr_at(self, step):
        return self.lr if self.sched is None else self.sched(step)

    def save(self, done=False):
        tmp = self.run.ckpt(self.stage).with_suffix(".tmp")
        torch.save({"model": self.model.state_dict(), "opt": self.opt.state_dict(), "step": self.step,
                    "history": self.history, "done": done, "config": self.run.cfg.to_dict()}, tmp)
        os.replace(tmp, self.run.ckpt(self.stage))

    def fit(self, step_fn, val_fn=None, log_every=50):
        from tqdm import tqdm

        last_ck = time.time()
        t0 = time.time()
        acc = {}
        bar = tqdm(total=self.steps, initial=self.step, desc=self.stage, disable=not sys.stderr.isatty())
        # SIGTERM/SIGINT end the run cleanly after the current step, with a checkpoint.
        stop = []
        handler = lambda *_: stop.append(True)  # noqa: E731
        old = {sig: signal.signal(sig, handler) for sig in (signal.SIGTERM, signal.SIGINT)}
        while self.step < self.steps and not stop:
            for gr in self.opt.param_groups:
                gr["lr"] = self.lr_at(self.step)
            self.model.train()
            losses = step_fn(self.step)
            total = losses["loss"]
            self.opt.zero_grad(set_to_none=True)
            total.backward()
            torch.nn.utils.clip_grad_norm_(self.params, 1.0)
            self.opt.step()
            self.step += 1
            for k, v in losses.items():
                acc.setdefault(k, []).append(float(v.detach()))
            bar.update(1)
            if self.step % log_every == 0 or self.step == self.steps:
                rec = {"step": self.step, "time": round(time.time() - t0, 1)}
                rec.update({k: float(np.mean(v)) for k, v in acc.items()})
                if val_fn is not None:
                    self.model.eval()
                    with torch.no_grad():
                        rec.update({f"val_{k}": float(v) for k, v in val_fn().items()})
                acc = {}
                self.history.append(rec)
                self.run.log({"stage": self.stage, **rec})
                bar.set_postfix(loss=f"{rec['loss']:.4g}")
                if not sys.stderr.isatty():
                    print(json.dumps({"stage": self.stage, **rec}), flush=True)
            if time.time() - last_ck > self.args.checkpoint_every:
                self.save()
                plot_losses(self.run, self.stage, self.history)
                last_ck = time.time()
        bar.close()
        for sig, h in old.items():
            signal.signal(sig, h)
        if stop:
            self.save()
            plot_losses(self.run, self.stage, self.history)
            print(f"{self.stage}: stopped at step {self.step}, checkpoint written", flush=True)
            return self.history
        self.save(done=True)
        plot_losses(self.run, self.stage, self.history)
        return self.history


def linear_decay(lr, start, end, lr_end):
    def f(step):
        if step < start:
            return lr
        t = min(1.0, (step - start) / max(1, end - start))
        return lr + (lr_end - lr) * t
    return f


# --- stage 1: phase autoencoder ------------------------------------------------------------------

def pae_windows(data: TrainData, takes, centres):
    """(B, 3J, W) displacement windows centred on frames, edge-padded, mean removed per channel."""
    W = 61
    half = W // 2
    out = np.empty((len(takes), data.pae.shape[1], W), np.float32)
    for b, (t, c) in enumerate(zip(takes, centres)):
        a, n = int(data.prep.take_start[t]), int(data.prep.take_length[t])
        idx = np.clip(np.arange(c - half, c + half + 1), 0, n - 1) + a
        w = data.pae[idx].T
        out[b] = w - w.mean(axis=1, keepdims=True)
    return out


def stage_phase(model, data, run, args):
    pae = model.pae
    rng = np.random.default_rng(args.seed)
    B = args.batch or 64

    def batch(takes):
        t = rng.choice(takes, size=B)
        c = (rng.random(B) * data.prep.take_length[t]).astype(np.int64)
        return torch.from_numpy(pae_windows(data, t, c))

    def step_fn(step):
        x = batch(data.train_takes)
        y, _, _ = pae(x)
        return {"loss": F.mse_loss(y, x)}

    def val_fn():
        x = batch(data.val_takes)
        return {"loss": F.mse_loss(pae(x)[0], x)}

    tr = Trainer(run, "phase", model, pae.parameters(), args.steps or 3000, 1e-3, args, weight_decay=1e-4)
    return tr.fit(step_fn, val_fn)


# --- stage 2: labels ----------------------------------------------------------------------------

def stage_label(model, data, run, args):
    """Phase, amplitude and frequency for every frame of every take (padded at the ends)."""
    t0 = time.time()
    labels = compute_labels(model, data)
    np.savez_compressed(run.path / "labels.npz", **labels)
    print(f"label: {data.gpos.shape[0]} frames labelled in {time.time() - t0:.1f} s -> {run.path / 'labels.npz'}")
    return []


def compute_labels(model, data) -> dict:
    """The phase autoencoder's labels: "phase" (F, 2P), "amp" (F, P), "freq" (F, P) per frame."""
    pae = model.pae.eval()
    P = model.cfg.phase
    Fr = data.gpos.shape[0]
    phase = np.zeros((Fr, 2 * P), np.float32)
    amp = np.zeros((Fr, P), np.float32)
    with torch.no_grad():
        for t in range(data.prep.num_takes):
            a, n = int(data.prep.take_start[t]), int(data.prep.take_length[t])
            for s in range(0, n, 512):
                cs = np.arange(s, min(n, s + 512))
                x = torch.from_numpy(pae_windows(data, np.full(len(cs), t), cs))
                pv, A, _ = pae.phase_vector(x)
                phase[a + cs] = pv.numpy()
                amp[a + cs] = A.numpy()
    # frequency target (reference §5.7): wrapped change of the phase shift per second
    S = np.arctan2(phase[:, 1::2], phase[:, 0::2]) / (2 * np.pi)
    freq = np.zeros_like(amp)
    for t in range(data.prep.num_takes):
        a, n = int(data.prep.take_start[t]), int(data.prep.take_length[t])
        dS = S[a + 1:a + n] - S[a:a + n - 1]
        dS = (dS + 0.5) % 1.0 - 0.5
        freq[a + 1:a + n] = dS * FPS
        freq[a] = freq[a + 1] if n > 1 else 0
    return {"phase": phase, "amp": amp, "freq": freq}


def load_labels(data, run):
    f = run.path / "labels.npz"
    if not f.exists():
        raise SystemExit(f"{f} is missing: run the `label` stage first")
    z = np.load(f)
    data.labels = {k: z[k] for k in ("phase", "amp", "freq")}
    if data.labels["phase"].shape[0] != data.gpos.shape[0]:
        raise SystemExit("labels.npz does not match the data: re-run `label`")


# --- stage 3: causal phase estimator --------------------------------------------------------------

def estimator_batch(data, rng, takes, B):
    t, s = sample_windows(data, rng, takes, 10, B)
    f = data.prep.take_start[t] + s + 9  # the last context frame
    ctx = np.stack([data.pae[f - 8 + k] for k in range(9)], axis=1)  # displacements ending at f-8 .. f
    return torch.from_numpy(ctx), torch.from_numpy(data.labels["phase"][f])


def stage_phase_estimator(model, data, run, args):
    load_labels(data, run)
    est = model.phase_estimator
    rng = np.random.default_rng(args.seed + 1)
    B = args.batch or 256

    def step_fn(step):
        x, y = estimator_batch(data, rng, data.train_takes, B)
        return {"loss": F.mse_loss(est(x), y)}

    def val_fn():
        x, y = estimator_batch(data, rng, data.val_takes, B)
        return {"loss": F.mse_loss(est(x), y)}

    tr = Trainer(run, "phase-estimator", model, est.parameters(), args.steps or 3000, 1e-3, args)
    return tr.fit(step_fn, val_fn)


# --- stage 4: manifold ----------------------------------------------------------------------------

class LossGeometry:
    def __init__(self, skel):
        self.skel = skel
        self.offsets = torch.from_numpy(skel.offsets.astype(np.float32))
        self.pos_index = list(skel.pos_joints)
        self.foot_in_pos = [skel.pos_joints.index(j) for j in skel.foot_joints if j in skel.pos_joints]

    def positions(self, p, r6):
        return full_positions(p, r6, self.skel, self.offsets, self.pos_index)


def manifold_batch(data, rng, takes, B, T=MANIFOLD_FRAMES, turn_prob=0.0):
    t, s = sample_windows(data, rng, takes, T, B)
    turn = augment.turn_angles(rng, B, T - 2, FPS, turn_prob) if turn_prob > 0 else None
    p, r6 = canonical_batch(data, t, s, T, ref=1, turn=turn)
    f = (data.prep.take_start[t] + s)[:, None] + np.arange(T)[None]
    return torch.from_numpy(p), torch.from_numpy(r6), torch.from_numpy(data.labels["phase"][f])


def manifold_rollout(model, geo, p, r6, ph, use_foot=True):
    """Autoregressive roll-out of the VAE over frames 1..T-1 (frame 0 only gives velocity)."""
    enc, dec = model.manifold.encoder, model.manifold.decoder
    Jp = model.layout.pos_joints
    B, T = p.shape[:2]
    cur_p, cur_v, cur_r = p[:, 1], p[:, 1] - p[:, 0], r6[:, 1]
    preds_p, preds_r, kls = [], [], []
    for t in range(1, T - 1):
        nxt_p, nxt_v, nxt_r = p[:, t + 1], p[:, t + 1] - p[:, t], r6[:, t + 1]
        rel = cur_p - cur_p[:, 0:3].repeat(1, Jp)
        nrel = nxt_p - nxt_p[:, 0:3].repeat(1, Jp)
        mu, logvar = enc(torch.cat([rel, nrel, cur_v, nxt_v, cur_r, nxt_r], dim=-1))
        z = mu + torch.exp(0.5 * logvar) * torch.randn_like(mu)
        kls.append(-0.5 * torch.mean(1 + logvar - mu ** 2 - logvar.exp()))
        vh, rh = nxt_v[:, 0:3], nxt_r[:, 0:6]
        cond = torch.cat([rel, cur_v, vh, cur_r, rh], dim=-1)
        d = dec(ph[:, t + 1], z, cond)
        dp = torch.cat([vh, d[:, 3:3 * Jp]], dim=-1)
        cur_p = cur_p + dp
        cur_v = dp
        cur_r = torch.cat([rh, cur_r[:, 6:] + d[:, 3 * Jp + 6:]], dim=-1)
        preds_p.append(cur_p)
        preds_r.append(cur_r)
    pp, pr = torch.stack(preds_p, 1), torch.stack(preds_r, 1)
    gp, gr = p[:, 2:], r6[:, 2:]
    Xp, Xg = geo.positions(pp, pr), geo.positions(gp, gr)
    loss_pos = F.mse_loss(Xp / POS_SCALE, Xg / POS_SCALE)
    loss_rot = F.mse_loss(pr, gr)
    kl = torch.stack(kls).mean()
    out = {"pos": loss_pos, "rot": loss_rot, "kl": kl}
    loss = loss_pos + loss_rot + 0.001 * kl
    if use_foot:
        fi = geo.foot_in_pos
        vp = pp.view(B, T - 2, Jp, 3)[:, 1:, fi] - pp.view(B, T - 2, Jp, 3)[:, :-1, fi]
        vg = gp.view(B, T - 2, Jp, 3)[:, 1:, fi] - gp.view(B, T - 2, Jp, 3)[:, :-1, fi]
        out["foot"] = foot_contact_loss(vp, vg)
        loss = loss + 0.1 * out["foot"]
    out["loss"] = loss
    return out


def stage_manifold(model, data, run, args):
    load_labels(data, run)
    geo = LossGeometry(data.skel)
    rng = np.random.default_rng(args.seed + 2)
    B = args.batch or 32
    steps = args.steps or 20000
    T = args.manifold_frames
    lr = args.lr or 1e-3

    def step_fn(step):
        return manifold_rollout(model, geo, *manifold_batch(data, rng, data.train_takes, B, T, args.turn_prob),
                                use_foot=step > steps // 20)

    def val_fn():
        out = manifold_rollout(model, geo, *manifold_batch(data, rng, data.val_takes, B, T))
        return {k: v for k, v in out.items() if k != "kl"}

    params = list(model.manifold.parameters())
    tr = Trainer(run, "manifold", model, params, steps, lr, args,
                 sched=linear_decay(lr, steps // 15, steps, lr / 100))
    return tr.fit(step_fn, val_fn)


# --- stage 5: sampler -----------------------------------------------------------------------------

def tta_tables(cfg: ModelConfig, max_tau: int):
    taus = range(max_tau + 1)
    enc = np.stack([ft.tta_embedding(t, cfg.enc, cfg.tta_max) for t in taus]).astype(np.float32)
    sty = np.stack([ft.tta_embedding(t, cfg.style, cfg.tta_max) for t in taus]).astype(np.float32)
    lam = np.array([ft.noise_lambda(t, 5, 30) for t in taus], np.float32)
    return torch.from_numpy(enc), torch.from_numpy(sty), torch.from_numpy(lam)


class SamplerBatches:
    """Batches of one style: windows of 10 + L frames, and style clips from other takes."""

    def __init__(self, data: TrainData, takes, rng, cfg: ModelConfig, B: int, clip_frames=120, turn_prob=0.0):
        self.data, self.rng, self.cfg, self.B, self.clip_frames = data, rng, cfg, B, clip_frames
        self.turn_prob = turn_prob  # share of windows turned (augment.turn_warp); 0 draws nothing
        styles = data.prep.take_style[takes]
        self.by_style = {int(s): takes[styles == s] for s in np.unique(styles)}
        # style clips may come from any take of the style, of any split the style's training uses
        self.styles = sorted(self.by_style)

    def sample(self, L: int, style=None):
        d = self.data
        s = self.rng.choice(self.styles) if style is None else style
        takes = self.by_style[s]
        longest = int(d.prep.take_length[takes].max())
        L = min(L, longest - 10)
        L = max(L, 1)
        t, st = sample_windows(d, self.rng, takes, 10 + L, self.B)
        turn = augment.turn_angles(self.rng, self.B, L, FPS, self.turn_prob) if self.turn_prob > 0 else None
        p, r6 = canonical_batch(d, t, st, 10 + L, ref=9, turn=turn)
        f = (d.prep.take_start[t] + st)[:, None] + np.arange(10 + L)[None]
        lab = {k: torch.from_numpy(v[f]) for k, v in d.labels.items()}
        ctx = np.stack([d.pae[f[:, 1 + k]] for k in range(9)], axis=1)
        # style clips: other takes of the style where possible, the same length for the batch
        Ls = min(self.clip_frames, int(d.prep.take_length[takes].max()))
        clips = []
        for b in range(self.B):
            cand = takes[(d.prep.take_length[takes] >= Ls) & (d.prep.take_origin[takes] != d.prep.take_origin[t[b]])]
            if len(cand) == 0:
                cand = takes[d.prep.take_length[takes] >= Ls]
            ct = int(self.rng.choice(cand))
            a = int(self.rng.integers(0, d.prep.take_length[ct] - Ls + 1))
            clips.append(d.style_feat[ct][:, a:a + Ls - 1])
        return (torch.from_numpy(p), torch.from_numpy(r6), lab, torch.from_numpy(ctx),
                torch.from_numpy(np.stack(clips)), L, s)


def sampler_rollout(model, geo, tables, batch, est_prob=0.5, noise=True, caches=None):
    """The reference loop of rollout.py in torch, over a batch, with the training losses.
    `caches` (the eight style tensors at batch 1) replaces encoding the batch's style clips."""
    p, r6, lab, ctx, clip, L, _ = batch
    S = model.sampler
    cfg, Jp, P = model.cfg, model.layout.pos_joints, model.cfg.phase
    B = p.shape[0]
    enc_t, sty_t, lam_t = tables
    if caches is None:
        caches = S.encode_style(clip)
    else:
        caches = [c.expand(B, *c.shape[1:]) for c in caches]
    tp, tr = p[:, 9 + L], r6[:, 9 + L]
    s_t = torch.cat([tp - tp[:, 0:3].repeat(1, Jp), tp - p[:, 8 + L], tr], dim=-1)
    latent = S.encode_target(s_t)
    ph0 = lab["phase"][:, 9]
    if est_prob > 0:
        with torch.no_grad():
            est = model.phase_estimator(ctx)
        use = (torch.rand(B, 1) < est_prob).float()
        ph0 = use * est + (1 - use) * ph0
    eps = 0.5 * torch.randn(B, 2 * cfg.enc) if noise else torch.zeros(B, 2 * cfg.enc)
    h = torch.zeros(B, cfg.hidden)
    c = torch.zeros(B, cfg.hidden)

    def run(pos, vel, rot, phase, h, c, tau):
        ti = min(tau, enc_t.shape[0] - 1)
        return S.step(pos, vel, rot, phase, h, c, tp, tr, latent, enc_t[ti].expand(B, -1), sty_t[ti].expand(B, -1),
                      lam_t[ti] * eps, *caches)

    for t in range(1, 9):
        out = run(p[:, t], p[:, t] - p[:, t - 1], r6[:, t], ph0, h, c, L + 9 - t)
        h, c = out[4], out[5]
    pos, vel, rot, phase = p[:, 9], p[:, 9] - p[:, 8], r6[:, 9], ph0
    pp, pr, phs, phat, amps, freqs = [], [], [], [], [], []
    for k in range(L):
        pos, vel, rot, phase, h, c, (p_hat, amp, freq) = run(pos, vel, rot, phase, h, c, L - k)
        pp.append(pos)
        pr.append(rot)
        phs.append(phase)
        phat.append(p_hat)
        amps.append(amp)
        freqs.append(freq)
    pp, pr = torch.stack(pp, 1), torch.stack(pr, 1)
    gp, gr = p[:, 10:10 + L], r6[:, 10:10 + L]
    Xp, Xg = geo.positions(pp, pr), geo.positions(gp, gr)
    ph_gt = lab["phase"][:, 10:10 + L]
    A_gt = lab["amp"][:, 10:10 + L] * 10.0
    F_gt = lab["freq"][:, 10:10 + L]
    out = {
        "pos": F.l1_loss(Xp / POS_SCALE, Xg / POS_SCALE),
        "rot": F.l1_loss(pr, gr),
        "last_pos": F.l1_loss(Xp[:, -1] / POS_SCALE, Xg[:, -1] / POS_SCALE),
        "last_rot": F.l1_loss(pr[:, -1], gr[:, -1]),
        "phase_hat": F.mse_loss(torch.stack(phat, 1), ph_gt),
        "amp": F.mse_loss(torch.stack(amps, 1), A_gt),
        "freq": F.mse_loss(torch.stack(freqs, 1), F_gt),
        "phase": F.mse_loss(torch.stack(phs, 1), ph_gt),
    }
    fi = geo.foot_in_pos
    full_p = torch.cat([p[:, 9:10], pp], 1).view(B, L + 1, Jp, 3)
    full_g = torch.cat([p[:, 9:10], gp], 1).view(B, L + 1, Jp, 3)
    out["foot"] = foot_contact_loss(full_p[:, 1:, fi] - full_p[:, :-1, fi], full_g[:, 1:, fi] - full_g[:, :-1, fi])
    out["loss"] = (out["pos"] + out["rot"] + out["last_pos"] + 0.5 * out["last_rot"] + 0.5 * out["phase_hat"]
                   + 0.5 * out["amp"] + 0.5 * out["freq"] + 0.5 * out["phase"] + 0.01 * out["foot"])
    return out


def set_style_stats(model, data):
    feats = [data.style_feat[t] for t in data.train_takes]
    mean, std = ft.style_stats(feats)
    model.sampler.style_encoder.mean.copy_(torch.from_numpy(mean).float())
    model.sampler.style_encoder.std.copy_(torch.from_numpy(std).float())


def stage_sampler(model, data, run, args):
    load_labels(data, run)
    geo = LossGeometry(data.skel)
    cfg = model.cfg
    rng = np.random.default_rng(args.seed + 3)
    B = args.batch or 32
    steps = args.steps or 20000
    tables = tta_tables(cfg, cfg.max_frames + 10)
    if not run.ckpt("sampler").exists():
        set_style_stats(model, data)
    train_b = SamplerBatches(data, data.train_takes, rng, cfg, B, turn_prob=args.turn_prob)
    val_b = SamplerBatches(data, data.val_takes, np.random.default_rng(99), cfg, B)
    lo, hi = cfg.min_frames, cfg.max_frames
    ramp = max(1, steps // 10 if args.length_ramp is None else args.length_ramp)

    def step_fn(step):
        # the upper bound grows from 2·lo to hi over the first tenth of training (reference §5.7)
        upper = int(min(hi, 2 * lo + (hi - 2 * lo) * step / ramp))
        L = int(rng.integers(lo, max(lo, upper) + 1))
        return sampler_rollout(model, geo, tables, train_b.sample(L))

    def val_fn():
        out = sampler_rollout(model, geo, tables, val_b.sample(40), est_prob=1.0, noise=False)
        return {k: out[k] for k in ("loss", "pos", "last_pos", "phase")}

    for prm in model.manifold.parameters():
        prm.requires_grad_(False)
    S = model.sampler
    params = [p for n, p in S.named_parameters() if not n.startswith("decoder.")]
    lr = args.lr or 1e-3
    # `campaign`: a constant rate, for a run continued over many sessions (no decay to the floor
    # within one stretch); `linear`: constant to half-way, then down to lr/10 at the last step.
    sched = None if args.schedule == "campaign" else linear_decay(lr, steps // 2, steps, lr / 10)
    tr = Trainer(run, "sampler", model, params, steps, lr, args, sched=sched)
    if args.manifold_from:
        n = adopt_manifold(model, args.manifold_from)
        run.log({"stage": "sampler", "step": tr.step, "manifold_from": str(args.manifold_from), "tensors": n})
        print(f"sampler: {n} manifold tensors from {args.manifold_from} at step {tr.step}")
    hist = tr.fit(step_fn, val_fn, log_every=25)
    for prm in model.manifold.parameters():
        prm.requires_grad_(True)
    return hist


# --- run -> model / bundle --------------------------------------------------------------------------

def load_run_model(run_dir: Path, f16: bool = False) -> Model:
    meta = json.loads((Path(run_dir) / "config.json").read_text())
    cfg = ModelConfig.from_dict(meta["config"])
    model = Model(Layout(*meta["layout"]), cfg, FPS)
    for s in reversed([s for s in STAGES if s != "label"]):
        ck = Path(run_dir) / f"{s}.pt"
        if ck.exists():
            model.load_state_dict(torch.load(ck, map_location="cpu", weights_only=False)["model"])
            break
    model.eval()
    if f16:
        from .export import round_weights_f16

        round_weights_f16(model)
    return model


STYLE_CLIPS_PER_CACHE = 1  # clips combined into one built-in style cache (each adds 111 attention frames, ~0.45 MB at compact size)
STYLE_CLIP_FRAMES = 120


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
        return ft.global_to_pose(data.gpos[f].astype(np.float64), data.grot[f].astype(np.float64), skel, 100.0)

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
    from .bundle import Bundle
    from .export import build_manifest, export_all, git_commit
    from .rot_stats import training_rot_stats

    run_dir = Path(run_dir)
    meta = json.loads((run_dir / "config.json").read_text())
    run_cfg = ModelConfig.from_dict(meta["config"])
    if cfg is not None and cfg.name != run_cfg.name:
        raise SystemExit(f"{run_dir} holds a {run_cfg.name!r} model, not {cfg.name!r}")
    dmeta = json.loads((run_dir / "data.json").read_text())
    data = load_data(dmeta["dataset"], Path(dmeta["data"]), run_dir.parent / ".cache",
                     [s for s in dmeta.get("heldout", "").split(",") if s])
    model = load_run_model(run_dir, f16=f16)
    steps, losses = {}, {}
    for s in STAGES:
        ck = run_dir / f"{s}.pt"
        if ck.exists():
            st = torch.load(ck, map_location="cpu", weights_only=False)
            steps[s] = st["step"]
            if st["history"]:
                losses[s] = {k: round(v, 5) for k, v in st["history"][-1].items() if k not in ("step", "time")}
    provenance = {"init": "trained", "run": str(run_dir), "config": run_cfg.name, "config_values": run_cfg.to_dict(),
                  "data": dmeta["dataset"], "files": dmeta["files"], "heldout": dmeta.get("heldout", ""),
                  "data_fingerprint": dmeta.get("fingerprint", ""), "steps": steps, "losses": losses,
                  "commit": git_commit()}
    from .datasets import CONFIGS as DS

    manifest = build_manifest(run_cfg, data.skel, f"{run_cfg.name}-{dmeta['dataset']}", "f16" if f16 else "f32",
                              provenance, DS[dmeta["dataset"]].licence)
    mean, std = l2p_stats(data)
    graphs = export_all(model, f16)
    stats = {"pos_mean": mean, "pos_std": std, **training_rot_stats(data)}  # rotation ranges: docs/bundle.md §5.1
    bundle = Bundle(manifest, graphs, stats, builtin_styles(model, data), builtin_starts(data))
    return bundle, model


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("stage", choices=STAGES)
    ap.add_argument("--config", required=True)
    ap.add_argument("--data", type=Path, default=Path(os.environ.get(
        "RSMT_DATA_DIR", Path(__file__).resolve().parents[3] / "shared" / "data" / "mocap")))
    ap.add_argument("--dataset", default="bandai", choices=sorted(DATASETS))
    ap.add_argument("--run", type=Path, required=True)
    ap.add_argument("--cache", type=Path, default=None, help="preprocessing cache (default RUNDIR/../.cache)")
    ap.add_argument("--heldout", default="", help="comma-separated styles kept out of training")
    ap.add_argument("--steps", type=int, default=0, help="total steps of this stage (0 = the stage default)")
    ap.add_argument("--batch", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--checkpoint-every", type=float, default=180.0, help="seconds between checkpoints")
    ap.add_argument("--lr", type=float, default=0.0, help="peak learning rate (0 = the stage default)")
    ap.add_argument("--schedule", default="linear", choices=("linear", "campaign"),
                    help="sampler learning-rate schedule: linear decay over the second half, or constant")
    ap.add_argument("--length-ramp", type=int, default=None,
                    help="sampler steps over which the transition-length bound grows to max_frames "
                    "(default a tenth of --steps; 1 = the full range from the start)")
    ap.add_argument("--turn-prob", type=float, default=0.0,
                    help="manifold, sampler: share of training windows bent into turns (rsmt_train.augment; 0: none)")
    ap.add_argument("--manifold-frames", type=int, default=MANIFOLD_FRAMES,
                    help="manifold: frames per training window (the first two give the start state)")
    ap.add_argument("--manifold-from", type=Path,
                    help="sampler: continue against the manifold weights of this checkpoint (a run's manifold.pt)")
    ap.add_argument("--init-from", type=Path, help="start from the weights of a bundle")
    ap.add_argument("--phase-from", type=Path, help="take the phase autoencoder, its labels and the phase "
                    "estimator from another run on the same data (configs that share them, e.g. a size study)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    cfg = get_config(args.config)
    cache = args.cache or (args.run.parent / ".cache")
    data = load_data(args.dataset, args.data, cache, [s for s in args.heldout.split(",") if s])
    skel = data.skel
    layout = Layout(skel.num_joints, skel.num_pos_joints)
    run = Run(args.run, cfg, layout)
    (run.path / "data.json").write_text(json.dumps({
        "dataset": args.dataset, "data": str(args.data), "files": int(len(set(data.prep.take_source))),
        "heldout": args.heldout, "fingerprint": data.prep.meta.get("fingerprint", ""),
        "skeleton": skel.to_manifest(100.0), "styles": list(data.prep.styles)}, indent=1))
    model = Model(layout, cfg, FPS)
    state, src = run.latest_model_state(args.stage if args.stage != "label" else "phase")
    if state is not None:
        model.load_state_dict(state["model"])
        print(f"{args.stage}: starting from {src} weights")
    if args.init_from:
        n = init_from_bundle(model, args.init_from)
        print(f"{args.stage}: {n} tensors from {args.init_from}")
    if args.phase_from and state is None:
        n = share_phase(model, run, args.phase_from)
        print(f"{args.stage}: {n} phase tensors and the labels from {args.phase_from}")
    fn = {"phase": stage_phase, "label": stage_label, "phase-estimator": stage_phase_estimator,
          "manifold": stage_manifold, "sampler": stage_sampler}[args.stage]
    fn(model, data, run, args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
