"""The whole evaluation of one bundle: `evaluate(EvalConfig(...))` builds every condition's windows,
runs every transition in one batched run, scores the methods and writes the report."""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import features as ft
from .. import metrics as mt
from ..bundle import read_bundle
from ..constants import CONTEXT, ROOT, STYLE_CLIP_FRAMES
from ..rollout import ModelInfo
from .data import assign_style_clips, build_condition, limit_windows, load_eval_data, make_windows, style_clip_pool
from .methods import Job, hold_method, interp_method, run_rsmt
from .protocol import (BUILTIN, BUILTIN_COND, CONDITION_BY_NAME, CONDITIONS, DATASETS, DIVERSITY_SEEDS,
                       DIVERSITY_WINDOWS, METHODS, STYLE_GAP, WINDOW_STEP, metric_set)
from .report import write_report
from .sweep import sweep
from .scoring import (Measure, builtin_arrival, by_builtin_style, diversity_subset, load_classifier, quality_targets,
                      summarise)


@dataclass(frozen=True)
class EvalConfig:
    """One evaluation (the flags of `python -m rsmt_train.evaluate`, docs/evaluation.md)."""

    bundle: Path  # the .rsmt bundle to evaluate
    data: Path  # the data directory
    dataset: str  # a key of protocol.DATASETS
    out: Path  # report.json, report.md and the plots are written here
    cache: Path | None = None  # preprocessing cache (None: training/.cache)
    backend: str = "rsmt"  # "rsmt": the Rust runtime through the binding; "reference": the Python loop
    split: str = "val"  # the take split evaluated on
    seed: int = 0  # style-clip choice and window subsampling
    diversity_seeds: int = DIVERSITY_SEEDS  # noisy samples per window (fewer than 2: no diversity)
    max_windows: int | None = None  # at most this many windows per gap
    batch: int = 512  # characters per step_batch
    classifier: str = "default"  # style classifier ONNX, "default" (the shipped one) or "none"
    originals_only: bool = False  # skip the mirrored and re-timed copies
    conditions: tuple | None = None  # condition names (None: every condition)
    progress: bool = True  # progress lines on stderr
    diversity_windows: int = DIVERSITY_WINDOWS  # diversity on at most this many windows per gap (0: all)
    sweep_per_start: int = 0  # gameplay sweep cases per (style, start) (sweep.py; 0: no sweep; rsmt backend)


def evaluate(cfg: EvalConfig) -> dict:
    """Evaluate a bundle; returns the report as written to cfg.out (report.json)."""
    t_start = time.time()
    bundle_path = Path(cfg.bundle)
    out_dir = Path(cfg.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    b = read_bundle(bundle_path)
    info = ModelInfo(b.manifest)
    skel = info.skel
    std = b.stats["pos_std"]
    cache_dir = Path(cfg.cache) if cfg.cache else ROOT / "training" / ".cache"
    data = load_eval_data(cfg.dataset, cfg.data, cache_dir, skel, info.scale)
    prep = data.prep
    if abs(prep.fps - info.fps) > 1e-6:
        raise SystemExit(f"data at {prep.fps} fps, the model at {info.fps}")
    seen_all = set(b.manifest["styles"])
    data_styles = sorted(set(prep.styles))
    seen_styles = [s for s in data_styles if s in seen_all]
    unseen_styles = [s for s in data_styles if s not in seen_all]
    clf = load_classifier(cfg.classifier, skel)

    pae_sess = None
    if "pae" in b.graphs:
        import onnxruntime as ort  # slow to import, and only bundles with a `pae` graph need it here

        so = ort.SessionOptions()
        so.intra_op_num_threads = so.inter_op_num_threads = 1
        pae_sess = ort.InferenceSession(b.graphs["pae"], so, providers=["CPUExecutionProvider"])

    conds = [CONDITION_BY_NAME[c] for c in (cfg.conditions or [c.name for c in CONDITIONS])]
    pool = style_clip_pool(data, cfg.split, STYLE_CLIP_FRAMES,
                           int(b.manifest.get("style_clip", {}).get("min_frames", 10)))
    lo, hi = info.min_frames, info.max_frames
    windows_by_gap, clips_by_gap = {}, {}
    cds = {}
    for c in conds:
        if c.gap not in windows_by_gap:
            w = limit_windows(make_windows(data, c.gap, cfg.split, cfg.originals_only), cfg.max_windows, cfg.seed)
            windows_by_gap[c.gap] = w
            clips_by_gap[c.gap] = assign_style_clips(data, w, pool, cfg.split, cfg.seed)
        w = windows_by_gap[c.gap]
        if len(w) == 0:
            continue
        cds[c.name] = build_condition(data, c, w, clips_by_gap[c.gap], c.frames(lo, hi), pae_sess)
    if not cds:
        raise SystemExit(f"no evaluation windows: split {cfg.split!r} has no take of >= {CONTEXT + 10} frames")

    # contact height of each foot joint: from the ground truth of every evaluated take
    eval_takes = sorted({int(t) for cd in cds.values() for t in cd.windows.take})
    foot = list(skel.foot_joints)
    ground = mt.contact_heights(np.concatenate([data.take(t).gpos[:, foot, 1] for t in eval_takes]))

    # every runtime transition, in one batched run
    clip_poses = {}
    jobs, slots = [], []
    div_sets = {}
    for name, cd in cds.items():
        for i, key in enumerate(cd.clips):
            if key not in clip_poses:
                t, a, n = key
                clip_poses[key] = data.take(t).poses[a:a + n]
        methods = [("rsmt", 0, 0.0, False)]
        if cd.gt_phase is not None:
            methods.append(("rsmt_gtphase", 0, 0.0, True))
        div_idx = None
        if cd.cond.has_gt and "diversity" in metric_set(cd.cond, "rsmt") and cfg.diversity_seeds >= 2:
            methods += [(f"div{s}", s, 1.0, False) for s in range(cfg.diversity_seeds)]
            div_idx = diversity_subset(len(cd.windows), cfg.diversity_windows, cfg.seed)
            div_sets[name] = div_idx
        for m, s, ns, use_phase in methods:
            for i in (div_idx if m.startswith("div") else range(len(cd.windows))):
                jobs.append(Job(cd.history[i], cd.target[i], cd.target_prev[i], cd.frames, cd.clips[i],
                                seed=1_000_003 * s + i, noise_scale=ns,
                                phase=cd.gt_phase[i] if use_phase else None))
                slots.append((name, m, i))
    # the built-in style of each seen window's style, by name (the default-model issue's per-style check)
    builtin = set(b.styles) if cfg.backend == "rsmt" else set()
    if BUILTIN_COND in cds and builtin:
        cd = cds[BUILTIN_COND]
        for i, st in enumerate(cd.windows.style):
            if st in builtin:
                jobs.append(Job(cd.history[i], cd.target[i], cd.target_prev[i], cd.frames, (BUILTIN, st),
                                seed=i, noise_scale=0.0, phase=None))
                slots.append((BUILTIN_COND, "rsmt_builtin", i))
    print(f"evaluate: {len(jobs)} transitions ({sum(j.frames for j in jobs)} character-steps) over "
          f"{len(cds)} conditions, {len(clip_poses)} style clips; backend {cfg.backend}", file=sys.stderr, flush=True)
    t_run = time.time()
    poses = run_rsmt(bundle_path, jobs, clip_poses, info.fps, cfg.batch, cfg.backend, cfg.progress)
    t_run = time.time() - t_run
    gen = {}
    for (name, m, i), p in zip(slots, poses):
        gen.setdefault((name, m), {})[i] = p

    def to_global(d, n):
        arr = np.stack([d[i] for i in range(n)]).astype(np.float64)
        return ft.pose_to_global(arr, skel, info.scale)

    # per-window terms
    terms = {}
    builtin_hip = None
    for name, cd in cds.items():
        B = len(cd.windows)
        meas = Measure(cd, skel, std, clf, ground)
        style_cond = cd.cond.has_gt and cd.cond.gap == STYLE_GAP
        outputs = {}
        for m in ("rsmt", "rsmt_gtphase"):
            if (name, m) in gen:
                outputs[m] = to_global(gen[(name, m)], B)
        if (name, "rsmt_builtin") in gen:
            builtin_hip = builtin_arrival(cd, gen[(name, "rsmt_builtin")], skel, info.scale)
        outputs["interp"] = interp_method(cd, skel)
        outputs["hold"] = hold_method(cd, skel)
        if cd.cond.has_gt:
            outputs["gt"] = (cd.gt_gpos, cd.gt_grot)
        tc = {}
        for m, (gp, gr) in outputs.items():
            tc[m] = meas(gp, gr, with_style=style_cond)
        if (name, "div0") in gen:
            idx = div_sets[name]
            samples = np.stack([ft.pose_to_global(np.stack([gen[(name, f"div{s}")][i] for i in idx]).astype(np.float64),
                                                  skel, info.scale)[0] for s in range(cfg.diversity_seeds)])
            d = np.full(B, np.nan)
            d[idx] = mt.diversity_terms(samples)
            tc["rsmt"]["diversity"] = d
        terms[name] = tc

    # aggregate: all, seen, unseen
    def tables(mask_of):
        res = {}
        for name, cd in cds.items():
            mask = mask_of(cd)
            if not np.any(mask):
                continue
            row = {}
            for m, tm in terms[name].items():
                vals = summarise(tm, mask, metric_set(cd.cond, m), terms[name].get("gt"), cd.windows.style,
                                 clf.classes if clf else ())
                if vals:
                    row[m] = vals
            res[name] = {m: row[m] for m in METHODS if m in row}
        return res

    seen_set = set(seen_styles)
    report = {
        "conditions": tables(lambda cd: np.ones(len(cd.windows), bool)),
        "by_group": {
            "seen": {"conditions": tables(lambda cd: np.array([s in seen_set for s in cd.windows.style], bool))},
            "unseen": {"conditions": tables(lambda cd: np.array([s not in seen_set for s in cd.windows.style],
                                                                 bool))},
        },
        "windows": {name: int(len(cd.windows)) for name, cd in cds.items()},
        "data": {"fingerprint": prep.meta.get("fingerprint", ""), "styles": data_styles,
                 "dataset": DATASETS.get(cfg.dataset, cfg.dataset), "dir": str(cfg.data), "split": cfg.split,
                 "skipped": data.skipped, "originals_only": bool(cfg.originals_only),
                 "windows_by_style": {name: _count(cd.windows.style) for name, cd in cds.items()}},
        "seen_styles": seen_styles,
        "unseen_styles": unseen_styles,
        "by_builtin_style": by_builtin_style(cds.get(BUILTIN_COND), terms.get(BUILTIN_COND, {}), builtin_hip),
        "frames": {name: int(cd.frames) for name, cd in cds.items()},
        "bundle": {"path": str(bundle_path), "name": b.manifest.get("name"),
                   "provenance": {k: b.manifest.get("provenance", {}).get(k)
                                  for k in ("init", "config", "data", "steps", "commit")},
                   "durations": b.manifest.get("durations"), "has_pae": "pae" in b.graphs},
        "backend": cfg.backend,
        "classifier": clf.describe() if clf else None,
        "foot_contact_height_cm": {skel.names[j]: float(h) for j, h in zip(foot, ground)},
        "settings": {"seed": cfg.seed, "diversity_seeds": cfg.diversity_seeds,
                     "diversity_windows": cfg.diversity_windows, "max_windows": cfg.max_windows,
                     "window_step": WINDOW_STEP, "style_clip_frames": STYLE_CLIP_FRAMES},
        "timing_s": {"runtime": round(t_run, 2), "total": None},
    }
    if cfg.sweep_per_start > 0 and cfg.backend == "rsmt":
        report["sweep"] = sweep(bundle_path, out_dir, data=data, per_start=cfg.sweep_per_start, seed=cfg.seed,
                                split=cfg.split)
    report["quality_targets"] = quality_targets(report)
    curves = {name: {m: np.mean(t["l2p_frames"], axis=0).tolist() for m, t in terms[name].items() if "l2p_frames" in t}
              for name in cds}
    report["timing_s"]["total"] = round(time.time() - t_start, 2)
    return write_report(out_dir, report, curves)


def _count(styles) -> dict:
    u, c = np.unique(np.asarray(styles, dtype=str), return_counts=True)
    return {str(a): int(b) for a, b in zip(u, c)}
