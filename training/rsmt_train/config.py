"""Model configurations and their per-step cost, and the training stages' hyperparameters. No torch.

`paper` is the official RSMT size, `compact` the default that ships (<= 7 MFLOP per step, the
budget a game frame affords many characters), `tiny` the size of the committed test fixture.
`small` and `large` bracket `compact` for the size study in training/RESULTS.md. A run keeps its
model configuration in RUNDIR/config.json; the stages' hyperparameters (`STAGE_CONFIGS`) are
not stored.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from fractions import Fraction


@dataclass(frozen=True)
class ModelConfig:
    name: str
    phase: int = 10  # P: phase channels of the phase autoencoder
    latent: int = 32  # z: manifold latent
    enc: int = 256  # state/target/offset encoder output width
    enc_hidden: int = 512  # their hidden width
    style: int = 512  # FiLM width of E_sty and of the head's FiLM block
    style_conv: int = 512  # style encoder conv channels (its output is projected to `style` if different)
    hidden: int = 1024  # LSTM hidden size
    head_hidden: int = 1024  # head: [h, phase, h_target] -> head_hidden -> style (FiLM) -> head_out -> outputs
    head_out: int = 512
    experts: int = 8  # manifold decoder experts
    moe_hidden: int = 512  # manifold decoder expert width
    gate_hidden: int = 128
    vae_hidden: int = 512  # manifold encoder width (training only)
    pae_hidden: int = 0  # phase autoencoder intermediate channels; 0 = number of joints (reference)
    pae_window: int = 61
    phase_est_hidden: int = 256  # causal phase estimator MLP width
    tta_max: int = 85  # sinusoid saturation (durations up to 80 frames + 5)
    min_frames: int = 10  # sampler duration range, frames
    max_frames: int = 80

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> "ModelConfig":
        return ModelConfig(**d)

    def step_flops(self, joints: int, pos_joints: int, style_frames: int = 111) -> int:
        """FLOPs (2 per multiply-add) of one step, sampler + decoder, for a style of
        `style_frames` attention frames (a 120-frame clip gives 111). Elementwise work is ignored."""
        J, Jp, P, z = joints, pos_joints, self.phase, self.latent
        d_state = 6 * Jp + 6 * J
        d_off = 3 * Jp + 6 * J
        macs = 0
        # state and offset encoders (2 layers each)
        macs += d_state * self.enc_hidden + self.enc_hidden * self.enc
        macs += d_off * self.enc_hidden + self.enc_hidden * self.enc
        # E_sty: Linear enc -> style, ATN query, attention (logits + weighted values)
        macs += self.enc * self.style + self.style * self.style + 2 * style_frames * self.style
        # LSTM
        lstm_in = self.style + 2 * self.enc
        macs += 4 * self.hidden * (lstm_in + self.hidden)
        # head
        head_in = self.hidden + 2 * P + 2 * self.enc
        n_out = 2 * P + 2 * P + 9 + z
        macs += head_in * self.head_hidden + self.head_hidden * self.style
        macs += self.style * self.style + 2 * style_frames * self.style
        macs += self.style * self.head_out + self.head_out * n_out
        # manifold decoder: gate + 3 expert layers (all experts, output blend)
        cond = 6 * Jp + 3 + 6 * J + 6
        macs += (2 * P + z) * self.gate_hidden + self.gate_hidden * self.gate_hidden + self.gate_hidden * self.experts
        macs += self.experts * ((cond + z) * self.moe_hidden + (self.moe_hidden + z) * self.moe_hidden
                                + self.moe_hidden * d_off)
        return 2 * macs


PAPER = ModelConfig(name="paper", max_frames=80)
COMPACT = ModelConfig(
    name="compact", enc=128, enc_hidden=256, style=256, style_conv=256, hidden=320, head_hidden=512,
    head_out=256, moe_hidden=224, gate_hidden=64, vae_hidden=256, phase_est_hidden=256,
)
SMALL = replace(COMPACT, name="small", hidden=256, head_hidden=384, moe_hidden=160)
LARGE = replace(COMPACT, name="large", hidden=384, head_hidden=512, moe_hidden=256, style=320, style_conv=320)
TINY = ModelConfig(
    name="tiny", phase=4, latent=8, enc=16, enc_hidden=32, style=24, style_conv=24, hidden=32, head_hidden=32,
    head_out=32, experts=3, moe_hidden=32, gate_hidden=16, vae_hidden=32, pae_hidden=8, phase_est_hidden=32,
)

CONFIGS = {c.name: c for c in (PAPER, COMPACT, SMALL, LARGE, TINY)}

COMPACT_FLOP_LIMIT = 7_000_000


def get_config(name: str) -> ModelConfig:
    if name not in CONFIGS:
        raise SystemExit(f"unknown config {name!r}; choose one of {', '.join(CONFIGS)}")
    return CONFIGS[name]


# --- training stages ------------------------------------------------------------------------------

ADAM_BETAS = (0.5, 0.9)  # every stage: Adam with amsgrad
GRAD_CLIP = 1.0  # gradient norm clipped to this before each step


@dataclass(frozen=True)
class StageConfig:
    """One stage's hyperparameters. `train --steps/--batch` override `steps`/`batch`; the sampler's
    `--lr`, `--schedule campaign`, `--length-ramp`, `--short-frames` and `--long-from` override `lr`,
    `decay_from` (None), `length_ramp`, `short_frames` and `long_from`; the manifold's `--lr` and `--manifold-frames` its `lr` and `window`, and
    `--turn-prob` both stages' `turn_prob`. A point in training is a Fraction of `steps` or a number of steps (`at`)."""

    steps: int  # optimiser steps in all
    batch: int  # windows per step
    lr: float  # peak learning rate
    seed: int  # the stage's data RNG is seeded with `--seed` plus this
    weight_decay: float = 0.0
    decay_from: Fraction | int | None = None  # the rate falls linearly from here to lr / lr_drop at the
    lr_drop: float = 1.0  # last step (decay_from None: a constant rate)
    log_every: int = 50  # steps per log record (training losses averaged, one validation batch)
    losses: dict = field(default_factory=dict)  # loss term -> weight in the total, summed in this order
    window: int = 0  # manifold: frames per training window (frame 0 gives only the velocity)
    foot_from: Fraction | int = 0  # manifold: the foot-contact loss counts after this point
    length_ramp: Fraction | int = 0  # sampler: the transition-length bound grows from 2·min_frames to
    # max_frames over this many steps (as the RSMT paper's sampler training)
    short_frames: int = 0  # sampler: until `long_from` the bound is at most this many frames (0: no
    long_from: Fraction | int = 0  # short phase); the final stretch trains the whole range
    est_prob: float = 0.0  # sampler: chance that a window starts from the estimated phase, not its label
    val_frames: int = 0  # sampler: transition length of the validation batches
    val_seed: int | None = None  # sampler: validation batches from their own RNG (None: the stage's)
    clip_windows: int = 1  # sampler: training windows that read one style clip (the style encoder runs
    # once per clip; validation windows read one each)
    turn_prob: float = 0.0  # manifold, sampler: share of training windows bent into turns
    # (rsmt_train.augment; validation windows stay the data's)
    bf16: bool = False  # the validation loss holds under bf16 autocast (training/RESULTS.md, "Training
    # speed"), so `--precision auto` trains in bf16 where the device computes it natively

    def at(self, point: Fraction | int) -> int:
        """A point in training as a step number."""
        return int(self.steps * point) if isinstance(point, Fraction) else int(point)

    def lr_at(self, step: int) -> float:
        """The learning rate of a step."""
        if self.decay_from is None:
            return self.lr
        start, lr_end = self.at(self.decay_from), self.lr / self.lr_drop
        if step < start:
            return self.lr
        t = min(1.0, (step - start) / max(1, self.steps - start))
        return self.lr + (lr_end - self.lr) * t


STAGE_CONFIGS = {
    # phase autoencoder (DeepPhase): reconstruct displacement windows of ModelConfig.pae_window frames
    "phase": StageConfig(steps=3000, batch=64, lr=1e-3, seed=0, weight_decay=1e-4),
    # causal phase estimator: the labelled phase of the last context frame from 9 displacements
    "phase-estimator": StageConfig(steps=3000, batch=256, lr=1e-3, seed=1),
    # motion manifold (VAE): autoregressive reconstruction of short windows
    "manifold": StageConfig(steps=20000, batch=32, lr=1e-3, seed=2, decay_from=Fraction(1, 15), lr_drop=100.0,
                            losses={"pos": 1.0, "rot": 1.0, "kl": 0.001, "foot": 0.1}, window=26,
                            foot_from=Fraction(1, 20)),
    # motion sampler: whole transitions of min_frames..max_frames frames, one style per batch
    "sampler": StageConfig(steps=20000, batch=32, lr=1e-3, seed=3, decay_from=Fraction(1, 2), lr_drop=10.0,
                           log_every=25, losses={"pos": 1.0, "rot": 1.0, "last_pos": 1.0, "last_rot": 0.5,
                                                 "phase_hat": 0.5, "amp": 0.5, "freq": 0.5, "phase": 0.5,
                                                 "foot": 0.01},
                           length_ramp=Fraction(1, 10), short_frames=40, long_from=Fraction(4, 5), clip_windows=4,
                           est_prob=0.5, val_frames=40, val_seed=99),
}
