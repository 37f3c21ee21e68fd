"""Our weights in the official RSMT implementation's state-dict layout, and back (docs/official-weights.md).

The published code (yuyujunjun/RSMT-Realtime-Stylized-Motion-Transition) keeps its networks in three
modules: `TransitionNet_phase` (the sampler, which also holds the frozen manifold decoder under
`decoder.`), `StyleVAENet` (manifold encoder + decoder) and `DeepPhaseNet` (the periodic autoencoder under
`model.`). `official_state_dict` returns one state dict per module, with the official key names and
tensor shapes; `load_official_state_dict` is its inverse. Both describe the mapping with one table of
links, built from the model's own sizes, so only the `paper` config matches the official shapes exactly;
the other configs use the same names with their own sizes.

What has no official slot (our causal phase estimator, and the per-channel style std when it is not one
value per channel group) goes under the extra entry `rsmt_extra`, so that ours -> official -> ours is
exact. No code of the official repository is used here; the layout was read from it.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np
import torch

from . import features as ft
from .nets import Model

TRANSITION = "TransitionNet_phase"
STYLE_VAE = "StyleVAENet"
DEEP_PHASE = "DeepPhaseNet"
EXTRA = "rsmt_extra"
OFFICIAL_MODULES = (TRANSITION, STYLE_VAE, DEEP_PHASE)

# The official sampler builds its time-to-arrival tables with max_tta + 1 = 10 + 40 - 5 + 1 rows.
OFFICIAL_TTA_ROWS = 46

# Official keys that have no counterpart in our model: the optional initial-phase predictor of the
# sampler (a conv net over the warm-up LSTM inputs; we have a different, causal estimator instead).
INITIAL_STATE_PREDICTOR_KEYS = tuple(
    f"initial_state_predictor.{n}.{p}"
    for n in ("conv_layer.0", "conv_layer.3", "conv_layer.6", "mlp") for p in ("weight", "bias")
)

_BN_KEYS = ("weight", "bias", "running_mean", "running_var", "num_batches_tracked")

Sd = dict  # dict[str, torch.Tensor]


@dataclass
class _Link:
    """One official tensor: how to build it from our state dict, and how to write it back.

    `get(ours) -> tensor`; `put(ours, tensor)` writes into our (working) state dict, in place; None for
    official tensors we never read (dead or fixed ones). `required`: whether a strict load needs the key.
    """

    module: str
    key: str
    get: Callable[[Sd], torch.Tensor]
    put: Callable[[Sd, torch.Tensor], None] | None
    required: bool = True


class LoadResult(NamedTuple):
    missing_keys: list  # our state-dict keys that the official dicts did not provide (left as they were)
    unexpected_keys: list  # "module.key" of official tensors given but not used (dead, fixed, no counterpart)


# --- link builders ------------------------------------------------------------------------------------

def _copy(ours_key: str):
    def get(o):
        return o[ours_key]

    def put(o, t):
        o[ours_key] = t.reshape(o[ours_key].shape).to(o[ours_key].dtype)

    return get, put


def _scalar(ours_key: str):
    """PLU scalars: ours are 0-d, the official ones have shape (1,)."""
    def get(o):
        return o[ours_key].reshape(1)

    def put(o, t):
        o[ours_key] = t.reshape(()).to(o[ours_key].dtype)

    return get, put


def _moe(ours_key: str, experts: int):
    """Our single Linear(in, E*out): row block e is expert e. Official: weight (E, out, in), bias (E, out)."""
    def get(o):
        w = o[ours_key]
        return w.reshape((experts, w.shape[0] // experts) + tuple(w.shape[1:]))

    def put(o, t):
        o[ours_key] = t.reshape(o[ours_key].shape).to(o[ours_key].dtype)

    return get, put


def _linear_links(module, off_prefix, ours_prefix, out):
    for p in ("weight", "bias"):
        out.append(_Link(module, f"{off_prefix}.{p}", *_copy(f"{ours_prefix}.{p}")))


def _bn_links(module, off_prefix, ours_prefix, out):
    for p in _BN_KEYS:
        out.append(_Link(module, f"{off_prefix}.{p}", *_copy(f"{ours_prefix}.{p}")))


def _plu_encoder_links(module, off_prefix, ours_prefix, out):
    for i in (0, 1):
        _linear_links(module, f"{off_prefix}.layers.{i}", f"{ours_prefix}.l{i}", out)
    for i in (0, 1):
        for p in ("w", "c"):
            out.append(_Link(module, f"{off_prefix}.acts.{i}.{p}", *_scalar(f"{ours_prefix}.a{i}.{p}")))


def _film_links(module, adain_prefix, atn_prefix, ours_prefix, d, out):
    """Our FiLM block -> official AdaInNorm2D (affine2, affine3, affine4) + ATNBlock (f, g, h, k)."""
    _linear_links(module, f"{adain_prefix}.affine2", f"{ours_prefix}.ada0", out)
    _linear_links(module, f"{adain_prefix}.affine4", f"{ours_prefix}.ada1", out)
    # affine3 is built by the official AdaIN but never used in its forward: zeros, ignored on load
    out.append(_Link(module, f"{adain_prefix}.affine3.weight", lambda o: torch.zeros(d, d), None, required=False))
    out.append(_Link(module, f"{adain_prefix}.affine3.bias", lambda o: torch.zeros(d), None, required=False))
    for off, ours in (("f", "w_f"), ("g", "w_g"), ("h", "w_h"), ("k", "w_k")):
        _linear_links(module, f"{atn_prefix}.{off}", f"{ours_prefix}.{ours}", out)


def _decoder_links(module, model: Model, out):
    E = model.cfg.experts
    for i in (0, 2, 4):
        _linear_links(module, f"decoder.gate.{i}", f"manifold.decoder.gate.{i}", out)
    for off, ours in (("linears.0", "l1"), ("linears.1", "l2"), ("mlp", "l3")):
        for p in ("weight", "bias"):
            out.append(_Link(module, f"decoder.{off}.{p}", *_moe(f"manifold.decoder.{ours}.lin.{p}", E)))


def _style_stat_links(model: Model, out):
    """Our per-channel style normalisation (mean, std of 12(J-1) channels, channel c(J-1) + j-1 with
    c = pos xyz, vel xyz, rot 6D) <-> the official per-joint means (J, 3|3|6) and one std per group.
    The hip row (joint 0) is never used by the style path: zeros."""
    J = model.layout.joints
    Jm = J - 1
    groups = (("pos", 0, 3), ("vel", 3, 3), ("rot", 6, 6))
    key_mean, key_std = "sampler.style_encoder.mean", "sampler.style_encoder.std"

    for name, c0, n in groups:
        sl = slice(c0 * Jm, (c0 + n) * Jm)

        def get_mean(o, sl=sl, n=n):
            m = torch.zeros(J, n, dtype=o[key_mean].dtype)
            m[1:] = o[key_mean][sl].reshape(n, Jm).t()
            return m

        def put_mean(o, t, sl=sl, n=n):
            m = o[key_mean].clone()
            m[sl] = t.reshape(J, n)[1:].t().reshape(-1).to(m.dtype)
            o[key_mean] = m

        def get_std(o, sl=sl):
            s = o[key_std][sl]
            return s.mean().reshape(1) if not _constant(s) else s[:1].clone()

        def put_std(o, t, sl=sl):
            s = o[key_std].clone()
            s[sl] = t.reshape(()).to(s.dtype)
            o[key_std] = s

        out.append(_Link(TRANSITION, f"{name}_mean", get_mean, put_mean))
        out.append(_Link(TRANSITION, f"{name}_std", get_std, put_std))


def _constant(x: torch.Tensor) -> bool:
    return bool(torch.all(x == x.reshape(-1)[0])) if x.numel() else True


def _tta_table(rows: int, dim: int) -> torch.Tensor:
    """The sinusoid table our runtime feeds (features.tta_embedding), rows 0..rows-1."""
    return torch.from_numpy(np.stack([ft.tta_embedding(t, dim, rows) for t in range(rows)])).float()


def _pae_links(model: Model, out):
    pae = model.pae
    P, W = pae.P, pae.W
    m = DEEP_PHASE
    convs = (("conv1", "enc.0"), ("conv2", "enc.3"), ("deconv1", "dec.0"), ("deconv2", "dec.3"))
    for off, ours in convs:
        _linear_links(m, f"model.{off}", f"pae.{ours}", out)
    for off, ours in (("bn_conv1", "enc.1"), ("bn_conv2", "enc.4"), ("bn_deconv1", "dec.1")):
        _bn_links(m, f"model.{off}", f"pae.{ours}", out)

    # phase shift: the official code takes the diagonal of two Linear(W -> P), i.e. channel i uses row i
    # of parallel_fc0 (x) and parallel_fc1 (y): exactly our shift_x / shift_y rows and shift_bias columns.
    for axis, name in ((0, "x"), (1, "y")):
        out.append(_Link(m, f"model.parallel_fc{axis}.weight", *_copy(f"pae.shift_{name}")))

        def get_b(o, axis=axis):
            return o["pae.shift_bias"][:, axis].clone()

        def put_b(o, t, axis=axis):
            b = o["pae.shift_bias"].clone()
            b[:, axis] = t.to(b.dtype)
            o["pae.shift_bias"] = b

        out.append(_Link(m, f"model.parallel_fc{axis}.bias", get_b, put_b))

    for i in range(P):
        # the original per-channel Linear(W -> 2) list: dead in the official forward, filled with the
        # same numbers so that either code path computes our shift
        out.append(_Link(m, f"model.fc.{i}.weight",
                         lambda o, i=i: torch.stack([o["pae.shift_x"][i], o["pae.shift_y"][i]]), None, False))
        out.append(_Link(m, f"model.fc.{i}.bias", lambda o, i=i: o["pae.shift_bias"][i].clone(), None, False))
        # our BatchNorm1d(2P) over the flattened (P, 2) pairs == P BatchNorm1d(2), feature 2i + k <-> bn[i][k]
        for p in _BN_KEYS:
            if p == "num_batches_tracked":
                def get_n(o):
                    return o["pae.shift_bn.num_batches_tracked"].clone()

                def put_n(o, t, i=i):
                    if i == 0:
                        o["pae.shift_bn.num_batches_tracked"] = t.clone()

                out.append(_Link(m, f"model.bn.{i}.{p}", get_n, put_n))
                continue

            def get_bn(o, i=i, p=p):
                return o[f"pae.shift_bn.{p}"][2 * i: 2 * i + 2].clone()

            def put_bn(o, t, i=i, p=p):
                v = o[f"pae.shift_bn.{p}"].clone()
                v[2 * i: 2 * i + 2] = t.to(v.dtype)
                o[f"pae.shift_bn.{p}"] = v

            out.append(_Link(m, f"model.bn.{i}.{p}", get_bn, put_bn))

    # fixed tensors (nn.Parameters with requires_grad=False in the official code)
    out.append(_Link(m, "model.tpi", lambda o: torch.tensor([2.0 * math.pi], dtype=torch.float32), None, False))
    out.append(_Link(m, "model.args", *_copy("pae.tau"), required=False))

    # The official F is sum(freqs * power) / sum(power) / time_scale with time_scale = 1 / W, so emitting our
    # bin frequencies divided by W makes it compute our F (30k/61 Hz at 30 fps) instead of its default k/2 Hz.
    def get_f(o):
        return o["pae.freqs"] / W

    def put_f(o, t):
        if not torch.equal(t.to(o["pae.freqs"].dtype), o["pae.freqs"] / W):
            o["pae.freqs"] = (t.double() * W).to(o["pae.freqs"].dtype)

    out.append(_Link(m, "model.freqs", get_f, put_f, required=False))


def _links(model: Model, tta_rows: int = OFFICIAL_TTA_ROWS) -> list:
    cfg = model.cfg
    out: list = []
    T = TRANSITION
    # style encoder convs
    for off, i in (("conv_pre", 0), ("conv_pre2", 1), ("conv0", 2), ("conv1", 3)):
        _linear_links(T, f"film_generator.{off}", f"sampler.style_encoder.convs.{i}", out)
    # encoders
    for name in ("state_encoder", "offset_encoder", "target_encoder"):
        _plu_encoder_links(T, name, f"sampler.{name}", out)
    # E_sty: Linear + FiLM1
    _linear_links(T, "embedding_style.linears.0", "sampler.style_in", out)
    _film_links(T, "embedding_style.adains.0", "embedding_style.atns.0", "sampler.film1", cfg.style, out)
    # LSTM (same module type, same gate order i, f, g, o)
    for p in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
        out.append(_Link(T, f"LSTMCell.{p}", *_copy(f"sampler.lstm.{p}")))
    # head
    for off, ours in (("linears.0", "head0"), ("linears.1", "head1"), ("linears.2", "head2"), ("mlp", "head3")):
        _linear_links(T, f"phase_predictor.{off}", f"sampler.{ours}", out)
    _film_links(T, "phase_predictor.adains.0", "phase_predictor.atns.0", "sampler.film2", cfg.style, out)
    # the frozen manifold decoder the sampler runs with
    _decoder_links(T, model, out)
    # buffers: style normalisation and time-to-arrival tables
    _style_stat_links(model, out)
    out.append(_Link(T, "embedding.ttaEncoding", lambda o: _tta_table(tta_rows, cfg.enc), None, False))
    out.append(_Link(T, "embedding512.ttaEncoding", lambda o: _tta_table(tta_rows, cfg.style), None, False))

    # manifold VAE
    S = STYLE_VAE
    for i, j in ((0, 0), (1, 2), (2, 4)):
        _linear_links(S, f"embedding_encoder.linears.{i}", f"manifold.encoder.net.{j}", out)
    _linear_links(S, "embedding_encoder.mlp.encode", "manifold.encoder.net.6", out)
    _decoder_links(S, model, out)

    _pae_links(model, out)
    return out


def _our_state(model: Model) -> Sd:
    """Our state dict without the sampler's alias of the manifold decoder, detached, on the CPU."""
    alias = model.sampler.decoder is model.manifold.decoder
    return {k: v.detach().cpu().clone() for k, v in model.state_dict().items()
            if not (alias and k.startswith("sampler.decoder."))}


# --- public API ---------------------------------------------------------------------------------------

def official_state_dict(model: Model, *, tta_rows: int = OFFICIAL_TTA_ROWS, extras: bool = True) -> dict:
    """{official module name: state dict} holding `model`'s weights in the official layout.

    `tta_rows`: rows of the two time-to-arrival tables (the official sampler needs 46; a longer table needs
    the official `max_tta` raised to match). `extras`: also return `rsmt_extra` with what has no official
    slot (our phase estimator; the style std when it is not one value per channel group).
    """
    ours = _our_state(model)
    result: dict = {m: {} for m in OFFICIAL_MODULES}
    for link in _links(model, tta_rows):
        result[link.module][link.key] = link.get(ours).detach().clone().contiguous()
    std = ours["sampler.style_encoder.std"]
    Jm = model.layout.joints - 1
    exact_std = all(_constant(std[a * Jm:b * Jm]) for a, b in ((0, 3), (3, 6), (6, 12)))
    if not exact_std:
        warnings.warn("style std is not one value per channel group: the official pos/vel/rot_std hold the "
                      "group means" + ("; the exact values are in rsmt_extra" if extras else ""))
    if extras:
        extra = {k: v for k, v in ours.items() if k.startswith("phase_estimator.")}
        if not exact_std:
            extra["sampler.style_encoder.std"] = std
        result[EXTRA] = extra
    return result


def load_official_state_dict(model: Model, sd: dict, strict: bool = True) -> LoadResult:
    """Load official-layout weights (`official_state_dict`'s output, or the state dicts of the published
    modules; a module object is also accepted) into `model`. Returns (missing_keys, unexpected_keys).

    Modules absent from `sd` are skipped. When both the sampler and the VAE hold the manifold decoder, the
    sampler's copy is used (it is the one the sampler ran with). `strict`: every needed key of each given
    module must be present with the expected shape (dead and fixed official tensors are never needed).
    """
    sd = {m: (v.state_dict() if isinstance(v, torch.nn.Module) else v) for m, v in sd.items()}
    ours = _our_state(model)
    links = _links(model)
    given_modules = [m for m in OFFICIAL_MODULES if m in sd]
    used: set = set()
    touched: set = set()

    # the sampler's decoder wins over the VAE's: apply the VAE first
    order = [STYLE_VAE, DEEP_PHASE, TRANSITION]
    for module in order:
        if module not in sd:
            continue
        osd = sd[module]
        for link in (l for l in links if l.module == module):
            if link.key not in osd:
                if strict and link.required:
                    raise KeyError(f"{module}: missing {link.key!r}")
                continue
            if link.put is None:
                continue  # dead or fixed official tensor: not read
            t = osd[link.key]
            shape = tuple(link.get(ours).shape)
            if tuple(t.shape) != shape:
                raise ValueError(f"{module}.{link.key}: shape {tuple(t.shape)}, expected {shape}")
            before = dict(ours)
            link.put(ours, t.detach().cpu())
            touched.update(k for k in ours if ours[k] is not before[k])
            used.add((module, link.key))
    for k, v in sd.get(EXTRA, {}).items():
        if k not in ours:
            raise KeyError(f"{EXTRA}: {k!r} is not a key of this model")
        ours[k] = v.detach().cpu().reshape(ours[k].shape).to(ours[k].dtype)
        touched.add(k)

    state = dict(ours)
    if model.sampler.decoder is model.manifold.decoder:
        for k, v in ours.items():
            if k.startswith("manifold.decoder."):
                state["sampler." + k[len("manifold."):]] = v
    model.load_state_dict(state, strict=True)

    derived = {"pae.dft.cos", "pae.dft.sin", "pae.tau", "pae.freqs"}  # fixed, filled if given
    missing = sorted(k for k in ours if k not in touched and k not in derived)
    unexpected = sorted(f"{m}.{k}" for m in given_modules for k in sd[m]
                        if (m, k) not in used)
    return LoadResult(missing, unexpected)
