"""The report: report.json (NaN-free), report.md and the plots."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .protocol import CONDITIONS, METHODS, METRICS
from .sweep import markdown as sweep_markdown


def write_report(out_dir: Path, report: dict, curves: dict) -> dict:
    """OUT_DIR/report.json, report.md and the plots (curves: per condition and method, the mean L2P
    of each generated frame). Returns the report as written (NaN and inf as None)."""
    report = _clean(report)
    (out_dir / "report.json").write_text(json.dumps(report, indent=1, allow_nan=False))
    (out_dir / "report.md").write_text(report_markdown(report))
    write_plots(out_dir, report, curves)
    return report


def _clean(x):
    """NaN/inf -> None, numpy scalars -> Python (JSON without NaN)."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


# --- report.md and plots --------------------------------------------------------------------------------

def _fmt(v):
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _tables_md(conds: dict, windows: dict) -> list:
    lines = []
    for name in [c.name for c in CONDITIONS]:
        if name not in conds:
            continue
        rows = conds[name]
        cols = [m for m in METRICS if any(m in r for r in rows.values())]
        lines.append(f"**{name}** ({windows.get(name, '?')} windows)\n")
        lines.append("| method | " + " | ".join(cols) + " |")
        lines.append("|---|" + "---|" * len(cols))
        for m in METHODS:
            if m in rows:
                lines.append(f"| {m} | " + " | ".join(_fmt(rows[m].get(c)) for c in cols) + " |")
        lines.append("")
    return lines


def report_markdown(r: dict) -> str:
    bd = r.get("bundle", {})
    L = [f"# Evaluation of `{bd.get('name')}`", "",
         f"Bundle `{bd.get('path')}` (init {bd.get('provenance', {}).get('init')}, config "
         f"{bd.get('provenance', {}).get('config')}), backend **{r.get('backend')}**. "
         f"Data: {r['data'].get('dataset')} at `{r['data'].get('dir')}`, split `{r['data'].get('split')}`, "
         f"fingerprint `{str(r['data'].get('fingerprint'))[:16]}`.",
         f"Seen styles ({len(r['seen_styles'])}): {', '.join(r['seen_styles']) or '–'}. "
         f"Unseen styles ({len(r['unseen_styles'])}): {', '.join(r['unseen_styles']) or '–'}.", ""]
    if r["data"].get("skipped"):
        L += [f"Skipped data files (unreadable): {', '.join(r['data']['skipped'])}", ""]
    L += ["Windows: 10 context frames, a gap of L frames, the target (the frame after the gap). Every method "
          "produces the gap and the arrival frame (frames per condition: "
          + ", ".join(f"{k} {v}" for k, v in r.get("frames", {}).items()) + "). "
          "l2p: normalised positions of the pos joints (bundle statistics), lower is better; npss: ×1 (not ×100); "
          "foot_skate cm/frame; diversity cm²; style_acc a fraction. See docs/evaluation.md.", ""]
    qt = r.get("quality_targets", [])
    if qt:
        L += ["## Quality targets", "", "| target | value | bound | status |", "|---|---|---|---|"]
        for q in qt:
            L.append(f"| {q['target']} | {_fmt(q['value'])} | {_fmt(q['bound'])} | {q['status']} |")
        L.append("")
    L += ["## All styles", ""] + _tables_md(r["conditions"], r["windows"])
    for grp in ("seen", "unseen"):
        c = r["by_group"][grp]["conditions"]
        L += [f"## {grp.capitalize()} styles", ""]
        if c:
            L += _tables_md(c, {k: _group_windows(r, k, grp) for k in c})
        else:
            L += ["(none in this data)", ""]
    per = r.get("by_builtin_style") or {}
    if per:
        L += ["## Arrival per built-in style (gap40)", "",
              "Median distance (cm) of the last frame's hip from the target's, with the window's style clip "
              "(`rsmt`) and with the bundle's built-in style of that name (`rsmt_builtin`).", "",
              "| style | windows | rsmt | rsmt_builtin |", "|---|---|---|---|"]
        for st, v in per.items():
            L.append(f"| {st} | {v['windows']} | {_fmt(v.get('rsmt', {}).get('hip_last_cm_median'))} | "
                     f"{_fmt(v['rsmt_builtin']['hip_last_cm_median'])} |")
        L.append("")
    if r.get("sweep"):
        L += [sweep_markdown(r["sweep"])]
    clf = r.get("classifier")
    if clf:
        L += ["## Style classifier", "",
              f"`{clf.get('path')}`: {len(clf.get('classes', []))} classes, accuracy on real validation clips "
              f"{_fmt(clf.get('accuracy'))} (chance {_fmt(clf.get('chance_level'))}, uniform "
              f"{_fmt(clf.get('chance_uniform'))}), {clf.get('clip_frames')}-frame clips.", ""]
    else:
        L += ["Style classifier: not applied (absent or trained on another skeleton): no style_acc, no fmd.", ""]
    t = r.get("timing_s", {})
    L += [f"Runtime {_fmt(t.get('runtime'))} s, total {_fmt(t.get('total'))} s.", ""]
    return "\n".join(L)


def _group_windows(r, cond, grp):
    styles = set(r["seen_styles"] if grp == "seen" else r["unseen_styles"])
    by = r["data"].get("windows_by_style", {}).get(cond, {})
    return sum(v for k, v in by.items() if k in styles)


def write_plots(out_dir: Path, report: dict, curves: dict):
    try:  # matplotlib is optional (the `train` extra): without it there are no plots
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    written = []
    gaps = [c for c in ("gap10", "gap20", "gap40") if c in curves]
    if gaps:
        fig, axes = plt.subplots(1, len(gaps), figsize=(5 * len(gaps), 3.6), squeeze=False)
        for ax, c in zip(axes[0], gaps):
            for m in METHODS:
                if m in curves[c] and m != "gt":
                    y = curves[c][m]
                    ax.plot(np.arange(1, len(y) + 1), y, label=m)
            ax.set_title(f"{c}: L2P per frame")
            ax.set_xlabel("frame after the context")
            ax.set_ylabel("L2P")
            ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out_dir / "l2p_per_frame.png", dpi=100)
        plt.close(fig)
        written.append(out_dir / "l2p_per_frame.png")
    conds = [c.name for c in CONDITIONS if c.name in report["conditions"]]
    if conds:
        fig, ax = plt.subplots(figsize=(max(6, 1.3 * len(conds)), 3.6))
        width = 0.8 / len(METHODS)
        for k, m in enumerate(METHODS):
            ys = [report["conditions"][c].get(m, {}).get("foot_skate") for c in conds]
            xs = [i + (k - len(METHODS) / 2 + 0.5) * width for i in range(len(conds))]
            ax.bar([x for x, y in zip(xs, ys) if y is not None], [y for y in ys if y is not None], width, label=m)
        ax.set_xticks(range(len(conds)))
        ax.set_xticklabels(conds, fontsize=8)
        ax.set_ylabel("foot skate (cm/frame)")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out_dir / "foot_skate.png", dpi=100)
        plt.close(fig)
        written.append(out_dir / "foot_skate.png")
    return written
