"""A training run directory and the loop every stage shares (torch).

RUNDIR holds `config.json` (the model config and skeleton layout, fixed for the run), `data.json`
(the data the run was trained on), per stage `<stage>.pt` (model and optimiser state, step, loss
history, `done`) and `<stage>_loss.png`, `labels.npz` (the `label` stage) and `log.jsonl` (one
record per logged step). A stage starts from its own checkpoint (resume), else the latest earlier
stage's weights; `--init-from` copies weights from a bundle, `--phase-from` the phase networks and
labels of another run, `--resume-from` a stage's checkpoint from elsewhere.

A checkpoint is one file, or with `--checkpoint-mib M` the same bytes split into files of at most
M MiB: `<stage>.pt.parts` (JSON: the part names, their total size and SHA-256) names
`<stage>.pt.<tag>.<k>`; `load_checkpoint` reads either. Processes of a torchrun run hold the same
weights; rank 0 writes them, so a checkpoint does not depend on how many processes wrote it.
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import signal
import sys
import time
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import onnx
import torch
from onnx import numpy_helper
from tqdm import tqdm

from . import parallel
from .bundle import read_bundle
from .config import ADAM_BETAS, GRAD_CLIP, ModelConfig, StageConfig
from .constants import FPS, MODEL_PER_METRE
from .graphs import TRANSPOSED, round_weights_f16
from .layout import Layout
from .nets import Model
from .parallel import Procs
from .train_data import TrainData

STAGES = ("phase", "label", "phase-estimator", "manifold", "sampler")
WEIGHT_STAGES = tuple(s for s in STAGES if s != "label")  # the stages that train (and checkpoint) weights
MIB = 1 << 20


# --- checkpoint files -----------------------------------------------------------------------------

def _index(path: Path) -> Path:
    return path.with_name(path.name + ".parts")


def checkpoint_exists(path: Path) -> bool:
    return Path(path).exists() or _index(Path(path)).exists()


def save_checkpoint(state: dict, path: Path, part_mib: float = 0):
    """`state` as `path`, or (part_mib > 0) as parts of at most that many MiB named by
    `path.parts`. Written atomically: the new file or index replaces the old in one rename, then
    what the old one used is removed."""
    path = Path(path)
    idx = _index(path)
    if part_mib <= 0:
        tmp = path.with_name(path.name + ".tmp")
        torch.save(state, tmp)
        os.replace(tmp, path)
        _remove_parts(idx)
        return
    buf = io.BytesIO()
    torch.save(state, buf)
    data = buf.getbuffer()
    size = max(1, int(part_mib * MIB))
    tag = f"{time.time_ns():x}"
    names = []
    for k, a in enumerate(range(0, len(data), size)):
        names.append(f"{path.name}.{tag}.{k}")
        (path.parent / names[-1]).write_bytes(data[a:a + size])
    old = _part_names(idx)
    tmp = idx.with_name(idx.name + ".tmp")
    tmp.write_text(json.dumps({"parts": names, "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}))
    os.replace(tmp, idx)
    for n in old:
        (path.parent / n).unlink(missing_ok=True)
    path.unlink(missing_ok=True)


def _part_names(idx: Path) -> list:
    return json.loads(idx.read_text())["parts"] if idx.exists() else []


def _remove_parts(idx: Path):
    for n in _part_names(idx):
        (idx.parent / n).unlink(missing_ok=True)
    idx.unlink(missing_ok=True)


def load_checkpoint(path: Path) -> dict:
    """A checkpoint written by `save_checkpoint` (or `torch.save`), on the CPU. `path` may name
    the checkpoint or its `.parts` index."""
    path = Path(path)
    if path.name.endswith(".parts"):
        path = path.with_name(path.name[:-len(".parts")])
    idx = _index(path)
    if not idx.exists():
        return torch.load(path, map_location="cpu", weights_only=False)
    meta = json.loads(idx.read_text())
    data = b"".join((path.parent / n).read_bytes() for n in meta["parts"])
    if len(data) != meta["bytes"] or hashlib.sha256(data).hexdigest() != meta["sha256"]:
        raise SystemExit(f"{idx}: the parts do not add up to the checkpoint it names")
    return torch.load(io.BytesIO(data), map_location="cpu", weights_only=False)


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
            if checkpoint_exists(self.ckpt(s)):
                return load_checkpoint(self.ckpt(s)), s
        return None, None

    def record_data(self, dataset: str, data_dir: Path, heldout: str, data: TrainData, pack: Path | None = None):
        """data.json: what `export` and `speed` reload the run's data from (`pack`: the data pack,
        rsmt_train.pack, it was trained from)."""
        (self.path / "data.json").write_text(json.dumps({
            "dataset": dataset, "data": str(data_dir), "files": int(len(set(data.prep.take_source))),
            "heldout": heldout, "fingerprint": data.prep.meta.get("fingerprint", ""),
            "skeleton": data.skel.to_manifest(MODEL_PER_METRE), "styles": list(data.prep.styles),
            **({"pack": str(Path(pack).resolve())} if pack else {})}, indent=1))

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
        if checkpoint_exists(ck):
            model.load_state_dict(load_checkpoint(ck)["model"])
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
    src = load_checkpoint(ckpt)["model"]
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
    if not checkpoint_exists(ck) or not (other / "labels.npz").exists():
        raise SystemExit(f"{other} has no finished phase-estimator stage and labels")
    src = load_checkpoint(ck)["model"]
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
        if key in ("step", "time", "cpu", "lr"):
            continue
        ax.plot(steps, [h.get(key, np.nan) for h in history], label=key)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_title(f"{stage} losses ({run.cfg.name})")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(run.path / f"{stage.replace('-', '_')}_loss.png", dpi=110)
    plt.close(fig)


@dataclass
class Loop:
    """How a stage's loop runs, whatever it trains (the command line's settings)."""

    checkpoint_every: float = 180.0  # seconds between checkpoints
    procs: Procs = field(default_factory=Procs)
    streams: int = 1  # window streams per process (parallel.py): sub-batches of batch / streams
    precision: str = "fp32"  # the forward pass: "fp32", "bf16" (autocast) or "auto" (parallel.resolve_precision)
    deadline: float | None = None  # time.time() after which the stage stops with a checkpoint
    part_mib: float = 0  # checkpoints as parts of at most this many MiB (0: one file)
    resume_from: Path | None = None  # a checkpoint to resume when the run has none of this stage's


class _Forward(torch.nn.Module):
    """The trained module under DistributedDataParallel, whose forward is the stage's step."""

    def __init__(self, module: torch.nn.Module):
        super().__init__()
        self.module = module

    def forward(self, step_fn, step, stream):
        return step_fn(step, stream)


class Trainer:
    """The shared loop: resume, step, log, checkpoint by wall time, plot; over this process's
    window streams and, under torchrun, DistributedDataParallel."""

    def __init__(self, run: Run, stage: str, model: Model, module: torch.nn.Module, hp: StageConfig, seed: int,
                 loop: Loop = Loop()):
        """`module`: the trained part of `model` (its parameters that require grad are trained);
        `seed` (the run's plus the stage's) seeds the streams."""
        self.run, self.stage, self.model, self.hp, self.loop = run, stage, model, hp, loop
        self.procs = loop.procs
        if hp.batch % loop.streams:
            raise SystemExit(f"{stage}: --batch {hp.batch} does not split into {loop.streams} streams")
        self.batch = hp.batch // loop.streams  # windows per stream
        self.streams = parallel.streams(self.procs, loop.streams, seed)
        self.precision = parallel.resolve_precision(loop.precision, self.procs.device, hp.bf16)
        self.params = [p for p in module.parameters() if p.requires_grad]
        self.opt = torch.optim.Adam(self.params, lr=hp.lr, betas=ADAM_BETAS, amsgrad=True,
                                    weight_decay=hp.weight_decay)
        self.step = 0
        self.history = []
        ck = run.ckpt(stage)
        if not checkpoint_exists(ck) and loop.resume_from is not None:
            ck = Path(loop.resume_from)
        if checkpoint_exists(ck):
            st = load_checkpoint(ck)
            model.load_state_dict(st["model"])
            if "opt" in st and not st.get("done"):
                self.opt.load_state_dict(st["opt"])
            self.step, self.history = st["step"], st["history"]
            self.say(f"{stage}: resumed at step {self.step} from {ck}")
        self.forward = _Forward(module)
        if self.procs.world > 1:
            dev = self.procs.device
            self.forward = torch.nn.parallel.DistributedDataParallel(
                self.forward, device_ids=[dev.index] if dev.type == "cuda" else None)

    def say(self, text: str):
        if self.procs.main:
            print(text, flush=True)

    def save(self, done=False):
        if not self.procs.main:
            return
        save_checkpoint({"model": self.model.state_dict(), "opt": self.opt.state_dict(), "step": self.step,
                         "history": self.history, "done": done, "config": self.run.cfg.to_dict()},
                        self.run.ckpt(self.stage), self.loop.part_mib)
        plot_losses(self.run, self.stage, self.history)

    def train_step(self, step_fn) -> dict:
        """One optimiser step over this process's streams: each stream's loss / streams, backward
        (gradients averaged over the processes on the last), clip, Adam. Returns the losses,
        averaged over the streams, as detached tensors."""
        for gr in self.opt.param_groups:
            gr["lr"] = self.hp.lr_at(self.step)
        self.model.train()
        self.opt.zero_grad(set_to_none=True)
        terms = {}
        K = len(self.streams)
        for k, stream in enumerate(self.streams):
            sync = k == K - 1 or self.procs.world == 1
            stream.start(self.step)
            with (nullcontext() if sync else self.forward.no_sync()):
                with parallel.autocast(self.procs.device, self.precision):
                    losses = self.forward(step_fn, self.step, stream)
                (losses["loss"] / K).backward()
            for name, v in losses.items():
                terms[name] = terms.get(name, 0) + v.detach().float() / K
        torch.nn.utils.clip_grad_norm_(self.params, GRAD_CLIP)
        self.opt.step()
        self.step += 1
        return terms

    def fit(self, step_fn, val_fn=None):
        """Steps to `hp.steps`. step_fn(step, stream) -> the losses of the stream's sub-batch of
        `self.batch` windows ("loss" the total); val_fn() -> validation losses (rank 0 only)."""
        steps, procs = self.hp.steps, self.procs
        last_ck = time.time()
        t0, c0 = time.time(), time.process_time()
        acc = {}
        self.say(f"{self.stage}: {procs.world} process(es) x {len(self.streams)} stream(s) x {self.batch} windows, "
                 f"{procs.device}, {self.precision}")
        bar = tqdm(total=steps, initial=self.step, desc=self.stage, disable=not (sys.stderr.isatty() and procs.main))
        # SIGTERM/SIGINT (or the deadline) end the run cleanly after the current step, with a checkpoint.
        stop = []
        handler = lambda *_: stop.append(True)  # noqa: E731
        old = {sig: signal.signal(sig, handler) for sig in (signal.SIGTERM, signal.SIGINT)}
        stopped = False
        while self.step < steps:
            late = self.loop.deadline is not None and time.time() > self.loop.deadline
            if procs.any(bool(stop) or late):
                stopped = True
                break
            for k, v in self.train_step(step_fn).items():
                acc.setdefault(k, []).append(v)
            bar.update(1)
            if self.step % self.hp.log_every == 0 or self.step == steps:
                rec = {"step": self.step, "time": round(time.time() - t0, 1)}
                # cpu: this process's CPU seconds since the start, summed over the processes
                rec.update(procs.mean({"cpu": (time.process_time() - c0) * procs.world,
                                       **{k: float(torch.stack(v).mean()) for k, v in acc.items()}}))
                rec["cpu"] = round(rec["cpu"], 1)
                acc = {}
                if procs.main:
                    if val_fn is not None:
                        self.model.eval()
                        with torch.no_grad():
                            rec.update({f"val_{k}": float(v) for k, v in val_fn().items()})
                    self.history.append(rec)
                    self.run.log({"stage": self.stage, **rec})
                    bar.set_postfix(loss=f"{rec['loss']:.4g}")
                    if not sys.stderr.isatty():
                        print(json.dumps({"stage": self.stage, **rec}), flush=True)
            if time.time() - last_ck > self.loop.checkpoint_every:
                self.save()
                last_ck = time.time()
        bar.close()
        for sig, h in old.items():
            signal.signal(sig, h)
        self.save(done=not stopped)
        if stopped:
            self.say(f"{self.stage}: stopped at step {self.step}, checkpoint written")
        return self.history
