"""The five training stages, each a function of (model, data, run, hyperparameters).

Their hyperparameters are `config.STAGE_CONFIGS`; `train.py` is the command line that runs one.
Every stage but `label` trains through `runs.Trainer` (how: `runs.Loop`) and so resumes from its
checkpoint; its step draws each stream's windows from the stream's RNG (parallel.py), and its
validation batches from an RNG of their own.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from . import features as ft
from .batches import SamplerBatches, estimator_batch, manifold_batch
from .config import ModelConfig, StageConfig
from .constants import FPS
from .losses import LossGeometry, manifold_rollout, sampler_rollout, tta_tables
from .nets import Model
from .parallel import to_device
from .runs import Loop, Run, Trainer, adopt_manifold, checkpoint_exists
from .train_data import TrainData, load_labels, pae_windows


# --- stage 1: phase autoencoder ------------------------------------------------------------------

def stage_phase(model: Model, data: TrainData, run: Run, hp: StageConfig, seed: int, loop: Loop = Loop()):
    pae = model.pae
    val_rng = np.random.default_rng(seed + hp.seed)
    W, dev = model.cfg.pae_window, loop.procs.device
    trainer = Trainer(run, "phase", model, pae, hp, seed + hp.seed, loop)

    def batch(rng, takes):
        B = trainer.batch
        t = rng.choice(takes, size=B)
        c = (rng.random(B) * data.prep.take_length[t]).astype(np.int64)
        return torch.from_numpy(pae_windows(data, t, c, W)).to(dev)

    def step_fn(step, stream):
        x = batch(stream.rng, data.train_takes)
        y, _, _ = pae(x)
        return {"loss": F.mse_loss(y, x)}

    def val_fn():
        x = batch(val_rng, data.val_takes)
        return {"loss": F.mse_loss(pae(x)[0], x)}

    return trainer.fit(step_fn, val_fn)


# --- stage 2: labels ----------------------------------------------------------------------------

def stage_label(model: Model, data: TrainData, run: Run):
    """Phase, amplitude and frequency for every frame of every take (padded at the ends)."""
    t0 = time.time()
    labels = compute_labels(model, data)
    np.savez_compressed(run.path / "labels.npz", **labels)
    print(f"label: {data.gpos.shape[0]} frames labelled in {time.time() - t0:.1f} s -> {run.path / 'labels.npz'}")
    return []


def compute_labels(model: Model, data: TrainData, phase_vector=None) -> dict:
    """The phase autoencoder's labels: "phase" (F, 2P), "amp" (F, P), "freq" (F, P) per frame.

    `phase_vector(windows) -> (phase, amp, ...)` stands in for the model's own PAE (for instance
    a bundle's `pae` graph in onnxruntime, when the run's phase.pt is not at hand)."""
    pae = model.pae.eval()
    phase_vector = phase_vector or pae.phase_vector
    P, W = model.cfg.phase, model.cfg.pae_window
    dev = next(pae.parameters()).device
    Fr = data.gpos.shape[0]
    phase = np.zeros((Fr, 2 * P), np.float32)
    amp = np.zeros((Fr, P), np.float32)
    with torch.no_grad():
        for t in range(data.prep.num_takes):
            a, n = int(data.prep.take_start[t]), int(data.prep.take_length[t])
            for s in range(0, n, 512):
                cs = np.arange(s, min(n, s + 512))
                x = torch.from_numpy(pae_windows(data, np.full(len(cs), t), cs, W)).to(dev)
                pv, A = phase_vector(x)[:2]
                phase[a + cs] = pv.cpu().numpy() if torch.is_tensor(pv) else pv
                amp[a + cs] = A.cpu().numpy() if torch.is_tensor(A) else A
    # frequency target: wrapped change of the phase shift per second
    S = np.arctan2(phase[:, 1::2], phase[:, 0::2]) / (2 * np.pi)
    freq = np.zeros_like(amp)
    for t in range(data.prep.num_takes):
        a, n = int(data.prep.take_start[t]), int(data.prep.take_length[t])
        dS = S[a + 1:a + n] - S[a:a + n - 1]
        dS = (dS + 0.5) % 1.0 - 0.5
        freq[a + 1:a + n] = dS * FPS
        freq[a] = freq[a + 1] if n > 1 else 0
    return {"phase": phase, "amp": amp, "freq": freq}


# --- stage 3: causal phase estimator --------------------------------------------------------------

def stage_phase_estimator(model: Model, data: TrainData, run: Run, hp: StageConfig, seed: int,
                          loop: Loop = Loop()):
    load_labels(data, run.path)
    est = model.phase_estimator
    val_rng = np.random.default_rng(seed + hp.seed)
    dev = loop.procs.device
    trainer = Trainer(run, "phase-estimator", model, est, hp, seed + hp.seed, loop)

    def step_fn(step, stream):
        x, y = to_device(estimator_batch(data, stream.rng, data.train_takes, trainer.batch), dev)
        return {"loss": F.mse_loss(est(x), y)}

    def val_fn():
        x, y = to_device(estimator_batch(data, val_rng, data.val_takes, trainer.batch), dev)
        return {"loss": F.mse_loss(est(x), y)}

    return trainer.fit(step_fn, val_fn)


# --- stage 4: manifold ----------------------------------------------------------------------------

def stage_manifold(model: Model, data: TrainData, run: Run, hp: StageConfig, seed: int, loop: Loop = Loop()):
    load_labels(data, run.path)
    dev = loop.procs.device
    geo = LossGeometry(data.skel, dev)
    val_rng = np.random.default_rng(seed + hp.seed)
    foot_from = hp.at(hp.foot_from)
    trainer = Trainer(run, "manifold", model, model.manifold, hp, seed + hp.seed, loop)

    def step_fn(step, stream):
        batch = manifold_batch(data, stream.rng, data.train_takes, trainer.batch, hp.window, hp.turn_prob)
        return manifold_rollout(model, geo, *to_device(batch, dev), use_foot=step > foot_from, weights=hp.losses)

    def val_fn():
        batch = manifold_batch(data, val_rng, data.val_takes, trainer.batch, hp.window)
        out = manifold_rollout(model, geo, *to_device(batch, dev), weights=hp.losses)
        return {k: v for k, v in out.items() if k != "kl"}

    return trainer.fit(step_fn, val_fn)


# --- stage 5: sampler -----------------------------------------------------------------------------

def set_style_stats(model: Model, data: TrainData):
    """The style encoder's input normalisation from the training takes."""
    feats = [data.style_feat[t] for t in data.train_takes]
    mean, std = ft.style_stats(feats)
    model.sampler.style_encoder.mean.copy_(torch.from_numpy(mean).float())
    model.sampler.style_encoder.std.copy_(torch.from_numpy(std).float())


def transition_frames(hp: StageConfig, cfg: ModelConfig, seed: int, step: int) -> int:
    """The transition length of a sampler step, the same in every process and on resume: uniform
    in [min_frames, upper], the upper bound growing from 2·min_frames to max_frames over the
    length ramp (as the RSMT paper's sampler training), and at most `short_frames` before `long_from`."""
    lo, hi = cfg.min_frames, cfg.max_frames
    upper = int(min(hi, 2 * lo + (hi - 2 * lo) * step / max(1, hp.at(hp.length_ramp))))
    if hp.short_frames and step < hp.at(hp.long_from):
        upper = min(upper, hp.short_frames)
    return int(np.random.default_rng([seed, step]).integers(lo, max(lo, upper) + 1))


def stage_sampler(model: Model, data: TrainData, run: Run, hp: StageConfig, seed: int, loop: Loop = Loop(),
                  manifold_from: Path | None = None):
    """`manifold_from`: a checkpoint whose manifold (VAE) weights replace the model's once the
    sampler has resumed (runs.adopt_manifold), so the sampler continues against that decoder."""
    load_labels(data, run.path)
    dev = loop.procs.device
    geo = LossGeometry(data.skel, dev)
    cfg = model.cfg
    tables = to_device(tta_tables(cfg, cfg.max_frames + 10), dev)
    if not checkpoint_exists(run.ckpt("sampler")) and loop.resume_from is None:
        set_style_stats(model, data)
    for prm in model.manifold.parameters():
        prm.requires_grad_(False)  # the sampler's decoder is the manifold's, frozen
    trainer = Trainer(run, "sampler", model, model.sampler, hp, seed + hp.seed, loop)
    train_b = SamplerBatches(data, data.train_takes, None, cfg, trainer.batch, turn_prob=hp.turn_prob,
                             per_clip=hp.clip_windows)
    val_b = SamplerBatches(data, data.val_takes, np.random.default_rng(hp.val_seed), cfg, trainer.batch)

    def step_fn(step, stream):
        batch = train_b.sample(transition_frames(hp, cfg, seed + hp.seed, step), rng=stream.rng)
        return sampler_rollout(model, geo, tables, to_device(batch, dev), est_prob=hp.est_prob, weights=hp.losses)

    def val_fn():
        out = sampler_rollout(model, geo, tables, to_device(val_b.sample(hp.val_frames), dev), est_prob=1.0,
                              noise=False, weights=hp.losses)
        return {k: out[k] for k in ("loss", "pos", "last_pos", "phase")}

    if manifold_from is not None:
        n = adopt_manifold(model, manifold_from)
        if loop.procs.main:
            run.log({"stage": "sampler", "step": trainer.step, "manifold_from": str(manifold_from), "tensors": n})
        trainer.say(f"sampler: {n} manifold tensors from {manifold_from} at step {trainer.step}")
    hist = trainer.fit(step_fn, val_fn)
    for prm in model.manifold.parameters():
        prm.requires_grad_(True)
    return hist
