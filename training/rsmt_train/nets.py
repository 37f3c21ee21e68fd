"""The RSMT networks in plain PyTorch, in the layouts of docs/bundle.md.

Every per-frame tensor is flat and joint-major: positions (N, 3·Jp), 6D rotations (N, 6·J),
phases (N, 2·P) as (cos, sin) pairs with amplitudes ×10. Units are cm (model units).
The same `Sampler.step` runs in training and is what `export.py` writes as the `step` graph.
"""
from __future__ import annotations

import math
import torch
import torch.nn as nn
import torch.nn.functional as F

from .config import ModelConfig
from .constants import EPS32
from .layout import Layout


def layer_norm(x):
    """Feature-wise normalisation without affine, eps 1e-5 (the paper's 'LN')."""
    return F.layer_norm(x, (x.shape[-1],), eps=1e-5)


class PLU(nn.Module):
    """PLU(x) = max(w(x+c) - c, min(w(x-c) + c, x)), learnable scalars."""

    def __init__(self, w: float = 0.1, c: float = 1.0):
        super().__init__()
        self.w = nn.Parameter(torch.tensor(w))
        self.c = nn.Parameter(torch.tensor(c))

    def forward(self, x):
        return torch.maximum(self.w * (x + self.c) - self.c, torch.minimum(self.w * (x - self.c) + self.c, x))


class Encoder(nn.Module):
    """Linear -> PLU -> Linear -> PLU (state, target and offset encoders)."""

    def __init__(self, d_in, d_hidden, d_out):
        super().__init__()
        self.l0 = nn.Linear(d_in, d_hidden)
        self.a0 = PLU()
        self.l1 = nn.Linear(d_hidden, d_out)
        self.a1 = PLU()

    def forward(self, x):
        return self.a1(self.l1(self.a0(self.l0(x))))


# --- style --------------------------------------------------------------------------------------

class StyleEncoder(nn.Module):
    """Conv1d stack k1, k3, k3, k5 (unpadded) over the normalised clip: (N, C, T) -> (N, T-8, style)."""

    def __init__(self, channels: int, cfg: ModelConfig):
        super().__init__()
        w = cfg.style_conv
        self.convs = nn.ModuleList([
            nn.Conv1d(channels, w, 1), nn.Conv1d(w, w, 3), nn.Conv1d(w, w, 3), nn.Conv1d(w, cfg.style, 5),
        ])
        # normalisation statistics of the style input (docs/bundle.md §6.4), set from the training data
        self.register_buffer("mean", torch.zeros(channels))
        self.register_buffer("std", torch.ones(channels))

    def forward(self, clip):
        x = (clip - self.mean[None, :, None]) / self.std[None, :, None]
        for conv in self.convs:
            x = F.relu(conv(x))
        return x.transpose(1, 2)  # (N, T', style)


class FiLM(nn.Module):
    """AdaIN + ELU + single-head cross-attention over the style frames.

    `precompute` runs once per style and returns (gamma, beta, keys, values) with the output
    projection folded into the values; `forward` runs per frame from those caches.
    """

    def __init__(self, d: int):
        super().__init__()
        self.d = d
        self.ada0 = nn.Linear(d, d)
        self.ada1 = nn.Linear(d, 2 * d)
        self.drop = nn.Dropout(0.1)
        self.w_g = nn.Linear(d, d)  # keys
        self.w_h = nn.Linear(d, d)  # values
        self.w_f = nn.Linear(d, d)  # query
        self.w_k = nn.Linear(d, d)  # output projection

    def precompute(self, k):
        # k: (N, T', d)
        gb = self.ada1(self.drop(F.elu(self.ada0(k.mean(dim=1)))))
        gamma, beta = gb[:, : self.d], gb[:, self.d:]
        mu = k.mean(dim=(1, 2), keepdim=True)
        var = ((k - mu) ** 2).mean(dim=(1, 2), keepdim=True)
        keys = self.w_g((k - mu) / torch.sqrt(var + 1e-5))
        values = self.w_h(k) @ self.w_k.weight.t()  # (N, T', d): H · W_kᵀ
        return gamma, beta, keys, values

    def forward(self, x, gamma, beta, keys, values, read=None):
        """`read(q, keys, values)` replaces `attend` (training roll-outs: attention.AttentionTape)."""
        x = F.elu((1.0 + gamma) * layer_norm(x) + beta)
        q = self.w_f(layer_norm(x))  # (N, d)
        o = (read or attend)(q, keys, values) + self.w_k.bias  # (N, d)
        return o + x


def attend(q, keys, values):
    """Single-head attention read: softmax(keys · q / sqrt(d)) · values, (N, d) from q (N, d) and
    the caches (N, T', d)."""
    logits = torch.matmul(keys, q.unsqueeze(-1)).squeeze(-1) / math.sqrt(q.shape[-1])  # (N, T')
    a = torch.softmax(logits, dim=-1)
    return torch.matmul(a.unsqueeze(1), values).squeeze(1)


# --- manifold ------------------------------------------------------------------------------------

class MoELinear(nn.Module):
    """All experts in one GEMM, then the gate-weighted sum of their outputs.

    Equal to blending the expert weights per sample, and far cheaper batched.
    """

    def __init__(self, experts: int, d_in: int, d_out: int):
        super().__init__()
        self.experts, self.d_out = experts, d_out
        self.lin = nn.Linear(d_in, experts * d_out)

    def forward(self, x, w):
        y = self.lin(x).view(x.shape[0], self.experts, self.d_out)  # (N, E, out)
        return (y * w.unsqueeze(-1)).sum(dim=1)


class ManifoldDecoder(nn.Module):
    """Phase-gated mixture-of-experts decoder: (phase, z, condition) -> pose change (N, 3Jp + 6J)."""

    def __init__(self, layout: Layout, cfg: ModelConfig):
        super().__init__()
        P, z, E, H = cfg.phase, cfg.latent, cfg.experts, cfg.moe_hidden
        self.gate = nn.Sequential(
            nn.Linear(2 * P + z, cfg.gate_hidden), nn.ELU(), nn.Linear(cfg.gate_hidden, cfg.gate_hidden), nn.ELU(),
            nn.Linear(cfg.gate_hidden, E),
        )
        self.l1 = MoELinear(E, layout.condition + z, H)
        self.l2 = MoELinear(E, H + z, H)
        self.l3 = MoELinear(E, H, layout.offset)

    def forward(self, phase, z, cond):
        w = torch.softmax(self.gate(torch.cat([phase, z], dim=-1)), dim=-1)
        y = F.elu(self.l1(torch.cat([cond, z], dim=-1), w))
        y = F.elu(self.l2(torch.cat([y, z], dim=-1), w))
        return self.l3(y, w)


class ManifoldEncoder(nn.Module):
    """Two-frame VAE encoder (training only): (rel_t, rel_t1, v_t, v_t1, r_t, r_t1) -> (mu, logvar)."""

    def __init__(self, layout: Layout, cfg: ModelConfig):
        super().__init__()
        d_in = 2 * layout.state
        H = cfg.vae_hidden
        self.net = nn.Sequential(
            nn.Linear(d_in, H), nn.ELU(), nn.Linear(H, H), nn.ELU(), nn.Linear(H, H), nn.ELU(),
            nn.Linear(H, 2 * cfg.latent),
        )
        self.latent = cfg.latent

    def forward(self, x):
        y = self.net(x)
        return y[:, : self.latent], y[:, self.latent:]


class Manifold(nn.Module):
    def __init__(self, layout: Layout, cfg: ModelConfig):
        super().__init__()
        self.encoder = ManifoldEncoder(layout, cfg)
        self.decoder = ManifoldDecoder(layout, cfg)


# --- sampler ---------------------------------------------------------------------------------------

def phase_update(phase, p_hat, amp, freq, fps: float):
    """Advance the phase by 2πF/fps, scale by A, and blend with the predicted phase (docs/bundle.md §4.3).

    phase, p_hat: (N, 2P) pairs; amp, freq: (N, P). Returns the blended phase (N, 2P).
    """
    N, P = amp.shape
    ph = phase.view(N, P, 2)
    ph_hat = p_hat.view(N, P, 2)
    u = ph / torch.clamp(torch.linalg.vector_norm(ph, dim=-1, keepdim=True), min=EPS32)
    th = (2.0 * math.pi / fps) * freq  # (N, P)
    cos, sin = torch.cos(th), torch.sin(th)
    rx = u[..., 0] * cos - u[..., 1] * sin
    ry = u[..., 0] * sin + u[..., 1] * cos
    pr = amp.unsqueeze(-1) * torch.stack([rx, ry], dim=-1)
    a0 = torch.clamp(torch.linalg.vector_norm(pr, dim=-1, keepdim=True), min=EPS32)
    a1 = torch.clamp(torch.linalg.vector_norm(ph_hat, dim=-1, keepdim=True), min=EPS32)
    m = 0.5 * (pr / a0 + ph_hat / a1)
    m = m / torch.clamp(torch.linalg.vector_norm(m, dim=-1, keepdim=True), min=EPS32)
    return (m * 0.5 * (a0 + a1)).reshape(N, 2 * P)


class Sampler(nn.Module):
    """Style encoder, FiLM blocks, encoders, LSTM and head, with the frozen manifold decoder."""

    def __init__(self, layout: Layout, cfg: ModelConfig, fps: float = 30.0):
        super().__init__()
        self.layout, self.cfg, self.fps = layout, cfg, fps
        P = cfg.phase
        self.style_encoder = StyleEncoder(layout.style_channels, cfg)
        self.film1 = FiLM(cfg.style)
        self.film2 = FiLM(cfg.style)
        self.state_encoder = Encoder(layout.state, cfg.enc_hidden, cfg.enc)
        self.target_encoder = Encoder(layout.state, cfg.enc_hidden, cfg.enc)
        self.offset_encoder = Encoder(layout.offset, cfg.enc_hidden, cfg.enc)
        self.style_in = nn.Linear(cfg.enc, cfg.style)
        self.lstm = nn.LSTMCell(cfg.style + 2 * cfg.enc, cfg.hidden)
        self.head0 = nn.Linear(cfg.hidden + 2 * P + 2 * cfg.enc, cfg.head_hidden)
        self.head1 = nn.Linear(cfg.head_hidden, cfg.style)
        self.head2 = nn.Linear(cfg.style, cfg.head_out)
        self.head3 = nn.Linear(cfg.head_out, 2 * P + 2 * P + 9 + cfg.latent)
        self.decoder = ManifoldDecoder(layout, cfg)

    # once per style clip
    def encode_style(self, clip):
        """clip (N, 12(J-1), T-1) un-normalised -> the eight caches, in CACHE_NAMES order."""
        k = self.style_encoder(clip)
        return (*self.film1.precompute(k), *self.film2.precompute(k))

    # once per target
    def encode_target(self, target):
        return self.target_encoder(target)

    def step(self, pos, vel, rot, phase, h, c, target_pos, target_rot, target_latent, tta_enc, tta_style, noise,
             *caches, reads=(None, None)):
        """One frame (docs/bundle.md §4.3). Returns pos, vel, rot, phase, h, c of the next frame and the
        head's raw predictions (p_hat, amp, freq) for the phase losses. `reads`: the two FiLM
        blocks' attention reads (FiLM.forward)."""
        P, Jp = self.cfg.phase, self.layout.pos_joints
        N = pos.shape[0]
        f1, f2 = caches[:4], caches[4:]
        hip = pos[:, 0:3]
        rel = pos - hip.repeat(1, Jp)
        xs = self.state_encoder(torch.cat([rel, vel, rot], dim=-1))
        xo = self.offset_encoder(torch.cat([target_pos - pos, target_rot - rot], dim=-1))
        u = F.elu(self.film1(self.style_in(xs), *f1, read=reads[0]))
        h_state = u + tta_style
        h_target = torch.cat([xo + tta_enc, target_latent + tta_enc], dim=-1) + noise
        h, c = self.lstm(torch.cat([h_state, h_target], dim=-1), (h, c))
        y = F.elu(self.head0(torch.cat([h, phase, h_target], dim=-1)))
        y = F.elu(self.film2(self.head1(y), *f2, read=reads[1]))
        y = F.elu(self.head2(y))
        o = self.head3(y)
        p_hat, amp, freq = o[:, : 2 * P], o[:, 2 * P: 3 * P], o[:, 3 * P: 4 * P]
        vh, drh, z = o[:, 4 * P: 4 * P + 3], o[:, 4 * P + 3: 4 * P + 9], o[:, 4 * P + 9:]
        phase_next = phase_update(phase, p_hat, amp, freq, self.fps)
        rh = rot[:, 0:6] + drh
        cond = torch.cat([rel, vel, vh, rot, rh], dim=-1)
        d = self.decoder(phase_next, z, cond)
        dp = torch.cat([vh, d[:, 3: 3 * Jp]], dim=-1)
        pos_next = pos + dp
        rot_next = torch.cat([rh, rot[:, 6:] + d[:, 3 * Jp + 6:]], dim=-1)
        del N
        return pos_next, dp, rot_next, phase_next, h, c, (p_hat, amp, freq)


# --- phase ------------------------------------------------------------------------------------------

class DFT(nn.Module):
    """Real DFT over a fixed window as two matmuls (exports without the DFT op)."""

    def __init__(self, n: int):
        super().__init__()
        k = torch.arange(n // 2 + 1, dtype=torch.float64)[:, None]
        t = torch.arange(n, dtype=torch.float64)[None, :]
        ang = 2.0 * math.pi * k * t / n
        self.register_buffer("cos", torch.cos(ang).float().t().contiguous())  # (n, n//2+1)
        self.register_buffer("sin", (-torch.sin(ang)).float().t().contiguous())

    def forward(self, x):
        return x @ self.cos, x @ self.sin


class PhaseAutoencoder(nn.Module):
    """DeepPhase periodic autoencoder, with the FFT as fixed matmuls."""

    def __init__(self, layout: Layout, cfg: ModelConfig, fps: float = 30.0):
        super().__init__()
        C, P, W = layout.pae_channels, cfg.phase, cfg.pae_window
        Hc = cfg.pae_hidden or layout.joints
        pad = W // 2
        self.P, self.W, self.fps = P, W, fps
        self.enc = nn.Sequential(
            nn.Conv1d(C, Hc, W, padding=pad), nn.BatchNorm1d(Hc), nn.Tanh(),
            nn.Conv1d(Hc, P, W, padding=pad), nn.BatchNorm1d(P), nn.Tanh(),
        )
        self.dft = DFT(W)
        self.shift_x = nn.Parameter(torch.randn(P, W) / math.sqrt(W))
        self.shift_y = nn.Parameter(torch.randn(P, W) / math.sqrt(W))
        self.shift_bias = nn.Parameter(torch.zeros(P, 2))
        self.shift_bn = nn.BatchNorm1d(2 * P)
        self.dec = nn.Sequential(
            nn.Conv1d(P, Hc, W, padding=pad), nn.BatchNorm1d(Hc), nn.Tanh(),
            nn.Conv1d(Hc, C, W, padding=pad),
        )
        # window time axis in seconds, centred: the window spans (W-1)/fps seconds
        half = (W - 1) / 2 / fps
        self.register_buffer("tau", torch.linspace(-half, half, W))
        freqs = torch.arange(1, W // 2 + 1, dtype=torch.float32) * fps / W  # Hz of bins 1..W//2
        self.register_buffer("freqs", freqs)

    def encode(self, x):
        """x (N, 3J, W) mean-removed -> phase shift pair (N, P, 2) unnormalised, A, F (Hz), B."""
        lat = self.enc(x)  # (N, P, W)
        re, im = self.dft(lat)  # (N, P, W//2+1)
        power = re[..., 1:] ** 2 + im[..., 1:] ** 2
        total = power.sum(-1) + 1e-12
        freq = (power * self.freqs).sum(-1) / total
        amp = 2.0 * torch.sqrt(total) / self.W
        offset = re[..., 0] / self.W
        sx = (lat * self.shift_x).sum(-1)
        sy = (lat * self.shift_y).sum(-1)
        s = torch.stack([sx, sy], dim=-1) + self.shift_bias  # (N, P, 2)
        s = self.shift_bn(s.reshape(-1, 2 * self.P)).view(-1, self.P, 2)
        return s, amp, freq, offset, lat

    def forward(self, x):
        s, amp, freq, offset, lat = self.encode(x)
        shift = torch.atan2(s[..., 1], s[..., 0]) / (2.0 * math.pi)
        curve = amp[..., None] * torch.sin(2.0 * math.pi * (freq[..., None] * self.tau + shift[..., None])) \
            + offset[..., None]
        return self.dec(curve), lat, curve

    def phase_vector(self, x):
        """(N, 2P): (10·A cos 2πS, 10·A sin 2πS), the sampler's phase layout."""
        s, amp, freq, _, _ = self.encode(x)
        unit = s / torch.clamp(torch.linalg.vector_norm(s, dim=-1, keepdim=True), min=EPS32)
        return (10.0 * amp.unsqueeze(-1) * unit).reshape(x.shape[0], -1), amp, freq


class PhaseEstimator(nn.Module):
    """Causal initial phase: 9 displacements of the last 10 context frames -> phase at the last one."""

    def __init__(self, layout: Layout, cfg: ModelConfig):
        super().__init__()
        H = cfg.phase_est_hidden
        self.net = nn.Sequential(
            nn.Linear(9 * layout.pae_channels, H), nn.ELU(), nn.Linear(H, H), nn.ELU(), nn.Linear(H, 2 * cfg.phase),
        )

    def forward(self, context):
        return self.net(context.reshape(context.shape[0], -1))


class Model(nn.Module):
    """Everything a bundle exports, under one state dict."""

    def __init__(self, layout: Layout, cfg: ModelConfig, fps: float = 30.0):
        super().__init__()
        self.layout, self.cfg = layout, cfg
        self.pae = PhaseAutoencoder(layout, cfg, fps)
        self.phase_estimator = PhaseEstimator(layout, cfg)
        self.manifold = Manifold(layout, cfg)
        self.sampler = Sampler(layout, cfg, fps)
        # the sampler's decoder is the manifold's, frozen while the sampler trains
        self.sampler.decoder = self.manifold.decoder


def init_random(model: Model, seed: int) -> Model:
    """Deterministic random weights whose roll-outs neither vanish nor explode (bundle fixtures)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in model.named_parameters():
            if name.endswith(".w") or name.endswith(".c"):
                continue  # PLU scalars keep their init
            if p.dim() >= 2:
                fan_in = p[0].numel()
                p.copy_(torch.randn(p.shape, generator=g) / math.sqrt(fan_in))
            else:
                p.copy_(0.1 * torch.randn(p.shape, generator=g))
        # small pose changes: ~1 cm and ~0.02 per 6D component per frame
        s = model.sampler
        s.head3.weight.mul_(0.3)
        for lin in (model.manifold.decoder.l3.lin,):
            lin.weight.mul_(0.05)
            lin.bias.mul_(0.05)
        # a forward hip speed in the canonical frame (the character faces -X): about 1 cm per frame
        P = model.cfg.phase
        s.head3.bias[4 * P: 4 * P + 3] = torch.tensor([-1.0, 0.0, 0.0])
        s.head3.bias[4 * P + 3: 4 * P + 9] *= 0.02
        s.head3.weight[4 * P + 3: 4 * P + 9] *= 0.02
        # amplitudes and frequencies of a plausible gait
        s.head3.bias[2 * P: 3 * P] = 5.0
        s.head3.bias[3 * P: 4 * P] = 1.0
    model.eval()
    return model
