"""The training roll-outs and their losses (torch): the manifold's autoregressive reconstruction
and the sampler's whole transition (the reference loop of rollout.py, batched, differentiable).

Loss weights are the stages' (config.STAGE_CONFIGS); positions are compared in cm / POS_SCALE.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from . import features as ft
from .attention import AttentionTape
from .config import STAGE_CONFIGS, ModelConfig
from .constants import NOISE_STD, NOISE_T_PERIOD, NOISE_T_ZERO

POS_SCALE = 21.0  # position losses divide by a mean bone length of 21 cm, as the official implementation's
MANIFOLD, SAMPLER = STAGE_CONFIGS["manifold"], STAGE_CONFIGS["sampler"]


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
    """The foot-contact loss L_foot (the paper's Eq. 4 family) on foot-joint velocities (..., K, 3), raw cm/frame."""
    speed = torch.linalg.vector_norm(v_gt, dim=-1)
    x = torch.clamp(2.0 * (speed - 0.5), 0.0, 1.0)
    delta = torch.where(speed < 0.5, torch.ones_like(speed), 2 * x ** 3 - 3 * x ** 2 + 1)
    delta = torch.where(speed > 1.0, torch.zeros_like(speed), delta)
    n = (delta >= 0.01).sum().clamp(min=1)
    return (delta * ((v_pred ** 2).sum(-1) + 1e-6)).sum() / n


def weighted_total(terms: dict, weights: dict):
    """The sum of weight · term over the weights' terms that `terms` has, in the weights' order."""
    total = None
    for k, w in weights.items():
        if k in terms:
            total = w * terms[k] if total is None else total + w * terms[k]
    return total


class LossGeometry:
    def __init__(self, skel, device=None):
        self.skel = skel
        self.offsets = torch.from_numpy(skel.offsets.astype(np.float32)).to(device)
        self.pos_index = list(skel.pos_joints)
        self.foot_in_pos = [skel.pos_joints.index(j) for j in skel.foot_joints if j in skel.pos_joints]

    def positions(self, p, r6):
        """Forward kinematics in f32, also under bf16 autocast (cm positions need f32's digits)."""
        with torch.autocast(p.device.type, enabled=False):
            return full_positions(p.float(), r6.float(), self.skel, self.offsets, self.pos_index)


def manifold_rollout(model, geo, p, r6, ph, use_foot=True, weights=MANIFOLD.losses):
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
        mu, logvar = mu.float(), logvar.float()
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
    out = {"pos": F.mse_loss(Xp / POS_SCALE, Xg / POS_SCALE), "rot": F.mse_loss(pr, gr),
           "kl": torch.stack(kls).mean()}
    if use_foot:
        fi = geo.foot_in_pos
        vp = pp.view(B, T - 2, Jp, 3)[:, 1:, fi] - pp.view(B, T - 2, Jp, 3)[:, :-1, fi]
        vg = gp.view(B, T - 2, Jp, 3)[:, 1:, fi] - gp.view(B, T - 2, Jp, 3)[:, :-1, fi]
        out["foot"] = foot_contact_loss(vp, vg)
    out["loss"] = weighted_total(out, weights)
    return out


def tta_tables(cfg: ModelConfig, max_tau: int):
    """Time-to-arrival embeddings (encoder and style widths) and noise scales for tau = 0 .. max_tau."""
    taus = range(max_tau + 1)
    enc = np.stack([ft.tta_embedding(t, cfg.enc, cfg.tta_max) for t in taus]).astype(np.float32)
    sty = np.stack([ft.tta_embedding(t, cfg.style, cfg.tta_max) for t in taus]).astype(np.float32)
    lam = np.array([ft.noise_lambda(t, NOISE_T_ZERO, NOISE_T_PERIOD) for t in taus], np.float32)
    return torch.from_numpy(enc), torch.from_numpy(sty), torch.from_numpy(lam)


def sampler_rollout(model, geo, tables, batch, est_prob=SAMPLER.est_prob, noise=True, caches=None,
                    weights=SAMPLER.losses):
    """The reference loop of rollout.py in torch, over a batch (`batches.SamplerBatches.sample`),
    with the training losses. `caches` (the eight style tensors at batch 1) replaces encoding the
    batch's style clips."""
    p, r6, lab, ctx, clip, L, _ = batch
    S = model.sampler
    cfg, Jp = model.cfg, model.layout.pos_joints
    B, dev = p.shape[0], p.device
    enc_t, sty_t, lam_t = tables
    if caches is None:
        caches = S.encode_style(clip)
        if clip.shape[0] != B:  # fewer clips than windows: window b reads clip b % clips
            idx = torch.arange(B, device=dev) % clip.shape[0]
            caches = [c[idx] for c in caches]
    else:
        caches = [c.expand(B, *c.shape[1:]) for c in caches]
    reads = (None, None)
    if torch.is_grad_enabled():  # the caches' gradients once per roll-out (attention.AttentionTape)
        tapes = (AttentionTape(), AttentionTape())
        caches = (*caches[:2], *tapes[0].caches(*caches[2:4]), *caches[4:6], *tapes[1].caches(*caches[6:8]))
        reads = (tapes[0].read, tapes[1].read)
    tp, tr = p[:, 9 + L], r6[:, 9 + L]
    s_t = torch.cat([tp - tp[:, 0:3].repeat(1, Jp), tp - p[:, 8 + L], tr], dim=-1)
    latent = S.encode_target(s_t)
    ph0 = lab["phase"][:, 9]
    if est_prob > 0:
        with torch.no_grad():
            est = model.phase_estimator(ctx)
        use = (torch.rand(B, 1, device=dev) < est_prob).float()
        ph0 = use * est.float() + (1 - use) * ph0
    eps = torch.zeros(B, 2 * cfg.enc, device=dev)
    if noise:
        eps = NOISE_STD * torch.randn(B, 2 * cfg.enc, device=dev)
    h = torch.zeros(B, cfg.hidden, device=dev)
    c = torch.zeros(B, cfg.hidden, device=dev)

    def run(pos, vel, rot, phase, h, c, tau):
        ti = min(tau, enc_t.shape[0] - 1)
        return S.step(pos, vel, rot, phase, h, c, tp, tr, latent, enc_t[ti].expand(B, -1), sty_t[ti].expand(B, -1),
                      lam_t[ti] * eps, *caches, reads=reads)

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
    out["loss"] = weighted_total(out, weights)
    return out
