"""Evaluation metrics (numpy and scipy only; no torch). Used by the evaluator (`rsmt_train.evaluation`).

Conventions: positions in cm, +Y up, quaternions x, y, z, w; batched arrays are
(B windows, T frames, ...). Each metric has a per-window form (`*_terms`) so that the evaluator
can aggregate any subset of windows (all styles, seen, unseen) exactly as the whole would be.
docs/evaluation.md gives the definitions and where they differ from the reference's
`benchmark.py` (docs/evaluation.md).
"""
from __future__ import annotations

import warnings

import numpy as np

from . import geometry as g
from .constants import UP

FOOT_HEIGHT_CM = 2.5  # H of the foot-skate weight (docs/evaluation.md)


# --- canonical frame of a window (bundle.md §6.3, with a reference frame) ---------

def window_frame(ref_gpos, facing):
    """Yaw (B, 4) and XZ centre (B, 3) of each window's canonical frame from its reference frame
    `ref_gpos` (B, J, 3): the backward vector (right - left) x up maps onto +X, the centre is the
    reference frame's hip XZ. The same transform `export.l2p_stats` uses for the bundle statistics."""
    ref_gpos = np.asarray(ref_gpos, dtype=np.float64)
    l, r = ref_gpos[:, facing[0]], ref_gpos[:, facing[1]]
    yaw = g.yaw_to_align(np.cross(r - l, UP), np.array([1.0, 0.0, 0.0]))
    centre = ref_gpos[:, 0] * np.array([1.0, 0.0, 1.0])
    return yaw, centre


def to_window_frame(x, yaw, centre):
    """Positions x (B, ..., 3) into the window frames given by yaw (B, 4), centre (B, 3)."""
    x = np.asarray(x, dtype=np.float64)
    extra = x.ndim - 2
    c = centre.reshape(centre.shape[:1] + (1,) * extra + (3,))
    q = np.broadcast_to(yaw.reshape(yaw.shape[:1] + (1,) * extra + (4,)), x.shape[:-1] + (4,))
    return g.quat_apply(q, x - c)


# --- L2P ------------------------------------------------------------------------------------------

def l2p_frames(pred, gt, std):
    """Per-frame L2P (B, T): the Euclidean norm over all pos joints and axes of the difference of
    normalised positions. pred, gt (B, T, Jp, 3) canonical cm; std (Jp, 3) the bundle's
    `stats.pos_std` (the mean cancels in the difference: ((a - m)/s) - ((b - m)/s) = (a - b)/s)."""
    d = (np.asarray(pred, np.float64) - np.asarray(gt, np.float64)) / np.asarray(std, np.float64)
    return np.sqrt(np.sum(d.reshape(d.shape[:2] + (-1,)) ** 2, axis=-1))


def l2p(pred, gt, std):
    """Mean over windows and frames of `l2p_frames`."""
    return float(np.mean(l2p_frames(pred, gt, std)))


def l2p_last(pred, gt, std):
    """L2P of the last frame only (pred, gt (B, T, Jp, 3)), averaged over windows."""
    return float(np.mean(l2p_frames(pred[:, -1:], gt[:, -1:], std)))


def hip_distance_cm(pred_hip, target_hip):
    """Euclidean distance (B,) between hip positions (B, 3), cm."""
    return np.linalg.norm(np.asarray(pred_hip, np.float64) - np.asarray(target_hip, np.float64), axis=-1)


# --- NPSS -----------------------------------------------------------------------------------------

def quat_continuity(q, ref=None):
    """Sign-continuous quaternion tracks along axis 1 of (B, T, J, 4).

    Frame 0 is flipped to agree with `ref` (B, J, 4) when given (so a prediction starts on the
    same hemisphere as its ground truth), else to w >= 0; each later frame then takes the sign
    closer to its predecessor (the reference's continuity fix)."""
    q = np.array(q, dtype=np.float64, copy=True)
    if ref is None:
        s0 = np.where(q[:, 0, :, 3:4] < 0, -1.0, 1.0)
    else:
        s0 = np.where(np.sum(q[:, 0] * ref, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    q[:, 0] *= s0
    return g.quat_unroll(q, axis=1)


def npss_terms(gt, pred):
    """Per-window, per-dimension NPSS terms of (B, T, D) sequences.

    **Argument order: ground truth first.** Returns (emd (B, D), weight (B, D)): the L1 distance
    between the cumulative normalised power spectra (real part of the FFT over time, as the
    reference), and the ground truth's total power per dimension, the weight of its average.
    A dimension whose power is zero (a constant 0 channel) gets weight 0."""
    gt = np.asarray(gt, np.float64)
    pred = np.asarray(pred, np.float64)
    if gt.shape != pred.shape:
        raise ValueError(f"npss: shapes differ {gt.shape} vs {pred.shape}")
    gp = np.real(np.fft.fft(gt, axis=1)) ** 2
    pp = np.real(np.fft.fft(pred, axis=1)) ** 2
    gt_tot = gp.sum(axis=1)
    pr_tot = pp.sum(axis=1)
    gn = gp / np.where(gt_tot > 0, gt_tot, 1.0)[:, None]
    pn = pp / np.where(pr_tot > 0, pr_tot, 1.0)[:, None]
    emd = np.sum(np.abs(np.cumsum(pn, axis=1) - np.cumsum(gn, axis=1)), axis=1)
    return emd, gt_tot


def npss_reduce(emd, weight):
    w = np.asarray(weight, np.float64)
    if w.sum() <= 0:
        return 0.0
    return float(np.sum(np.asarray(emd) * w) / w.sum())


def npss(gt, pred):
    """Normalised power spectrum similarity of (B, T, D) sequences, ground truth first; weights
    come from the ground truth's power (the reference passes them the other way round)."""
    return npss_reduce(*npss_terms(gt, pred))


def npss_quats(gt_q, pred_q):
    """NPSS terms of global quaternions (B, T, J, 4): continuity-fixed, pred aligned to gt at
    frame 0, flattened to (B, T, 4J)."""
    gq = quat_continuity(gt_q)
    pq = quat_continuity(pred_q, ref=gq[:, 0])
    B, T = gq.shape[:2]
    return npss_terms(gq.reshape(B, T, -1), pq.reshape(B, T, -1))


# --- foot skate -----------------------------------------------------------------------------------

def foot_skate_terms(foot_pos, height=FOOT_HEIGHT_CM, ground=0.0):
    """Per-window foot-skate sums of foot-joint positions (B, T, K, 3), cm, +Y up.

    For t = 0 .. T-2: v = |x_{t+1} - x_t| (cm/frame), w = clamp(2 - 2^(|h_{t+1}| / H), 0, 1) with
    h = y - ground: the joint's height above its contact height `ground` (scalar or (K,); 0 is
    the reference's absolute height, right for 100STYLE's toes, not for a rig whose toe joint
    sits 4 cm above the floor when planted). Returns (sum of v·w (B,), number of (t, joint) with
    w > 0 (B,))."""
    x = np.asarray(foot_pos, np.float64)
    v = np.linalg.norm(x[:, 1:] - x[:, :-1], axis=-1)
    h = x[:, 1:, :, 1] - np.asarray(ground, np.float64)
    w = np.clip(2.0 - np.power(2.0, np.abs(h) / height), 0.0, 1.0)
    return np.sum(v * w, axis=(1, 2)), np.sum(w > 0, axis=(1, 2)).astype(np.float64)


def foot_skate_reduce(num, cnt):
    c = float(np.sum(cnt))
    return float(np.sum(num) / c) if c > 0 else float("nan")


def foot_skate(foot_pos, height=FOOT_HEIGHT_CM, ground=0.0):
    """Σ v·w / #(w > 0) over all windows, frames and foot joints (cm/frame)."""
    return foot_skate_reduce(*foot_skate_terms(foot_pos, height, ground))


def contact_heights(foot_heights, percentile=5.0):
    """Per foot joint, the height it has when planted: a low percentile (default the 5th) of its
    heights over ground-truth frames (N, K). Planted frames are the most common, so this is
    the floor of the joint's distribution, robust to a few frames of penetration."""
    return np.percentile(np.asarray(foot_heights, np.float64), percentile, axis=0)


# --- diversity ------------------------------------------------------------------------------------

def diversity_terms(samples):
    """Per-window diversity of S samples (S, B, T, J, 3) cm: the mean over the S(S-1)/2 pairs
    i < j of the mean squared position difference (the reference divides by S²/2)."""
    x = np.asarray(samples, np.float64)
    S = x.shape[0]
    if S < 2:
        raise ValueError("diversity needs at least two samples")
    flat = x.reshape(S, x.shape[1], -1)
    tot = np.zeros(x.shape[1])
    for i in range(S):
        for j in range(i + 1, S):
            tot += np.mean((flat[i] - flat[j]) ** 2, axis=-1)
    return tot / (S * (S - 1) / 2)


def grouped_mean(values, groups):
    """Mean per group, averaged over groups weighted by their counts (equals the plain mean;
    written out as the reference defines the style-weighted average)."""
    values = np.asarray(values, np.float64)
    groups = np.asarray(groups)
    if len(values) == 0:
        return float("nan")
    tot, n = 0.0, 0
    for s in np.unique(groups):
        m = groups == s
        tot += float(values[m].mean()) * int(m.sum())
        n += int(m.sum())
    return tot / n


def diversity(samples, groups=None):
    d = diversity_terms(samples)
    return grouped_mean(d, np.zeros(len(d)) if groups is None else groups)


# --- FMD and style accuracy -----------------------------------------------------------------------

def frechet_distance(a, b, eps=1e-6):
    """Fréchet distance between Gaussians fitted to embeddings a (N, D) and b (M, D)
    (N, M >= 2): |mu_a - mu_b|² + tr(S_a + S_b - 2 (S_a S_b)^½), scipy.linalg.sqrtm."""
    from scipy import linalg  # scipy is slow to import and only FMD needs it

    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    if len(a) < 2 or len(b) < 2:
        raise ValueError("frechet_distance needs at least two samples on each side")
    mu1, mu2 = a.mean(0), b.mean(0)
    s1 = np.atleast_2d(np.cov(a, rowvar=False))
    s2 = np.atleast_2d(np.cov(b, rowvar=False))
    with warnings.catch_warnings():  # fewer samples than dimensions: singular, as expected
        warnings.simplefilter("ignore")
        covmean = linalg.sqrtm(s1 @ s2)
        if not np.all(np.isfinite(covmean)):
            off = np.eye(s1.shape[0]) * eps
            covmean = linalg.sqrtm((s1 + off) @ (s2 + off))
    covmean = np.real(covmean)
    diff = mu1 - mu2
    return float(max(0.0, diff @ diff + np.trace(s1) + np.trace(s2) - 2.0 * np.trace(covmean)))


def fmd(gen_emb, gt_emb, styles, min_count=2):
    """Per style, the Fréchet distance between generated and ground-truth embeddings of that
    style's windows; averaged weighted by the window count. Styles with fewer than `min_count`
    windows are left out (a covariance needs two). Returns (value or nan, {style: distance})."""
    styles = np.asarray(styles)
    per, tot, n = {}, 0.0, 0
    for s in np.unique(styles):
        m = styles == s
        k = int(m.sum())
        if k < min_count:
            continue
        per[str(s)] = frechet_distance(gen_emb[m], gt_emb[m])
        tot += per[str(s)] * k
        n += k
    return (tot / n if n else float("nan")), per


def style_accuracy(pred_labels, labels):
    """Fraction of clips whose predicted class equals their style (in [0, 1])."""
    pred_labels = np.asarray(pred_labels)
    labels = np.asarray(labels)
    return float(np.mean(pred_labels == labels)) if len(labels) else float("nan")
