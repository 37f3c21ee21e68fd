"""Scores: per-window metric terms of each method, their aggregates over any subset of windows,
the per-built-in-style arrival, and the quality targets of the shipped model."""
from __future__ import annotations

import math
import sys
import warnings
from pathlib import Path

import numpy as np

from .. import features as ft
from .. import metrics as mt
from ..skeleton import Skeleton
from ..style_classifier import DEFAULT_ONNX, StyleClassifier
from .data import CondData


# --- per-window metrics ---------------------------------------------------------------------------------

class Measure:
    """Per-window metric terms of one method on one condition."""

    def __init__(self, cd: CondData, skel: Skeleton, stats_std, classifier=None, ground=0.0):
        self.cd, self.skel, self.std, self.classifier = cd, skel, np.asarray(stats_std, np.float64), classifier
        self.ground = ground  # contact height per foot joint (metrics.contact_heights)
        self.pj = list(skel.pos_joints)
        self.foot = list(skel.foot_joints)

    def canon(self, x):
        return mt.to_window_frame(x, self.cd.yaw, self.cd.centre)

    def __call__(self, gpos, grot, with_style=False) -> dict:
        cd = self.cd
        out = {}
        P = self.canon(gpos[:, :, self.pj])
        if cd.gt_gpos is not None:
            G = self.canon(cd.gt_gpos[:, :, self.pj])
            out["l2p_frames"] = mt.l2p_frames(P, G, self.std)
            out["npss_emd"], out["npss_w"] = mt.npss_quats(cd.gt_grot, grot)
        T = self.canon(cd.target_gpos[:, None, self.pj])
        out["last"] = mt.l2p_frames(P[:, -1:], T, self.std)[:, 0]
        out["hip_last"] = mt.hip_distance_cm(gpos[:, -1, 0], cd.target_hip)
        seq = np.concatenate([cd.ctx_gpos[:, -1:, self.foot], gpos[:, :, self.foot]], axis=1)
        out["skate_num"], out["skate_cnt"] = mt.foot_skate_terms(seq, ground=self.ground)
        if with_style and self.classifier is not None:
            n = self.classifier.clip_frames
            if gpos.shape[1] >= n:
                emb, probs = self.classifier.classify(gpos[:, :n], grot[:, :n], self.skel)
                out["embedding"] = emb
                out["pred_class"] = np.asarray(self.classifier.classes, dtype=object)[np.argmax(probs, axis=-1)]
        return out


def summarise(terms: dict, mask, metrics, gt_terms=None, styles=None, classes=()) -> dict:
    """Aggregate per-window terms over the windows in `mask` into {metric: value}."""
    r = {}
    if not np.any(mask):
        return r
    if "l2p" in metrics and "l2p_frames" in terms:
        r["l2p"] = float(np.mean(terms["l2p_frames"][mask]))
    if "l2p_last" in metrics:
        r["l2p_last"] = float(np.mean(terms["last"][mask]))
    if "hip_last_cm" in metrics:
        r["hip_last_cm"] = float(np.mean(terms["hip_last"][mask]))
    if "npss" in metrics and "npss_emd" in terms:
        r["npss"] = mt.npss_reduce(terms["npss_emd"][mask], terms["npss_w"][mask])
    if "foot_skate" in metrics:
        r["foot_skate"] = mt.foot_skate_reduce(terms["skate_num"][mask], terms["skate_cnt"][mask])
    if "diversity" in metrics and "diversity" in terms:
        dm = mask & np.isfinite(terms["diversity"])  # the windows that have diversity samples
        if np.any(dm):
            r["diversity"] = mt.grouped_mean(terms["diversity"][dm], styles[dm])
    if "style_acc" in metrics and "pred_class" in terms:
        known = mask & np.isin(styles, list(classes))
        if np.any(known):
            r["style_acc"] = mt.style_accuracy(terms["pred_class"][known], styles[known])
    if "fmd" in metrics and "embedding" in terms and gt_terms is not None and "embedding" in gt_terms:
        v, _ = mt.fmd(terms["embedding"][mask], gt_terms["embedding"][mask], styles[mask])
        if np.isfinite(v):
            r["fmd"] = v
    return r


def diversity_subset(n: int, max_windows, seed: int = 0) -> np.ndarray:
    """The windows that get diversity samples: all, or a fixed random subset of `max_windows`."""
    if not max_windows or n <= max_windows:
        return np.arange(n)
    return np.sort(np.random.default_rng([seed, 7]).choice(n, size=max_windows, replace=False))


def builtin_arrival(cd: CondData, gen: dict, skel: Skeleton, scale: float) -> dict:
    """{window: hip_last_cm} of the windows run with their style's built-in cache."""
    idx = sorted(gen)
    gpos, _ = ft.pose_to_global(np.stack([gen[i] for i in idx]).astype(np.float64), skel, scale)
    d = mt.hip_distance_cm(gpos[:, -1, 0], cd.target_hip[idx])
    return dict(zip(idx, np.asarray(d, np.float64).tolist()))


def by_builtin_style(cd, terms: dict, builtin_hip: dict | None) -> dict:
    """Per style at gap40: median hip_last_cm with the window's clip (`rsmt`) and with the bundle's
    built-in style of that name (`rsmt_builtin`), and the window count."""
    if cd is None or not builtin_hip:
        return {}
    out = {}
    styles = np.asarray(cd.windows.style)
    for st in sorted(set(styles[list(builtin_hip)])):
        idx = [i for i in builtin_hip if styles[i] == st]
        out[st] = {"windows": len(idx),
                   "rsmt_builtin": {"hip_last_cm_median": float(np.median([builtin_hip[i] for i in idx]))}}
        if "rsmt" in terms:
            out[st]["rsmt"] = {"hip_last_cm_median": float(np.median(np.asarray(terms["rsmt"]["hip_last"])[idx]))}
    return out


# --- the style classifier ---------------------------------------------------------------------------

def load_classifier(which, skel: Skeleton):
    """The shipped classifier (or a path); None when absent, switched off, or for another skeleton."""
    if which in (None, "none", ""):
        return None
    path = DEFAULT_ONNX if which == "default" else Path(which)
    if not path.exists():
        warnings.warn(f"evaluate: no style classifier at {path}: style_acc and fmd are left out")
        return None
    clf = StyleClassifier(path)
    if not clf.applies_to(skel):
        print(f"evaluate: the style classifier ({path.name}) was trained on another skeleton; "
              "style_acc and fmd are left out", file=sys.stderr)
        return None
    return clf


# --- quality targets ------------------------------------------------------------------------------------

def quality_targets(report: dict) -> list:
    """The issue's targets for the shipped model, each met / not met / n/a (missing numbers)."""
    seen = report["by_group"]["seen"]["conditions"]
    unseen = report["by_group"]["unseen"]["conditions"]

    def get(tab, cond, method, metric):
        v = tab.get(cond, {}).get(method, {}).get(metric)
        return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else v

    out = []

    def add(name, value, bound, ok):
        out.append({"target": name, "value": value, "bound": bound,
                    "status": "n/a" if ok is None else ("met" if ok else "not met")})

    def ratio(a, b, k, name):
        if a is None or b is None:
            add(name, a, None, None)
        else:
            add(name, a, k * b, a <= k * b)

    ratio(get(seen, "gap40", "rsmt", "l2p"), get(seen, "gap40", "interp", "l2p"), 0.7,
          "seen: l2p gap40 <= 0.7 x interp")
    ratio(get(seen, "gap40", "rsmt", "npss"), get(seen, "gap40", "interp", "npss"), 1.0,
          "seen: npss gap40 <= interp")
    ratio(get(seen, "gap40", "rsmt", "foot_skate"), get(seen, "gap40", "gt", "foot_skate"), 1.3,
          "seen: foot_skate gap40 <= 1.3 x gt")
    for c in ("gap40", "gap40_dt0.5", "gap40_dt2", "gap40_d2", "gap40_d-1"):
        v = get(seen, c, "rsmt", "l2p_last")
        add(f"seen: l2p_last {c} <= 0.4", v, 0.4, None if v is None else v <= 0.4)
    ratio(get(seen, "gap40", "rsmt", "l2p"), get(seen, "gap40", "rsmt_gtphase", "l2p"), 1.1,
          "seen: rsmt l2p gap40 <= 1.1 x rsmt_gtphase")
    ratio(get(unseen, "gap40", "rsmt", "l2p"), get(seen, "gap40", "rsmt", "l2p"), 1.3,
          "unseen l2p gap40 <= 1.3 x seen")
    v = get(seen, "gap40", "rsmt", "style_acc")
    add("seen: style_acc gap40 >= 0.7", v, 0.7, None if v is None else v >= 0.7)
    head = (report.get("sweep") or {}).get("headline") or {}
    if head.get("cases"):
        v = head["broken_rate"]
        add("sweep (<= 2.5 m/s): broken-pose rate = 0", v, 0.0, v <= 0.0)
        v = head["facing_error_median_deg"]
        add("sweep (<= 2.5 m/s): median facing error <= 15 deg", v, 15.0, v <= 15.0)
        v = head["root_error_median_m"]
        add("sweep (<= 2.5 m/s): median root error <= 0.10 m", v, 0.10, v <= 0.10)
    per = report.get("by_builtin_style") or {}
    if per:
        worst = max(per, key=lambda st: per[st]["rsmt_builtin"]["hip_last_cm_median"])
        v = per[worst]["rsmt_builtin"]["hip_last_cm_median"]
        add(f"every built-in style: median hip_last_cm gap40 <= 10 (worst: {worst})", v, 10.0, v <= 10.0)
    return out
