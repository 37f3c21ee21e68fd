"""The gameplay sweep: transitions to targets a game asks for, not the data's own next pose.

A game says "walk to that point, face that way, in 1.6 s" from wherever the character is. The
sweep plans such transitions on a grid through the runtime (the `rsmt` binding, batched), and
measures what a game sees at arrival. No torch needed.

Cases, per built-in style and per start:
- starts: the bundle's built-in start clips and, with data, 10-frame contexts from the
  validation takes of that style;
- target: distance (m) and direction (degrees, 0 = the start's facing, counter-clockwise seen from
  above) from the start's root, final facing (degrees, relative to the start's facing), duration
  (seconds); each factor drawn from its grid with a seeded RNG, so the marginals are even;
- target pose: a standing or a walking frame of that style from the data (the start clips'
  frames without data), placed at the target and turned to the facing; its predecessor frame,
  placed the same way, gives the target's motion.

Metrics per case (docs/evaluation.md, "The gameplay sweep"):
- broken: some frame of the transition has a joint whose local rotation is farther from the
  training mean than the training range plus `pose_range` MARGIN (15°): the runtime's
  RSMT_FLAG_OUT_OF_RANGE, recomputed here from the bundle's rot stats (docs/bundle.md §5.1);
- root error: XZ distance (m) between the arrival frame's root and the target's;
- facing error: |heading(arrival) - heading(target)| (degrees, 0..180);
- foot skate: as the data windows' (cm/frame, contact height from the start or data frames).
Summaries split by implied speed (distance / duration): targets beyond what a human walks or
runs are reported apart from the ones a game should get right.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .. import features as ft
from .. import metrics as mt
from ..bundle import read_bundle
from ..constants import ROOT
from ..datasets import default_data_dir
from ..rollout import ModelInfo
from ..rot_stats import rotation_angle
from .data import load_eval_data
from .methods import _import_binding

# Grid (the sweep issue's ranges): distance 0.5-4 m, every direction, every final facing, 0.7-2.5 s.
DISTANCES_M = (0.5, 1.0, 2.0, 3.0, 4.0)
DIRECTIONS_DEG = tuple(range(0, 360, 45))
FACINGS_DEG = tuple(range(0, 360, 45))
SECONDS = (0.7, 1.2, 1.8, 2.5)
CASES_PER_START = 24  # per (style, start); the factors are drawn independently from their grids
# Implied speed bands (m/s): a walk is ~1.4, a jog ~2.5, a sprint ~7; the headline is <= 2.5.
SPEED_BANDS = ((0.0, 1.5), (1.5, 2.5), (2.5, 4.0), (4.0, math.inf))
HEADLINE_SPEED = 2.5
MARGIN_RAD = 0.2618  # = rsmt::pose_range::MARGIN (15°)
STAND_SPEED = 0.15  # m/s: root speed of a standing frame at most this
WALK_SPEED = (0.6, 1.8)  # m/s: root speed of a walking frame
DATA_STARTS_PER_STYLE = 1  # data contexts per style (each gets CASES_PER_START cases)


@dataclass(frozen=True)
class Case:
    style: str
    start: str  # built-in start name, or "data" for a data context
    distance: float  # m
    direction: float  # degrees from the start's facing
    facing: float  # degrees from the start's facing
    seconds: float
    target_kind: str  # "stand" | "walk"

    @property
    def speed(self) -> float:
        return self.distance / self.seconds


@dataclass
class Result:
    broken: bool  # any frame outside the training range (recomputed)
    flagged: bool  # the runtime's RSMT_FLAG_OUT_OF_RANGE on any frame
    broken_frames: int
    frames: int
    root_error_m: float
    facing_error_deg: float
    worst_joint: str  # the joint farthest outside its range ('' when none is)
    worst_excess_deg: float  # by how much (degrees past range + margin; <= 0 when inside)
    skate_num: float = 0.0
    skate_cnt: float = 0.0


@dataclass
class SweepInputs:
    """What the sweep draws from: per style, target frames (pose, predecessor) by kind, and
    extra starts (10-frame histories) from data contexts."""

    targets: dict = field(default_factory=dict)  # style -> {"stand": [(pose, prev)], "walk": [...]}
    fallback: dict = field(default_factory=dict)  # kind -> [(pose, prev)] from the start clips
    data_starts: dict = field(default_factory=dict)  # style -> [history (10, P)]
    ground_frames: list = field(default_factory=list)  # poses whose feet set the contact height


# --- poses ---------------------------------------------------------------------------------------

def heading(q) -> np.ndarray:
    """Yaw angle (radians) of root rotations (..., 4) x y z w: the angle of R·(+Z) on XZ from +Z
    towards +X (a yaw by θ about +Y maps +Z onto (sin θ, 0, cos θ))."""
    q = np.asarray(q, np.float64)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    fx = 2.0 * (x * z + w * y)
    fz = 1.0 - 2.0 * (x * x + y * y)
    return np.arctan2(fx, fz)


def yaw_quat(theta: float) -> np.ndarray:
    return np.array([0.0, math.sin(0.5 * theta), 0.0, math.cos(0.5 * theta)])


def rotate_y(v, theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    x, y, z = v
    return np.array([c * x + s * z, y, -s * x + c * z])


def place(pose, prev, root_pos, theta: float):
    """A data frame and its predecessor, moved so the frame's root is at `root_pos` with heading
    `theta` (the predecessor keeps its offset and turn relative to the frame)."""
    pose, prev = np.asarray(pose, np.float64), np.asarray(prev, np.float64)
    h0, hp = float(heading(pose[3:7])), float(heading(prev[3:7]))
    rel = rotate_y(prev[0:3] - pose[0:3], -h0)
    out, out_prev = pose.copy(), prev.copy()
    out[0:3] = root_pos
    out[3:7] = yaw_quat(theta)
    out_prev[0:3] = np.asarray(root_pos) + rotate_y(rel, theta)
    out_prev[3:7] = yaw_quat(theta + (hp - h0))
    out[1] = out_prev[1] = 0.0  # the root is on the ground (docs/bundle.md §6.1)
    return out.astype(np.float32), out_prev.astype(np.float32)


def root_speed(poses, fps: float) -> np.ndarray:
    """Per frame t >= 1, XZ root speed (m/s) from frame t-1 to t."""
    d = np.diff(np.asarray(poses, np.float64)[:, [0, 2]], axis=0)
    return np.linalg.norm(d, axis=-1) * fps


def frames_by_kind(poses, fps: float, limit: int = 8, rng=None) -> dict:
    """Standing and walking frames (pose, predecessor) of one clip, at most `limit` of each."""
    v = root_speed(poses, fps)
    kinds = {"stand": np.nonzero(v <= STAND_SPEED)[0] + 1,
             "walk": np.nonzero((v >= WALK_SPEED[0]) & (v <= WALK_SPEED[1]))[0] + 1}
    out = {}
    for k, idx in kinds.items():
        if len(idx) > limit:
            idx = np.sort((rng or np.random.default_rng(0)).choice(idx, size=limit, replace=False))
        out[k] = [(poses[i], poses[i - 1]) for i in idx]
    return out


# --- the plan ------------------------------------------------------------------------------------

def plan_cases(styles, starts, inputs: SweepInputs, per_start: int = CASES_PER_START, seed: int = 0) -> list:
    """Cases for every (style, start): factors drawn from the grids with an RNG seeded by
    (seed, style, start), so adding a style does not move another's cases."""
    cases = []
    for si, style in enumerate(styles):
        names = list(starts) + ["data"] * len(inputs.data_starts.get(style, []))
        for ki, start in enumerate(names):
            rng = np.random.default_rng([seed, si, ki])
            for _ in range(per_start):
                cases.append(Case(style, start,
                                  float(rng.choice(DISTANCES_M)), float(rng.choice(DIRECTIONS_DEG)),
                                  float(rng.choice(FACINGS_DEG)), float(rng.choice(SECONDS)),
                                  str(rng.choice(("stand", "walk")))))
    return cases


def case_targets(case: Case, start_pose, inputs: SweepInputs, rng):
    """The case's target pose and predecessor, placed relative to the start's last pose."""
    pool = inputs.targets.get(case.style, {}).get(case.target_kind) or inputs.fallback.get(case.target_kind) \
        or inputs.fallback.get("stand") or inputs.fallback.get("walk")
    if not pool:
        raise SystemExit("sweep: no target frame to place (no data and no usable start clip)")
    pose, prev = pool[int(rng.integers(len(pool)))]
    h = float(heading(start_pose[3:7]))
    root = np.asarray(start_pose[0:3], np.float64) + rotate_y(
        np.array([0.0, 0.0, case.distance]), h + math.radians(case.direction))
    root[1] = 0.0
    return place(pose, prev, root, h + math.radians(case.facing))


# --- running --------------------------------------------------------------------------------------

def run_cases(rsmt, model, cases, inputs: SweepInputs, seed: int = 0, noise_scale: float = 1.0,
              batch: int = 256):
    """Steps every case through the runtime. Returns per case (poses (L, P), flags (L,), target)."""
    order = sorted(range(len(cases)), key=lambda i: (cases[i].seconds, cases[i].style))
    out = [None] * len(cases)
    styles = {}
    fps = model.fps
    data_idx = {}
    try:
        for lo in range(0, len(order), batch):
            idx = order[lo:lo + batch]
            chars, targets = [], []
            try:
                for i in idx:
                    c = cases[i]
                    if c.style not in styles:
                        styles[c.style] = model.builtin_style(c.style)
                    if c.start == "data":
                        k = data_idx.setdefault((c.style, i), 0)
                        hist = inputs.data_starts[c.style][k % len(inputs.data_starts[c.style])]
                        ch = rsmt.Character(model, history=np.ascontiguousarray(hist, np.float32),
                                            seed=seed + i, noise_scale=noise_scale, style=styles[c.style])
                    else:
                        ch = rsmt.Character(model, start=c.start, seed=seed + i, noise_scale=noise_scale,
                                            style=styles[c.style])
                    chars.append(ch)
                    rng = np.random.default_rng([seed, i])
                    tgt, prev = case_targets(c, ch.pose(), inputs, rng)
                    ch.set_target(tgt, seconds=c.seconds, target_prev=prev)
                    targets.append(tgt)
                L = [ch.frames_left for ch in chars]
                P = model.pose_floats
                poses = np.zeros((len(idx), max(L), P), np.float32)
                flags = np.zeros((len(idx), max(L)), np.uint32)
                buf = np.zeros((len(idx), P), np.float32)
                for k in range(max(L)):
                    p, f = rsmt.step_batch(chars, out=buf)
                    poses[:, k], flags[:, k] = p, f
                for r, i in enumerate(idx):
                    out[i] = (poses[r, :L[r]].copy(), flags[r, :L[r]].copy(), targets[r])
            finally:
                for ch in chars:
                    ch.close()
    finally:
        for s in styles.values():
            s.close()
    return out


# --- measuring ------------------------------------------------------------------------------------

def measure(case: Case, poses, flags, target, rot_mean, rot_range, names, skel, scale, ground,
            out_of_range_flag: int) -> Result:
    J = len(names)
    local = poses[:, 10:].reshape(len(poses), J, 4).astype(np.float64)
    local /= np.maximum(np.linalg.norm(local, axis=-1, keepdims=True), 1e-12)
    if rot_mean is not None:
        excess = rotation_angle(local, rot_mean[None]) - np.minimum(rot_range[None] + MARGIN_RAD, np.pi)
        per_frame = excess.max(axis=1)
        j = int(np.argmax(excess.max(axis=0)))
        worst = float(excess[:, j].max())
        n_broken = int(np.sum(per_frame > 0))
    else:
        worst, j, n_broken = float("nan"), 0, 0
    last = poses[-1].astype(np.float64)
    root_err = float(np.linalg.norm(last[[0, 2]] - np.asarray(target, np.float64)[[0, 2]]))
    dh = float(heading(last[3:7]) - heading(np.asarray(target, np.float64)[3:7]))
    facing_err = abs(math.degrees(math.atan2(math.sin(dh), math.cos(dh))))
    gpos, _ = ft.pose_to_global(poses, skel, scale)
    foot = gpos[None, :, list(skel.foot_joints)]
    num, cnt = mt.foot_skate_terms(foot, ground=ground)
    return Result(broken=n_broken > 0, flagged=bool(np.any(flags & out_of_range_flag)), broken_frames=n_broken,
                  frames=len(poses), root_error_m=root_err, facing_error_deg=facing_err,
                  worst_joint=names[j] if worst > 0 else "", worst_excess_deg=math.degrees(worst) if worst == worst else worst,
                  skate_num=float(num[0]), skate_cnt=float(cnt[0]))


def summarise(cases, results, mask=None) -> dict:
    idx = [i for i in range(len(cases)) if mask is None or mask[i]]
    if not idx:
        return {"cases": 0}
    r = [results[i] for i in idx]
    root = np.array([x.root_error_m for x in r])
    face = np.array([x.facing_error_deg for x in r])
    num, cnt = sum(x.skate_num for x in r), sum(x.skate_cnt for x in r)
    return {
        "cases": len(idx),
        "broken_rate": float(np.mean([x.broken for x in r])),
        "flagged_rate": float(np.mean([x.flagged for x in r])),
        "broken_frame_rate": float(sum(x.broken_frames for x in r) / max(1, sum(x.frames for x in r))),
        "root_error_median_m": float(np.median(root)),
        "root_error_mean_m": float(np.mean(root)),
        "root_error_p90_m": float(np.percentile(root, 90)),
        "facing_error_median_deg": float(np.median(face)),
        "facing_error_mean_deg": float(np.mean(face)),
        "facing_error_p90_deg": float(np.percentile(face, 90)),
        "foot_skate": float(num / cnt) if cnt > 0 else float("nan"),
    }


def band_name(lo: float, hi: float) -> str:
    return f"<= {hi:g} m/s" if lo == 0 else (f"> {lo:g} m/s" if hi == math.inf else f"{lo:g}-{hi:g} m/s")


def report(cases, results) -> dict:
    """Summaries: headline (implied speed <= 2.5 m/s), each speed band, each style (headline
    speeds), each start kind, and turns (|facing| > 90°) against the rest (headline speeds)."""
    speed = np.array([c.speed for c in cases])
    head = speed <= HEADLINE_SPEED + 1e-9
    out = {
        "definition": {
            "broken": "a frame with a joint whose local rotation is farther from the training mean than the "
                      "training range plus 15 degrees (bundle stats.rot_mean/rot_range)",
            "root_error_m": "XZ distance of the arrival frame's root from the target's",
            "facing_error_deg": "heading difference at arrival, 0..180",
            "implied_speed": "distance / duration",
        },
        "grid": {"distances_m": list(DISTANCES_M), "directions_deg": list(DIRECTIONS_DEG),
                 "facings_deg": list(FACINGS_DEG), "seconds": list(SECONDS)},
        "headline": summarise(cases, results, head),
        "all": summarise(cases, results),
        "by_speed": {band_name(lo, hi): summarise(cases, results, (speed > lo) & (speed <= hi))
                     for lo, hi in SPEED_BANDS},
        "by_style": {s: summarise(cases, results, head & np.array([c.style == s for c in cases]))
                     for s in sorted({c.style for c in cases})},
        "by_start": {s: summarise(cases, results, head & np.array([c.start == s for c in cases]))
                     for s in sorted({c.start for c in cases})},
    }
    turn = np.array([min(c.facing, 360 - c.facing) > 90 for c in cases])
    out["by_turn"] = {"turn > 90 deg": summarise(cases, results, head & turn),
                      "turn <= 90 deg": summarise(cases, results, head & ~turn)}
    worst = {}
    for r in results:
        if r.worst_joint:
            worst[r.worst_joint] = worst.get(r.worst_joint, 0) + 1
    out["worst_joints"] = dict(sorted(worst.items(), key=lambda kv: -kv[1]))
    return out


def _f(v, pct=False, unit=""):
    if v is None or (isinstance(v, float) and v != v):
        return "n/a"
    return f"{100 * v:.1f}%" if pct else f"{v:.3g}{unit}"


def markdown(rep: dict) -> str:
    lines = ["## Gameplay sweep", "",
             "Targets a game asks for (docs/evaluation.md, \"The gameplay sweep\"): distance 0.5-4 m, every "
             "direction, every final facing, 0.7-2.5 s, every built-in style, from the built-in starts and "
             "data contexts. Broken: " + rep["definition"]["broken"] + ".", "",
             "| group | cases | broken | flagged | root err median / p90 (m) | facing err median / p90 (deg) | foot skate |",
             "|---|---|---|---|---|---|---|"]

    def row(name, s):
        if not s.get("cases"):
            return f"| {name} | 0 | | | | | |"
        return (f"| {name} | {s['cases']} | {_f(s['broken_rate'], True)} | {_f(s['flagged_rate'], True)} | "
                f"{_f(s['root_error_median_m'])} / {_f(s['root_error_p90_m'])} | "
                f"{_f(s['facing_error_median_deg'])} / {_f(s['facing_error_p90_deg'])} | {_f(s['foot_skate'])} |")

    lines.append(row(f"**implied speed <= {HEADLINE_SPEED:g} m/s**", rep["headline"]))
    for k, s in rep["by_speed"].items():
        lines.append(row(f"speed {k}", s))
    for k, s in rep["by_turn"].items():
        lines.append(row(f"{k} (<= {HEADLINE_SPEED:g} m/s)", s))
    for k, s in rep["by_start"].items():
        lines.append(row(f"start {k} (<= {HEADLINE_SPEED:g} m/s)", s))
    lines.append(row("all", rep["all"]))
    lines += ["", "Per built-in style (implied speed <= 2.5 m/s):", "",
              "| style | cases | broken | root err median (m) | facing err median (deg) |", "|---|---|---|---|---|"]
    for k, s in rep["by_style"].items():
        if s.get("cases"):
            lines.append(f"| {k} | {s['cases']} | {_f(s['broken_rate'], True)} | {_f(s['root_error_median_m'])} | "
                         f"{_f(s['facing_error_median_deg'])} |")
    if rep["worst_joints"]:
        lines += ["", "Joints farthest outside their range, by cases: " +
                  ", ".join(f"{k} {v}" for k, v in list(rep["worst_joints"].items())[:8]) + "."]
    return "\n".join(lines) + "\n"


# --- inputs ---------------------------------------------------------------------------------------

def inputs_from_bundle(model, start_clips: dict, fps: float) -> SweepInputs:
    """Targets from the bundle's own start clips (no data): their standing and walking frames."""
    inp = SweepInputs()
    rng = np.random.default_rng(0)
    for clip in start_clips.values():
        for k, v in frames_by_kind(np.asarray(clip, np.float64), fps, rng=rng).items():
            inp.fallback.setdefault(k, []).extend(v)
        inp.ground_frames.append(np.asarray(clip))
    return inp


def add_data_inputs(inp: SweepInputs, data, styles, split: str = "val", context: int = 10,
                    per_style: int = DATA_STARTS_PER_STYLE, seed: int = 0):
    """Per style: target frames from that style's takes of `split` (originals, not re-timed or
    mirrored copies), and `per_style` 10-frame contexts as extra starts."""
    prep = data.prep
    rng = np.random.default_rng(seed)
    for i in range(prep.num_takes):
        if prep.take_split[i] != split or prep.take_augment[i]:
            continue
        style = data.style_of(i)
        if style not in styles:
            continue
        poses = data.take(i).poses
        if len(poses) < context + 2:
            continue
        for k, v in frames_by_kind(poses, prep.fps, rng=rng).items():
            inp.targets.setdefault(style, {}).setdefault(k, []).extend(v)
        inp.data_starts.setdefault(style, [])
        s = int(rng.integers(0, len(poses) - context))
        inp.data_starts[style].append(poses[s:s + context])
        inp.ground_frames.append(poses)
    for style in list(inp.data_starts):
        h = inp.data_starts[style]
        pick = np.random.default_rng([seed, len(h)]).permutation(len(h))[:per_style]
        inp.data_starts[style] = [h[k] for k in sorted(pick)]


def sweep(bundle_path, out_dir=None, data=None, per_start: int = CASES_PER_START, seed: int = 0,
          noise_scale: float = 1.0, styles=None, rsmt=None, split: str = "val") -> dict:
    """Runs the sweep on a bundle; `data` (an evaluate.EvalData) adds data targets and starts.
    Writes sweep.json and sweep.md into `out_dir` when given. Returns the report."""
    if rsmt is None:
        rsmt = _import_binding()
    b = read_bundle(Path(bundle_path))
    info = ModelInfo(b.manifest)
    names = list(info.skel.names)
    rot_mean = b.stats.get("rot_mean")
    rot_range = b.stats.get("rot_range")
    rot_mean = None if rot_mean is None else np.asarray(rot_mean, np.float64)
    rot_range = None if rot_range is None else np.asarray(rot_range, np.float64)
    model = rsmt.Model.load(str(bundle_path))
    try:
        all_styles = list(model.styles)
        styles = [s for s in (styles or all_styles) if s in all_styles]
        starts = list(model.starts)
        start_clips = {k: np.asarray(v) for k, v in b.starts.items()}
        inp = inputs_from_bundle(model, start_clips, info.fps)
        if data is not None:
            add_data_inputs(inp, data, set(styles), split=split, seed=seed)
        foot = list(info.skel.foot_joints)
        gpos = np.concatenate([ft.pose_to_global(p, info.skel, info.scale)[0][:, foot, 1] for p in inp.ground_frames])
        ground = mt.contact_heights(gpos)
        cases = plan_cases(styles, starts, inp, per_start, seed)
        runs = run_cases(rsmt, model, cases, inp, seed=seed, noise_scale=noise_scale)
        flag = int(getattr(rsmt, "FLAG_OUT_OF_RANGE", 16))
        results = [measure(c, p, f, t, rot_mean, rot_range, names, info.skel, info.scale, ground, flag)
                   for c, (p, f, t) in zip(cases, runs)]
    finally:
        model.close()
    rep = report(cases, results)
    rep["bundle"] = str(bundle_path)
    rep["noise_scale"] = noise_scale
    rep["has_rot_stats"] = rot_mean is not None
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "sweep.json").write_text(json.dumps(rep, indent=1) + "\n")
        (out_dir / "sweep.md").write_text(markdown(rep))
        with open(out_dir / "sweep_cases.jsonl", "w") as f:
            for c, r in zip(cases, results):
                f.write(json.dumps({**asdict(c), **asdict(r)}) + "\n")
    return rep


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rsmt_train.evaluation.sweep", description=__doc__.split("\n\n")[0])
    ap.add_argument("--bundle", required=True, help=".rsmt bundle")
    ap.add_argument("--out", help="directory for sweep.json, sweep.md and sweep_cases.jsonl")
    ap.add_argument("--data-dir", help="mocap data (adds data targets and starts); default: $RSMT_DATA_DIR")
    ap.add_argument("--no-data", action="store_true", help="targets from the bundle's start clips only")
    ap.add_argument("--dataset", default="bandai")
    ap.add_argument("--cache", help="preprocessing cache directory")
    ap.add_argument("--per-start", type=int, default=CASES_PER_START)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise-scale", type=float, default=1.0, help="the runtime's default is 1")
    a = ap.parse_args(argv)
    data = None
    if not a.no_data:
        d = Path(a.data_dir) if a.data_dir else default_data_dir()
        if d.exists():
            info = ModelInfo(read_bundle(Path(a.bundle)).manifest)
            data = load_eval_data(a.dataset, d, a.cache or ROOT / "training" / ".cache", info.skel, info.scale)
        else:
            print(f"sweep: no data at {d}; targets from the bundle's start clips only", file=sys.stderr)
    rep = sweep(a.bundle, a.out, data, a.per_start, a.seed, a.noise_scale)
    print(markdown(rep))
    return 0


if __name__ == "__main__":
    sys.exit(main())
