"""The evaluator's style classifier: train (torch), export (ONNX), run (onnxruntime, no torch).

    python -m rsmt_train.style_classifier --dataset bandai --data DIR --cache runs/.cache \\
        --out training/rsmt_train/data/style_classifier.onnx

A small 1-D convolutional net over per-frame-aligned features of 40-frame clips (the style
encoder's columns, bundle.md §6.4: `features.style_features`, normalised per channel), pooled
over time (the **embedding**, used for FMD), then a linear layer and a softmax over the training
styles (used for `style_acc`). It trains on the **training split** of every style in the data
(original takes and their mirrored copies; re-timed copies change the speed, a style cue, and are
left out) and never on validation takes, on which it reports its accuracy and chance level.

Files: `<out>.onnx` (dynamo exporter, opset 18, one self-contained file; input `features`
(batch, 12·(J−1), 39) normalised; outputs `embedding` (batch, E) and `probs` (batch, K)) and
`<out>.json` (class names, joint names, input normalisation, accuracy, chance level, command).
"""
from __future__ import annotations

import argparse
import io
import json
import logging
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from . import features as ft
from .constants import ROOT
from .datasets import default_data_dir
from .evaluation.data import load_eval_data
from .skeleton import Skeleton

DEFAULT_ONNX = Path(__file__).resolve().parent / "data" / "style_classifier.onnx"
CLIP_FRAMES = 40
FORMAT = 1


# --- features (numpy) ---------------------------------------------------------------------------

def dynamic_features(cols) -> np.ndarray:
    """Style-encoder columns (..., 12·(J−1), n) -> their motion only (..., 12·(J−1), n − 1): the
    velocity channels (columns 1 ..) and the first differences of the position and rotation
    channels. A frozen pose gives zeros: the classifier cannot recognise a style from posture
    alone, so a held pose or a stiff interpolation does not score as the right style."""
    cols = np.asarray(cols, np.float32)
    m = cols.shape[-2] // 12
    pos, vel, rot = cols[..., :3 * m, :], cols[..., 3 * m:6 * m, :], cols[..., 6 * m:, :]
    return np.concatenate([vel[..., 1:], np.diff(pos, axis=-1), np.diff(rot, axis=-1)], axis=-2)


FEATURES = {"full": lambda c: np.asarray(c, np.float32), "dynamic": dynamic_features}
FEATURE_DOC = {
    "full": "features.style_features of the clip (bundle.md §6.4 style-encoder columns, per-frame aligned, cm)",
    "dynamic": "features.style_features of the clip (bundle.md §6.4 style-encoder columns, per-frame aligned, cm), "
               "then style_classifier.dynamic_features: the velocity channels from column 1 on and the first "
               "differences of the position and rotation channels (clip_frames - 2 columns)",
}


def clip_columns(gpos, grot, skel: Skeleton) -> np.ndarray:
    """Style-encoder columns (B, 12·(J−1), T−1) of clips gpos (B, T, J, 3) cm, grot (B, T, J, 4)."""
    return np.stack([ft.style_features(p, q, skel) for p, q in zip(gpos, grot)]).astype(np.float32)


def clip_features(gpos, grot, skel: Skeleton, kind: str = "dynamic") -> np.ndarray:
    """The classifier's un-normalised input for clips gpos (B, T, J, 3), grot (B, T, J, 4)."""
    return FEATURES[kind](clip_columns(gpos, grot, skel))


def normalisation(feats: list) -> tuple:
    """Per-channel mean and std (floored at 1e-3) over the columns of a list of (C, T) arrays."""
    x = np.concatenate([f.T for f in feats], axis=0).astype(np.float64)
    return x.mean(0), np.maximum(x.std(0), 1e-3)


# --- inference (onnxruntime) ---------------------------------------------------------------------

class StyleClassifier:
    """The exported classifier in onnxruntime, with its JSON."""

    def __init__(self, onnx_path=DEFAULT_ONNX):
        import onnxruntime as ort  # slow to import, and only a run of the classifier needs it

        self.path = Path(onnx_path)
        self.meta = json.loads(self.path.with_suffix(".json").read_text())
        if self.meta.get("format") != FORMAT:
            raise ValueError(f"{self.path}: classifier format {self.meta.get('format')} (this code reads {FORMAT})")
        self.classes = list(self.meta["classes"])
        self.joints = list(self.meta["joints"])
        self.clip_frames = int(self.meta["clip_frames"])
        self.kind = self.meta.get("features", "full")
        self.mean = np.asarray(self.meta["normalisation"]["mean"], np.float32)[:, None]
        self.std = np.asarray(self.meta["normalisation"]["std"], np.float32)[:, None]
        so = ort.SessionOptions()
        so.intra_op_num_threads = so.inter_op_num_threads = 1
        self.sess = ort.InferenceSession(str(self.path), so, providers=["CPUExecutionProvider"])

    def applies_to(self, skel: Skeleton) -> bool:
        return list(skel.names) == self.joints

    def run(self, feats) -> tuple:
        """Un-normalised input features (B, C, columns) -> (embedding (B, E), probs (B, K))."""
        x = ((np.asarray(feats, np.float32) - self.mean) / self.std).astype(np.float32)
        embs, probs = [], []
        for i in range(0, len(x), 1024):
            e, p = self.sess.run(["embedding", "probs"], {"features": x[i:i + 1024]})
            embs.append(e)
            probs.append(p)
        if not embs:
            K = len(self.classes)
            return np.zeros((0, int(self.meta["embedding_dim"]))), np.zeros((0, K))
        return np.concatenate(embs).astype(np.float64), np.concatenate(probs).astype(np.float64)

    def classify(self, gpos, grot, skel: Skeleton) -> tuple:
        """Clips gpos (B, clip_frames, J, 3) cm, grot (B, clip_frames, J, 4) -> (embedding, probs)."""
        n = self.clip_frames
        if gpos.shape[1] != n:
            raise ValueError(f"the classifier takes {n}-frame clips, got {gpos.shape[1]}")
        return self.run(clip_features(gpos, grot, skel, self.kind))

    def describe(self) -> dict:
        keys = ("accuracy", "chance_level", "chance_uniform", "val_clips", "clip_frames", "features", "classes",
                "training")
        out = {k: self.meta.get(k) for k in keys}
        out["path"] = str(self.path)
        return out


# --- training (torch) ------------------------------------------------------------------------------

def build_net(channels: int, classes: int, width: int = 96, emb: int = 32, dropout: float = 0.2):
    import torch  # training needs torch; running the classifier (StyleClassifier) does not
    from torch import nn

    class Net(nn.Module):
        def __init__(self):
            super().__init__()
            self.conv = nn.Sequential(
                nn.Conv1d(channels, width, 5, padding=2), nn.ReLU(), nn.Dropout(dropout),
                nn.Conv1d(width, width, 5, padding=2), nn.ReLU(), nn.Dropout(dropout),
                nn.Conv1d(width, emb, 3, padding=1), nn.ReLU())
            self.fc = nn.Linear(emb, classes)

        def forward(self, x):
            e = self.conv(x).mean(dim=2)  # pooled over time: the embedding
            return e, torch.softmax(self.fc(e), dim=-1)

        def logits(self, x):
            return self.fc(self.conv(x).mean(dim=2))

    return Net()


def take_features(data, takes, kind: str = "dynamic") -> dict:
    """{take: un-normalised classifier features (C, columns)} on the data's own skeleton. The
    transforms act column by column (and on neighbours), so a crop of these is the feature of
    the cropped clip."""
    out = {}
    for t in takes:
        a = data.take(t)
        out[int(t)] = FEATURES[kind](ft.style_features(a.gpos, a.grot, data.skel))
    return out


def clips_of(feats: dict, labels: dict, stride: int, width: int):
    xs, ys, ts = [], [], []
    for t, f in feats.items():
        for a in range(0, f.shape[1] - width + 1, stride):
            xs.append(f[:, a:a + width])
            ys.append(labels[t])
            ts.append(t)
    if not xs:
        return np.zeros((0, 0, width), np.float32), np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.stack(xs), np.asarray(ys, np.int64), np.asarray(ts, np.int64)


def export_onnx(net, channels: int, width: int, path: Path) -> bytes:
    import torch  # training needs torch; running the classifier (StyleClassifier) does not
    from torch.export import Dim

    logging.getLogger("torch.onnx").setLevel(logging.ERROR)
    net.eval()
    x = torch.randn(2, channels, width)
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        prog = torch.onnx.export(net, (x,), dynamo=True, opset_version=18, external_data=False,
                                 input_names=["features"], output_names=["embedding", "probs"],
                                 dynamic_shapes={"x": {0: Dim("batch", min=1, max=65536)}}, verbose=False,
                                 report=False)
    buf = io.BytesIO()
    prog.save(buf)
    data = buf.getvalue()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_bytes(data)
    return data


def train_classifier(data, out: Path, steps: int = 3000, batch: int = 128, seed: int = 0, lr: float = 2e-3,
                     command: str = "", log=print, val_stride: int = 20, kind: str = "dynamic") -> dict:
    """Train on the training split of `data` (an evaluation.data.EvalData), export, write the JSON."""
    import onnxruntime as ort  # slow to import; like torch, only training needs it here
    import torch  # training needs torch; running the classifier (StyleClassifier) does not
    import torch.nn.functional as F

    prep = data.prep
    W = CLIP_FRAMES - 1 - (1 if kind == "dynamic" else 0)  # input columns of a CLIP_FRAMES-frame clip
    usable = [i for i in range(prep.num_takes) if prep.take_augment[i] != "retime" and prep.take_length[i] >= CLIP_FRAMES]
    train_t = [i for i in usable if prep.take_split[i] == "train"]
    val_t = [i for i in usable if prep.take_split[i] == "val"]
    classes = sorted({data.style_of(i) for i in train_t})
    if len(classes) < 2:
        raise SystemExit(f"the classifier needs at least two styles with training takes, got {classes}")
    cidx = {c: k for k, c in enumerate(classes)}
    val_t = [i for i in val_t if data.style_of(i) in cidx]
    labels = {int(i): cidx[data.style_of(i)] for i in train_t + val_t}
    t0 = time.time()
    tr_feats = take_features(data, train_t, kind)
    va_feats = take_features(data, val_t, kind)
    mean, std = normalisation(list(tr_feats.values()))
    mean32, std32 = mean.astype(np.float32)[:, None], std.astype(np.float32)[:, None]
    C = next(iter(tr_feats.values())).shape[0]
    log(f"style classifier: {len(classes)} classes, {len(train_t)} training takes, {len(val_t)} validation takes, "
        f"features in {time.time() - t0:.1f} s")
    xv, yv, _ = clips_of(va_feats, labels, val_stride, W)
    xv = torch.from_numpy((xv - mean32) / std32) if len(xv) else None

    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    by_class = {k: [t for t in train_t if labels[int(t)] == k] for k in range(len(classes))}
    net = build_net(C, len(classes))
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-3)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=steps, pct_start=0.1)

    def sample():
        ks = rng.integers(len(classes), size=batch)
        xs = np.empty((batch, C, W), np.float32)
        for b, k in enumerate(ks):
            ts = by_class[int(k)]
            lens = np.array([tr_feats[t].shape[1] - W + 1 for t in ts], np.float64)
            t = ts[int(rng.choice(len(ts), p=lens / lens.sum()))]
            a = int(rng.integers(tr_feats[t].shape[1] - W + 1))
            xs[b] = tr_feats[t][:, a:a + W]
        x = (xs - mean32) / std32
        x += rng.normal(0.0, 0.05, x.shape).astype(np.float32)
        return torch.from_numpy(x), torch.from_numpy(ks.astype(np.int64))

    def val_acc():
        if xv is None:
            return float("nan")
        net.eval()
        with torch.no_grad():
            pred = net.logits(xv).argmax(-1).numpy()
        net.train()
        return float(np.mean(pred == yv))

    net.train()
    hist = []
    for step in range(1, steps + 1):
        x, y = sample()
        loss = F.cross_entropy(net.logits(x), y, label_smoothing=0.1)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        if step % 250 == 0 or step == steps:
            acc = val_acc()
            lv = float(loss.detach())
            hist.append({"step": step, "loss": round(lv, 4), "val_acc": round(acc, 4)})
            log(f"style classifier: step {step}/{steps} loss {lv:.3f} val acc {acc:.3f} "
                f"({time.time() - t0:.0f} s)")
    net.eval()
    with torch.no_grad():
        pred = net.logits(xv).argmax(-1).numpy() if xv is not None else np.zeros(0, np.int64)
    acc = float(np.mean(pred == yv)) if len(yv) else float("nan")
    counts = np.bincount(yv, minlength=len(classes)) if len(yv) else np.zeros(len(classes))
    chance = float(counts.max() / counts.sum()) if counts.sum() else float("nan")
    per_class = {c: (float(np.mean(pred[yv == k] == k)) if np.any(yv == k) else None) for k, c in enumerate(classes)}
    out = Path(out)
    onnx_bytes = export_onnx(net, C, W, out)
    # the exported graph must agree with torch
    sess = ort.InferenceSession(onnx_bytes, providers=["CPUExecutionProvider"])
    probe = xv[:64] if xv is not None else torch.randn(4, C, W)
    with torch.no_grad():
        e_t, p_t = net(probe)
    e_o, p_o = sess.run(["embedding", "probs"], {"features": probe.numpy()})
    err = max(float(np.abs(e_o - e_t.numpy()).max()), float(np.abs(p_o - p_t.numpy()).max()))
    if err > 1e-4:
        raise SystemExit(f"the exported classifier differs from torch by {err:.2e}")
    meta = {
        "format": FORMAT,
        "classes": classes,
        "joints": list(data.skel.names),
        "clip_frames": CLIP_FRAMES,
        "features": kind,
        "input": {"name": "features", "shape": ["batch", C, W],
                  "content": FEATURE_DOC[kind] + " of a clip of clip_frames frames, then (x - mean) / std per channel"},
        "outputs": {"embedding": "pooled features before the softmax layer (FMD)", "probs": "softmax over classes"},
        "embedding_dim": int(e_o.shape[1]),
        "normalisation": {"mean": [round(float(v), 6) for v in mean], "std": [round(float(v), 6) for v in std]},
        "accuracy": round(acc, 4),
        "chance_level": round(chance, 4),
        "chance_uniform": round(1.0 / len(classes), 4),
        "val_clips": int(len(yv)),
        "val_clip_stride": val_stride,
        "per_class_accuracy": {k: (None if v is None else round(v, 4)) for k, v in per_class.items()},
        "onnx_max_abs_diff_vs_torch": err,
        "training": {"command": command, "dataset": prep.meta.get("dataset"),
                     "data_fingerprint": prep.meta.get("fingerprint"), "steps": steps, "batch": batch, "seed": seed,
                     "train_takes": len(train_t), "val_takes": len(val_t),
                     "split": "training split only (originals + mirrored copies, no re-timed copies); "
                              "accuracy on validation takes (originals + mirrored), clips every "
                              f"{val_stride} frames", "history": hist,
                     "torch": torch.__version__, "seconds": round(time.time() - t0, 1)},
    }
    out.with_suffix(".json").write_text(json.dumps(meta, indent=1))
    log(f"style classifier: accuracy {acc:.3f} on {len(yv)} validation clips (chance {chance:.3f}, uniform "
        f"{1 / len(classes):.3f}); wrote {out} ({len(onnx_bytes) / 1e3:.0f} kB) and {out.with_suffix('.json')}")
    return meta


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rsmt_train.style_classifier", description=__doc__.split("\n")[0])
    ap.add_argument("--dataset", default="bandai")
    ap.add_argument("--data", type=Path, default=None)
    ap.add_argument("--cache", type=Path, default=None, help="preprocessing cache (default training/.cache)")
    ap.add_argument("--out", type=Path, default=DEFAULT_ONNX)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--features", choices=sorted(FEATURES), default="dynamic",
                    help="dynamic: motion only (default); full: the style-encoder columns as they are")
    a = ap.parse_args(argv)
    import torch  # training needs torch; running the classifier (StyleClassifier) does not

    torch.set_num_threads(a.threads)
    data_dir = a.data or default_data_dir()
    cache = a.cache or ROOT / "training" / ".cache"
    data = load_eval_data(a.dataset, data_dir, cache)
    cmd = ("python -m rsmt_train.style_classifier " + " ".join(argv if argv is not None else sys.argv[1:])).strip()
    train_classifier(data, a.out, a.steps, a.batch, a.seed, command=cmd, kind=a.features)
    return 0


if __name__ == "__main__":
    sys.exit(main())
