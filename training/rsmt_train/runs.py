"""A training run directory and the loop every stage shares (torch).

RUNDIR holds `config.json` (the model config and skeleton layout, fixed for the run), `data.json`
(the data the run was trained on), per stage `<stage>.pt` (model and optimiser state, step, loss
history, `done`) and `<stage>_loss.png`, `labels.npz` (the `label` stage) and `log.jsonl` (one
record per logged step). A stage starts from its own checkpoint (resume), else the latest earlier
stage's weights; `--init-from` copies weights from a bundle, `--phase-from` the phase networks and
labels of another run.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import time
from pathlib import Path

import numpy as np
import onnx
import torch
from onnx import numpy_helper
from tqdm import tqdm

from .bundle import read_bundle
from .config import ADAM_BETAS, GRAD_CLIP, ModelConfig, StageConfig
from .constants import FPS, MODEL_PER_METRE
from .graphs import TRANSPOSED, round_weights_f16
from .layout import Layout
from .nets import Model
from .train_data import TrainData

STAGES = ("phase", "label", "phase-estimator", "manifold", "sampler")
WEIGHT_STAGES = tuple(s for s in STAGES if s != "label")  # the stages that train (and checkpoint) weights


class Run:
    def __init__(self, path: Path, cfg: ModelConfig, layout: Layout):
        self.path, self.cfg, self.layout = path, cfg, layout
        path.mkdir(parents=True, exist_ok=True)
        meta = path / "config.json"
        if meta.exists():
            saved = json.loads(meta.read_text())
            if saved["config"] != cfg.to_dict():
                raise SystemExit(f"{path} was trained with another config; use a new --run directory")
        else:
            meta.write_text(json.dumps({"config": cfg.to_dict(), "layout": [layout.joints, layout.pos_joints]},
                                       indent=1))

    def ckpt(self, stage):
        return self.path / f"{stage}.pt"

    def latest_model_state(self, stage):
        """The weights a stage starts from: its own checkpoint, else the latest earlier stage's."""
        i = WEIGHT_STAGES.index(stage)
        for s in reversed(WEIGHT_STAGES[: i + 1]):
            if self.ckpt(s).exists():
                return torch.load(self.ckpt(s), map_location="cpu", weights_only=False), s
        return None, None

    def record_data(self, dataset: str, data_dir: Path, heldout: str, data: TrainData):
        """data.json: what `export` and `speed` reload the run's data from."""
        (self.path / "data.json").write_text(json.dumps({
            "dataset": dataset, "data": str(data_dir), "files": int(len(set(data.prep.take_source))),
            "heldout": heldout, "fingerprint": data.prep.meta.get("fingerprint", ""),
            "skeleton": data.skel.to_manifest(MODEL_PER_METRE), "styles": list(data.prep.styles)}, indent=1))

    def log(self, rec: dict):
        with open(self.path / "log.jsonl", "a") as f:
            f.write(json.dumps(rec) + "\n")


def load_run_model(run_dir: Path, f16: bool = False) -> Model:
    """The run's model with its latest weights, in eval mode (f16: rounded as the f16 export stores them)."""
    meta = json.loads((Path(run_dir) / "config.json").read_text())
    cfg = ModelConfig.from_dict(meta["config"])
    model = Model(Layout(*meta["layout"]), cfg, FPS)
    for s in reversed(WEIGHT_STAGES):
        ck = Path(run_dir) / f"{s}.pt"
        if ck.exists():
            model.load_state_dict(torch.load(ck, map_location="cpu", weights_only=False)["model"])
            break
    model.eval()
    if f16:
        round_weights_f16(model)
    return model


def init_from_bundle(model: Model, bundle_path: Path) -> int:
    """Copy every ONNX initializer of a bundle whose name is a model parameter (shape-matched).

    The phase autoencoder is never read back: its exported convolutions carry their batch norms
    folded in under the same names, so copying them would apply each norm twice. A run that needs
    the PAE keeps `phase.pt` (or retrains the phase stage, a few minutes)."""
    b = read_bundle(bundle_path)
    # graph initializer prefix -> model key prefix (graphs.name_initializers names by model key)
    prefixes = {"sampler.": "sampler.", "est.": "phase_estimator.", "phase_estimator.": "phase_estimator.",
                "manifold.": "manifold."}
    state = model.state_dict()
    n = 0
    for data in b.graphs.values():
        m = onnx.load_from_string(data)
        for init in m.graph.initializer:
            name = init.name[:-5] if init.name.endswith("__f16") else init.name
            transposed = name.endswith(TRANSPOSED)
            name = name[:-len(TRANSPOSED)] if transposed else name
            for src, dst in prefixes.items():
                if name.startswith(src):
                    key = dst + name[len(src):]
                    if key in state:
                        arr = torch.from_numpy(numpy_helper.to_array(init).astype(np.float32).copy())
                        if transposed:
                            arr = arr.T
                        elif arr.shape != state[key].shape and arr.numel() == state[key].numel() \
                                and state[key].dim() != 2:
                            arr = arr.reshape(state[key].shape)  # an unsqueezed buffer
                        if arr.shape == state[key].shape:
                            state[key].copy_(arr)
                            n += 1
    model.load_state_dict(state)
    return n


def adopt_manifold(model: Model, ckpt: Path) -> int:
    """Replace the manifold (VAE) weights with a checkpoint's (e.g. another run's manifold.pt, a
    longer-trained decoder); the sampler then continues against the new decoder."""
    src = torch.load(ckpt, map_location="cpu", weights_only=False)["model"]
    state = model.state_dict()
    keys = [k for k in src if k.startswith("manifold.")]
    if not keys:
        raise SystemExit(f"{ckpt} holds no manifold weights")
    for k in keys:
        if k not in state or state[k].shape != src[k].shape:
            raise SystemExit(f"{ckpt}: {k} does not fit this config's manifold")
        state[k].copy_(src[k])
    model.load_state_dict(state)
    return len(keys)


def share_phase(model: Model, run: Run, other: Path) -> int:
    """Copy the phase autoencoder and phase estimator weights, and the labels, of another run."""
    ck = other / "phase-estimator.pt"
    if not ck.exists() or not (other / "labels.npz").exists():
        raise SystemExit(f"{other} has no finished phase-estimator stage and labels")
    src = torch.load(ck, map_location="cpu", weights_only=False)["model"]
    state = model.state_dict()
    keys = [k for k in src if k.startswith(("pae.", "phase_estimator."))]
    for k in keys:
        if k not in state or state[k].shape != src[k].shape:
            raise SystemExit(f"{other}: {k} does not fit this config's phase networks")
        state[k].copy_(src[k])
    model.load_state_dict(state)
    if not (run.path / "labels.npz").exists():
        shutil.copyfile(other / "labels.npz", run.path / "labels.npz")
    return len(keys)


def plot_losses(run: Run, stage: str, history: list):
    try:  # matplotlib is optional: without it there is no plot
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    if not history:
        return
    steps = [h["step"] for h in history]
    fig, ax = plt.subplots(figsize=(7, 4))
    for key in history[-1]:
        if key in ("step", "time", "lr"):
            continue
        ax.plot(steps, [h.get(key, np.nan) for h in history], label=key)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_title(f"{stage} losses ({run.cfg.name})")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(run.path / f"{stage.replace('-', '_')}_loss.png", dpi=110)
    plt.close(fig)


class Trainer:
    """The shared loop: resume, step, log, checkpoint by wall time, plot."""

    def __init__(self, run: Run, stage: str, model: Model, params, hp: StageConfig, checkpoint_every: float):
        self.run, self.stage, self.model, self.hp = run, stage, model, hp
        self.checkpoint_every = checkpoint_every
        self.params = [p for p in params if p.requires_grad]
        self.opt = torch.optim.Adam(self.params, lr=hp.lr, betas=ADAM_BETAS, amsgrad=True,
                                    weight_decay=hp.weight_decay)
        self.step = 0
        self.history = []
        ck = run.ckpt(stage)
        if ck.exists():
            st = torch.load(ck, map_location="cpu", weights_only=False)
            model.load_state_dict(st["model"])
            if "opt" in st and not st.get("done"):
                self.opt.load_state_dict(st["opt"])
            self.step, self.history = st["step"], st["history"]
            print(f"{stage}: resumed at step {self.step} from {ck}")

    def save(self, done=False):
        tmp = self.run.ckpt(self.stage).with_suffix(".tmp")
        torch.save({"model": self.model.state_dict(), "opt": self.opt.state_dict(), "step": self.step,
                    "history": self.history, "done": done, "config": self.run.cfg.to_dict()}, tmp)
        os.replace(tmp, self.run.ckpt(self.stage))

    def fit(self, step_fn, val_fn=None):
        """Steps to `hp.steps`: step_fn(step) -> losses ("loss" the total), val_fn() -> validation losses."""
        steps = self.hp.steps
        last_ck = time.time()
        t0 = time.time()
        acc = {}
        bar = tqdm(total=steps, initial=self.step, desc=self.stage, disable=not sys.stderr.isatty())
        # SIGTERM/SIGINT end the run cleanly after the current step, with a checkpoint.
        stop = []
        handler = lambda *_: stop.append(True)  # noqa: E731
        old = {sig: signal.signal(sig, handler) for sig in (signal.SIGTERM, signal.SIGINT)}
        while self.step < steps and not stop:
            for gr in self.opt.param_groups:
                gr["lr"] = self.hp.lr_at(self.step)
            self.model.train()
            losses = step_fn(self.step)
            total = losses["loss"]
            self.opt.zero_grad(set_to_none=True)
            total.backward()
            torch.nn.utils.clip_grad_norm_(self.params, GRAD_CLIP)
            self.opt.step()
            self.step += 1
            for k, v in losses.items():
                acc.setdefault(k, []).append(float(v.detach()))
            bar.update(1)
            if self.step % self.hp.log_every == 0 or self.step == steps:
                rec = {"step": self.step, "time": round(time.time() - t0, 1)}
                rec.update({k: float(np.mean(v)) for k, v in acc.items()})
                if val_fn is not None:
                    self.model.eval()
                    with torch.no_grad():
                        rec.update({f"val_{k}": float(v) for k, v in val_fn().items()})
                acc = {}
                self.history.append(rec)
                self.run.log({"stage": self.stage, **rec})
                bar.set_postfix(loss=f"{rec['loss']:.4g}")
                if not sys.stderr.isatty():
                    print(json.dumps({"stage": self.stage, **rec}), flush=True)
            if time.time() - last_ck > self.checkpoint_every:
                self.save()
                plot_losses(self.run, self.stage, self.history)
                last_ck = time.time()
        bar.close()
        for sig, h in old.items():
            signal.signal(sig, h)
        if stop:
            self.save()
            plot_losses(self.run, self.stage, self.history)
            print(f"{self.stage}: stopped at step {self.step}, checkpoint written", flush=True)
            return self.history
        self.save(done=True)
        plot_losses(self.run, self.stage, self.history)
        return self.history
