"""Model configurations (DESIGN §3) and their per-step cost. No torch needed.

`paper` is the official RSMT size, `compact` the default that ships (<= 7 MFLOP per step),
`tiny` the size of the committed test fixture. `small` and `large` bracket `compact` for the
size study in training/RESULTS.md.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace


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
