"""The five training stages, each a function of (model, data, run, hyperparameters).

Their hyperparameters are `config.STAGE_CONFIGS`; `train.py` is the command line that runs one.
Every stage but `label` trains through `runs.Trainer` and so resumes from its checkpoint.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from . import features as ft
from .batches import SamplerBatches, estimator_batch, manifold_batch
from .config import StageConfig
from .constants import FPS
from .losses import LossGeometry, manifold_rollout, sampler_rollout, tta_tables
from .nets import Model
from .runs import Run, Trainer, adopt_manifold
from .train_data import TrainData, load_labels, pae_windows


# --- stage 1: phase autoencoder ------------------------------------------------------------------

def stage_phase(model: Model, data: TrainData, run: Run, hp: StageConfig, seed: int, checkpoint_every: float):
    pae = model.pae
    rng = np.random.default_rng(seed + hp.seed)
    B, W = hp.batch, model.cfg.pae_window

    def batch(takes):
        t = rng.choice(takes, size=B)
        c = (rng.random(B) * data.prep.take_length[t]).astype(np.int64)
        return torch.from_numpy(pae_windows(data, t, c, W))

    def step_fn(step):
        x = batch(data.train_takes)
        y, _, _ = pae(x)
        return {"loss": F.mse_loss(y, x)}

    def val_fn():
        x = batch(data.val_takes)
        return {"loss": F.mse_loss(pae(x)[0], x)}

    return Trainer(run, "phase", model, pae.parameters(), hp, checkpoint_every).fit(step_fn, val_fn)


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
    Fr = data.gpos.shape[0]
    phase = np.zeros((Fr, 2 * P), np.float32)
    amp = np.zeros((Fr, P), np.float32)
    with torch.no_grad():
        for t in range(data.prep.num_takes):
            a, n = int(data.prep.take_start[t]), int(data.prep.take_length[t])
            for s in range(0, n, 512):
                cs = np.arange(s, min(n, s + 512))
                x = torch.from_numpy(pae_windows(data, np.full(len(cs), t), cs, W))
                pv, A = phase_vector(x)[:2]
                phase[a + cs] = np.asarray(pv)
                amp[a + cs] = np.asarray(A)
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
                          checkpoint_every: float):
    load_labels(data, run.path)
    est = model.phase_estimator
    rng = np.random.default_rng(seed + hp.seed)

    def step_fn(step):
        x, y = estimator_batch(data, rng, data.train_takes, hp.batch)
        return {"loss": F.mse_loss(est(x), y)}

    def val_fn():
        x, y = estimator_batch(data, rng, data.val_takes, hp.batch)
        return {"loss": F.mse_loss(est(x), y)}

    return Trainer(run, "phase-estimator", model, est.parameters(), hp, checkpoint_every).fit(step_fn, val_fn)


# --- stage 4: manifold ----------------------------------------------------------------------------

def stage_manifold(model: Model, data: TrainData, run: Run, hp: StageConfig, seed: int, checkpoint_every: float):
    load_labels(data, run.path)
    geo = LossGeometry(data.skel)
    rng = np.random.default_rng(seed + hp.seed)
    foot_from = hp.at(hp.foot_from)

    def step_fn(step):
        return manifold_rollout(model, geo, *manifold_batch(data, rng, data.train_takes, hp.batch, hp.window,
                                                            hp.turn_prob),
                                use_foot=step > foot_from, weights=hp.losses)

    def val_fn():
        out = manifold_rollout(model, geo, *manifold_batch(data, rng, data.val_takes, hp.batch, hp.window),
                               weights=hp.losses)
        return {k: v for k, v in out.items() if k != "kl"}

    params = list(model.manifold.parameters())
    return Trainer(run, "manifold", model, params, hp, checkpoint_every).fit(step_fn, val_fn)


# --- stage 5: sampler -----------------------------------------------------------------------------

def set_style_stats(model: Model, data: TrainData):
    """The style encoder's input normalisation from the training takes."""
    feats = [data.style_feat[t] for t in data.train_takes]
    mean, std = ft.style_stats(feats)
    model.sampler.style_encoder.mean.copy_(torch.from_numpy(mean).float())
    model.sampler.style_encoder.std.copy_(torch.from_numpy(std).float())


def stage_sampler(model: Model, data: TrainData, run: Run, hp: StageConfig, seed: int, checkpoint_every: float,
                  manifold_from: Path | None = None):
    """`manifold_from`: a checkpoint whose manifold (VAE) weights replace the model's once the
    sampler has resumed (runs.adopt_manifold), so the sampler continues against that decoder."""
    load_labels(data, run.path)
    geo = LossGeometry(data.skel)
    cfg = model.cfg
    rng = np.random.default_rng(seed + hp.seed)
    tables = tta_tables(cfg, cfg.max_frames + 10)
    if not run.ckpt("sampler").exists():
        set_style_stats(model, data)
    train_b = SamplerBatches(data, data.train_takes, rng, cfg, hp.batch, turn_prob=hp.turn_prob)
    val_b = SamplerBatches(data, data.val_takes, np.random.default_rng(hp.val_seed), cfg, hp.batch)
    lo, hi = cfg.min_frames, cfg.max_frames
    ramp = max(1, hp.at(hp.length_ramp))

    def step_fn(step):
        # the upper bound grows from 2·lo to hi over the ramp (as the RSMT paper's sampler training)
        upper = int(min(hi, 2 * lo + (hi - 2 * lo) * step / ramp))
        L = int(rng.integers(lo, max(lo, upper) + 1))
        return sampler_rollout(model, geo, tables, train_b.sample(L), est_prob=hp.est_prob, weights=hp.losses)

    def val_fn():
        out = sampler_rollout(model, geo, tables, val_b.sample(hp.val_frames), est_prob=1.0, noise=False,
                              weights=hp.losses)
        return {k: out[k] for k in ("loss", "pos", "last_pos", "phase")}

    for prm in model.manifold.parameters():
        prm.requires_grad_(False)
    params = [p for n, p in model.sampler.named_parameters() if not n.startswith("decoder.")]
    trainer = Trainer(run, "sampler", model, params, hp, checkpoint_every)
    if manifold_from is not None:
        n = adopt_manifold(model, manifold_from)
        run.log({"stage": "sampler", "step": trainer.step, "manifold_from": str(manifold_from), "tensors": n})
        print(f"sampler: {n} manifold tensors from {manifold_from} at step {trainer.step}")
    hist = trainer.fit(step_fn, val_fn)
    for prm in model.manifold.parameters():
        prm.requires_grad_(True)
    return hist
