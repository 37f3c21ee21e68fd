"""Constants shared by training, export, the reference loop and the evaluator. No torch needed.

The model's own numbers (frame rate, units, the noise schedule) are written into every bundle's
manifest (docs/bundle.md §3); the runtime reads them from there, never from here.

The data pipeline's modules (bvh, datasets, preprocess, geometry, skeleton) keep their own copies
(`preprocess.CONTEXT_FRAMES`, `geometry.EPS`, the repository root in `datasets.default_data_dir`):
their source bytes are part of the preprocessing cache's fingerprint, which trained runs and
bundles record (`bundle upgrade --data` checks it), so they stay as they are; a test holds the
copies equal.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]  # the repository root (this file is training/rsmt_train/)

FPS = 30.0  # model frames per second (manifest `fps`); the data are re-timed to it
MODEL_PER_METRE = 100.0  # model units (cm) per metre (manifest `units.model_per_metre`)
UP = np.array([0.0, 1.0, 0.0])  # +Y is up, in the data, the model and the bundle
EPS32 = 1.1920929e-07  # float32 machine epsilon: the floor of a norm where the reference uses one

CONTEXT = 10  # frames of history a transition starts from (frames 0..9 are given)
STYLE_CLIP_FRAMES = 120  # frames of a style clip: built-in style caches, sampler batches, evaluation
# the eight style caches a `style` graph returns and a `step` graph takes (docs/bundle.md §4.1)
CACHE_NAMES = tuple(f"film{i}_{n}" for i in (1, 2) for n in ("gamma", "beta", "keys", "values"))

# Sampler noise (manifest `noise`, docs/bundle.md §6.5): eps ~ N(0, NOISE_STD²) once per transition,
# scaled by features.noise_lambda(tau, NOISE_T_ZERO, NOISE_T_PERIOD), tau the frames to arrival.
NOISE_STD = 0.5
NOISE_T_ZERO = 5
NOISE_T_PERIOD = 30
