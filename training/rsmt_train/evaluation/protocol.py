"""The evaluation protocol (docs/evaluation.md): conditions, methods, metrics and which metric
applies where.

Windows (docs/evaluation.md, "Protocol"): 10 context frames, then L frames whose last is the target (frame
10 + L - 1). A method produces those L frames: the runtime's transition of L model frames, whose
last frame is the network's own attempt at the target.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..constants import CONTEXT

WINDOW_STEP = 40  # window starts every 40 frames (docs/evaluation.md)
DIVERSITY_SEEDS = 10  # noisy samples per window for diversity
DIVERSITY_WINDOWS = 200  # diversity samples on at most this many windows per gap (0: all)
METHODS = ("rsmt", "rsmt_gtphase", "interp", "hold", "gt")
METRICS = ("l2p", "l2p_last", "hip_last_cm", "npss", "foot_skate", "diversity", "fmd", "style_acc")
DATASETS = {"bandai": "bandai", "100style": "style100", "style100": "style100"}  # --dataset -> datasets.CONFIGS
BUILTIN = "builtin"  # style key of a job that uses the bundle's built-in style of that name
BUILTIN_COND = "gap40"  # the condition also run with each window's built-in style


@dataclass(frozen=True)
class Condition:
    name: str
    gap: int  # L: generated frames; the last one is the attempt at the target (docs/evaluation.md)
    dt: float = 1.0  # duration scale: the gap becomes round(dt * L) frames, the target stays put
    d: float = 1.0  # target displacement scale (the paper's d)

    @property
    def has_gt(self) -> bool:
        return self.dt == 1.0 and self.d == 1.0

    @property
    def window_frames(self) -> int:
        return CONTEXT + self.gap

    def frames(self, min_frames: int = 1, max_frames: int = 10 ** 6) -> int:
        """Frames a method produces, the last on the target, within the model's duration range."""
        n = int(math.floor(self.dt * self.gap + 0.5))
        return int(min(max(n, min_frames), max_frames))


CONDITIONS = (
    Condition("gap10", 10), Condition("gap20", 20), Condition("gap40", 40),
    Condition("gap40_dt0.5", 40, dt=0.5), Condition("gap40_dt2", 40, dt=2.0),
    Condition("gap40_d2", 40, d=2.0), Condition("gap40_d-1", 40, d=-1.0),
)
CONDITION_BY_NAME = {c.name: c for c in CONDITIONS}
FULL_METRICS = ("l2p", "l2p_last", "hip_last_cm", "npss", "foot_skate")
CONTROL_METRICS = ("l2p_last", "hip_last_cm", "foot_skate")
STYLE_GAP = 40  # style_acc and fmd on the 40-frame gap only (reference: length-40 conditions)


def metric_set(cond: Condition, method: str) -> tuple:
    """The metrics a method is scored on under a condition."""
    if not cond.has_gt:
        return CONTROL_METRICS if method != "gt" else ()
    if method == "gt":
        return ("foot_skate", "style_acc") if cond.gap == STYLE_GAP else ("foot_skate",)
    m = FULL_METRICS
    if method == "rsmt":
        m = m + ("diversity",)
    if cond.gap == STYLE_GAP:
        m = m + ("fmd", "style_acc")
    return m
