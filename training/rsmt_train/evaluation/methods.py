"""What produces the frames of a window: the baselines (`interp`, `hold`), the Rust runtime
through the `rsmt` Python binding (`run_rsmt`), and the reference loop batched over characters
(`--backend reference`)."""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np

from .. import features as ft
from .. import geometry as g
from .. import metrics as mt
from ..bundle import read_bundle
from ..constants import CONTEXT, EPS32, ROOT
from ..post import secondary_axis
from ..rollout import ModelInfo, OrtRunner
from ..skeleton import Skeleton
from .data import CondData
from .protocol import BUILTIN


# --- progress -------------------------------------------------------------------------------------

class Progress:
    """tqdm on a terminal, else a line every `every` seconds."""

    def __init__(self, total: int, desc: str, every: float = 10.0, stream=None):
        self.total, self.desc, self.every, self.n = int(total), desc, every, 0
        self.stream = stream or sys.stderr
        self.t0 = self.last = time.time()
        self.bar = None
        if self.stream.isatty():
            try:
                from tqdm import tqdm  # optional (the `train` extra): a progress bar on a terminal

                self.bar = tqdm(total=self.total, desc=desc, unit="step", file=self.stream)
            except ImportError:
                pass

    def update(self, k: int = 1):
        self.n += k
        if self.bar is not None:
            self.bar.update(k)
            return
        now = time.time()
        if now - self.last >= self.every:
            self.last = now
            pct = 100.0 * self.n / max(1, self.total)
            print(f"evaluate: {self.desc}: {self.n}/{self.total} ({pct:.0f}%), {now - self.t0:.0f} s",
                  file=self.stream, flush=True)

    def close(self):
        if self.bar is not None:
            self.bar.close()
        else:
            print(f"evaluate: {self.desc}: {self.n}/{self.total} in {time.time() - self.t0:.1f} s",
                  file=self.stream, flush=True)


# --- baselines ----------------------------------------------------------------------------------------------

def interp_method(cd: CondData, skel: Skeleton):
    """Linear hips and slerped local rotations from the last context frame to the target:
    frame k of N (k = 1 .. N) at t = k / N, so the last frame is the target."""
    N = cd.frames
    t = np.arange(1, N + 1) / N  # (N,)
    B, J = cd.ctx_local.shape[:2]
    hip = cd.ctx_hip[:, None] + t[None, :, None] * (cd.target_hip - cd.ctx_hip)[:, None]
    qa = np.broadcast_to(cd.ctx_local[:, None], (B, N, J, 4))
    qb = np.broadcast_to(cd.target_local[:, None], (B, N, J, 4))
    q = g.quat_slerp(qa, qb, np.broadcast_to(t[None, :, None], (B, N, J)))
    return skel.fk(hip, q)


def hold_method(cd: CondData, skel: Skeleton):
    """The last context frame, repeated."""
    N = cd.frames
    gpos, grot = skel.fk(cd.ctx_hip, cd.ctx_local)
    return np.repeat(gpos[:, None], N, axis=1), np.repeat(grot[:, None], N, axis=1)


# --- the runtime driver ---------------------------------------------------------------------------------------

@dataclass
class Job:
    """One transition for the runtime: a character created from `history` (pushed frames), style
    clip `style` (a key of the clip dict), `frames` model frames to `target`."""

    history: np.ndarray  # (10, P)
    target: np.ndarray  # (P,)
    target_prev: np.ndarray  # (P,)
    frames: int
    style: object
    seed: int = 0
    noise_scale: float = 0.0
    phase: np.ndarray | None = None  # initial phase override (rsmt_set_phase)


def binding_available() -> tuple:
    """(True, '') when the `rsmt` Python binding and its library load, else (False, why)."""
    try:
        _import_binding()
        return True, ""
    except Exception as e:  # noqa: BLE001
        return False, f"{type(e).__name__}: {e}"


def _import_binding():
    try:
        import rsmt  # optional: only the runtime backend needs the binding (and the built library)
    except ImportError:
        p = ROOT / "bindings" / "python"
        if (p / "rsmt" / "__init__.py").exists() and str(p) not in sys.path:
            sys.path.insert(0, str(p))
        import rsmt  # the repository's copy of the binding

    for name in ("Model", "Style", "Character", "step_batch"):
        if not hasattr(rsmt, name):
            raise ImportError(f"the rsmt binding has no {name}")
    lib = rsmt.library()  # loads the cdylib ($RSMT_LIB, target/release, target/debug)
    for sym in ("rsmt_create_character", "rsmt_set_target", "rsmt_set_phase", "rsmt_step_batch", "rsmt_create_style"):
        if not hasattr(lib, sym):
            raise ImportError(f"{rsmt.library_path()} has no {sym} (an older build?)")
    return rsmt


def run_rsmt(bundle_path, jobs: list, clips: dict, fps: float, batch: int = 512, backend: str = "rsmt",
             progress: bool = True) -> list:
    """Run every job; returns the generated poses (frames, P) per job, in job order.

    backend "rsmt": the Rust runtime through the `rsmt` binding, characters stepped together with
    `step_batch` (grouped by frames and style length so a batch arrives together).
    backend "reference": the loop of rsmt_train.rollout.ReferenceCharacter vectorised over
    characters, graphs in onnxruntime (for cross-checks and for machines without the library)."""
    if backend == "reference":
        return _run_reference(bundle_path, jobs, clips, progress, batch)
    if backend != "rsmt":
        raise ValueError(f"unknown backend {backend!r}")
    rsmt = _import_binding()
    model = rsmt.Model.load(str(bundle_path))
    styles = {}

    def style_for(key):
        if key not in styles:
            if key[0] == BUILTIN:
                styles[key] = model.builtin_style(key[1])
            else:
                styles[key] = model.create_style(np.ascontiguousarray(clips[key], dtype=np.float32), fps)
        return styles[key]

    def style_len(key):
        return -1 if key[0] == BUILTIN else len(clips[key])

    order = sorted(range(len(jobs)), key=lambda i: (jobs[i].frames, style_len(jobs[i].style)))
    out = [None] * len(jobs)
    bar = Progress(sum(j.frames for j in jobs), "runtime steps") if progress else None
    try:
        for lo in range(0, len(order), batch):
            idx = order[lo:lo + batch]
            chars = []
            try:
                for i in idx:
                    j = jobs[i]
                    ch = rsmt.Character(model, history=np.ascontiguousarray(j.history, dtype=np.float32),
                                        seed=int(j.seed), noise_scale=float(j.noise_scale), style=style_for(j.style))
                    chars.append(ch)
                    if j.phase is not None:
                        ch.set_phase(np.ascontiguousarray(j.phase, dtype=np.float32))
                    ch.set_target(np.ascontiguousarray(j.target, dtype=np.float32), seconds=j.frames / fps,
                                  target_prev=np.ascontiguousarray(j.target_prev, dtype=np.float32))
                n_max = max(jobs[i].frames for i in idx)
                P = len(jobs[idx[0]].target)
                res = np.empty((len(idx), n_max, P), np.float32)
                buf = np.zeros((len(idx), chars[0].pose_floats), np.float32)
                for k in range(n_max):
                    poses, _flags = rsmt.step_batch(chars, out=buf)
                    res[:, k] = poses[:, :P]
                    if bar:
                        bar.update(sum(1 for i in idx if k < jobs[i].frames))
                for r, i in enumerate(idx):
                    out[i] = res[r, :jobs[i].frames].copy()
            finally:
                for ch in chars:
                    ch.close()
    finally:
        for st in styles.values():
            st.close()
        model.close()
        if bar:
            bar.close()
    return out


def _run_reference(bundle_path, jobs, clips, progress=True, batch=512):
    """The reference loop (rsmt_train.rollout.ReferenceCharacter) vectorised over characters:
    the same graphs in onnxruntime, the same features and post-processing, batched. Jobs are
    grouped by frames and style length; ε = N(0, (std·noise_scale)²) from numpy's RNG seeded
    with the job's seed (the runtime draws from its own ChaCha stream)."""
    b = read_bundle(bundle_path)
    info = ModelInfo(b.manifest)
    runner = OrtRunner(b)
    caches = {}
    for key in {j.style for j in jobs}:
        gpos, grot = ft.pose_to_global(clips[key], info.skel, info.scale)
        caches[key] = runner.run("style", {"clip": ft.style_features(gpos, grot, info.skel)[None]})
    groups = {}
    for i, j in enumerate(jobs):
        groups.setdefault((j.frames, caches[j.style]["film1_keys"].shape[1]), []).append(i)
    out = [None] * len(jobs)
    bar = Progress(sum(j.frames for j in jobs), "reference steps") if progress else None
    for idx in groups.values():
        for lo in range(0, len(idx), batch):
            part = idx[lo:lo + batch]
            res = _reference_group(runner, info, [jobs[i] for i in part], caches, bar)
            for i, r in zip(part, res):
                out[i] = r
    if bar:
        bar.close()
    return out


def _post_batch(p, r6, skel: Skeleton):
    """rsmt_train.post.postprocess over a batch: p (B, 3Jp), r6 (B, 6J) -> X (B, J, 3), q (B, J, 4)."""
    B, J = p.shape[0], skel.num_joints
    q = g.sixd_to_quat(r6.reshape(B, J, 6))
    X = np.zeros((B, J, 3))
    X[:, list(skel.pos_joints)] = p.reshape(B, -1, 3)
    predicted = set(skel.pos_joints)
    for j in range(1, J):
        if j not in predicted:
            X[:, j] = X[:, skel.parents[j]] + g.quat_apply(q[:, skel.parents[j]], skel.offsets[j])
    lengths = skel.bone_lengths()
    for j in range(1, J):
        pj = skel.parents[j]
        d = X[:, j] - X[:, pj]
        n = np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), EPS32)
        X[:, j] = X[:, pj] + d / n * lengths[j]
    for j in skel.ik_joints:
        k = skel.children(j)[0]
        d = g.normalize(X[:, k] - X[:, j])
        o = np.broadcast_to(g.normalize(skel.offsets[k]), d.shape)
        a = secondary_axis(skel.offsets[k])
        swing = g.quat_between(o, d)
        t = g.quat_apply(swing, np.broadcast_to(a, d.shape))
        sv = g.quat_apply(q[:, j], np.broadcast_to(a, d.shape))
        sv = sv - np.sum(sv * d, axis=-1, keepdims=True) * d
        q[:, j] = g.normalize(g.quat_mul(g.quat_between(t, sv), swing))
    return skel.fk_from_global(X[:, 0], q), q


def _reference_group(runner, info, jobs, caches, bar):
    skel, scale, d, nz = info.skel, info.scale, info.dims, info.noise
    B, L = len(jobs), jobs[0].frames
    style = {k: np.concatenate([caches[j.style][k] for j in jobs]) for k in caches[jobs[0].style]}
    hist = np.stack([j.history for j in jobs]).astype(np.float64)
    gpos, grot = ft.pose_to_global(hist, skel, scale)  # (B, 10, J, ·)
    yaw, centre = mt.window_frame(gpos[:, -1], skel.facing)

    def canon(gp, gr):
        c = mt.to_window_frame(gp, yaw, centre)
        qy = np.broadcast_to(yaw.reshape((B,) + (1,) * (gr.ndim - 2) + (4,)), gr.shape)
        return ft.pos_rot_features(c, g.quat_mul(qy, gr), skel)

    p, r6 = canon(gpos, grot)
    tg = np.stack([np.stack([j.target_prev, j.target]) for j in jobs]).astype(np.float64)
    tp, tr6 = canon(*ft.pose_to_global(tg, skel, scale))
    s_t = ft.state_features(tp[:, 1], tp[:, 0], tr6[:, 1])
    latent = runner.run("target", {"target": s_t})["target_latent"]
    ctx = np.stack([ft.pae_features(gp, skel) for gp in gpos])
    phase = runner.run("phase", {"context": ctx})["phase"].astype(np.float64)
    for i, j in enumerate(jobs):
        if j.phase is not None:
            phase[i] = np.asarray(j.phase, np.float64).reshape(-1)
    eps = np.stack([np.random.default_rng(j.seed).normal(0.0, nz["std"] * j.noise_scale, 2 * d["enc"])
                    for j in jobs])
    H = d["hidden"]
    h, c = np.zeros((B, H)), np.zeros((B, H))
    fixed = {"target_pos": tp[:, 1], "target_rot": tr6[:, 1], "target_latent": latent, **style}

    def step(pos, vel, rot, ph, h, c, tau):
        lam = ft.noise_lambda(tau, nz["t_zero"], nz["t_period"])
        feeds = {"pos": pos, "vel": vel, "rot": rot, "phase": ph, "h": h, "c": c,
                 "tta_enc": np.broadcast_to(ft.tta_embedding(tau, d["enc"], d["tta_max"]), (B, d["enc"])),
                 "tta_style": np.broadcast_to(ft.tta_embedding(tau, d["style"], d["tta_max"]), (B, d["style"])),
                 "noise": lam * eps, **fixed}
        return runner.run("step", feeds)

    for t in range(1, CONTEXT - 1):
        o = step(p[:, t], p[:, t] - p[:, t - 1], r6[:, t], phase, h, c, L + (CONTEXT - 1) - t)
        h, c = o["h_next"], o["c_next"]
    pos, vel, rot = p[:, -1], p[:, -1] - p[:, -2], r6[:, -1]
    poses = np.empty((B, L, hist.shape[-1]), np.float32)
    inv = g.quat_inv(yaw)
    for k in range(L):
        o = step(pos, vel, rot, phase, h, c, L - k)
        pos, vel, rot = (o[n].astype(np.float64) for n in ("pos_next", "vel_next", "rot_next"))
        phase = o["phase_next"].astype(np.float64)
        h, c = o["h_next"], o["c_next"]
        X, q = _post_batch(pos, rot, skel)
        Xw = g.quat_apply(np.broadcast_to(inv[:, None], X.shape[:-1] + (4,)), X) + centre[:, None]
        qw = g.quat_mul(np.broadcast_to(inv[:, None], q.shape), q)
        poses[:, k] = ft.global_to_pose(Xw, qw, skel, scale)
        if bar:
            bar.update(B)
    return list(poses)
