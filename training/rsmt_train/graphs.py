"""The model's ONNX graphs (docs/bundle.md §4): torch wrappers with the graphs' exact inputs and
outputs, the export, f16 storage, and the same wrappers run in torch (`TorchRunner`).

Graphs are exported with the dynamo exporter at opset 18, one file each, with a symbolic batch
named `batch` (and `frames` for the style clip). Opset 17 breaks the LSTMCell export, and
`external_data=False` keeps each graph one self-contained blob.
"""
from __future__ import annotations

import io
import logging
import warnings

import numpy as np
import onnx
import torch
from onnx import helper, numpy_helper
from torch.export import Dim

from .bundle import GRAPH_IO
from .nets import Model

logging.getLogger("torch.onnx").setLevel(logging.ERROR)

OPSET = 18


# --- graph wrappers (the exact I/O of docs/bundle.md §4) --------------------------------------

class StyleGraph(torch.nn.Module):
    def __init__(self, model: Model):
        super().__init__()
        self.sampler = model.sampler

    def forward(self, clip):
        return self.sampler.encode_style(clip)


class TargetGraph(torch.nn.Module):
    def __init__(self, model: Model):
        super().__init__()
        self.sampler = model.sampler

    def forward(self, target):
        return self.sampler.encode_target(target)


class StepGraph(torch.nn.Module):
    def __init__(self, model: Model):
        super().__init__()
        self.sampler = model.sampler

    def forward(self, pos, vel, rot, phase, h, c, target_pos, target_rot, target_latent, tta_enc, tta_style, noise,
                film1_gamma, film1_beta, film1_keys, film1_values, film2_gamma, film2_beta, film2_keys,
                film2_values):
        out = self.sampler.step(pos, vel, rot, phase, h, c, target_pos, target_rot, target_latent, tta_enc,
                                tta_style, noise, film1_gamma, film1_beta, film1_keys, film1_values, film2_gamma,
                                film2_beta, film2_keys, film2_values)
        return out[:6]


class PhaseGraph(torch.nn.Module):
    def __init__(self, model: Model):
        super().__init__()
        self.est = model.phase_estimator

    def forward(self, context):
        return self.est(context)


class PaeGraph(torch.nn.Module):
    def __init__(self, model: Model):
        super().__init__()
        self.pae = model.pae

    def forward(self, window):
        return self.pae.phase_vector(window)


def example_inputs(model: Model, batch: int = 2, style_frames: int = 40):
    """Random example inputs per graph, in docs/bundle.md order."""
    L, c = model.layout, model.cfg
    g = torch.Generator().manual_seed(1)

    def r(*s):
        return torch.randn(*s, generator=g)

    with torch.no_grad():
        clip = r(batch, L.style_channels, style_frames + 8)
        caches = model.sampler.encode_style(clip)
    step = (r(batch, 3 * L.pos_joints), r(batch, 3 * L.pos_joints), r(batch, 6 * L.joints), r(batch, 2 * c.phase),
            r(batch, c.hidden), r(batch, c.hidden), r(batch, 3 * L.pos_joints), r(batch, 6 * L.joints),
            r(batch, c.enc), r(batch, c.enc), r(batch, c.style), r(batch, 2 * c.enc)) + tuple(caches)
    return {
        "style": (clip,),
        "target": (r(batch, L.state),),
        "step": step,
        "phase": (r(batch, 9, L.pae_channels),),
        "pae": (r(batch, L.pae_channels, c.pae_window),),
    }


WRAPPERS = {"style": StyleGraph, "target": TargetGraph, "step": StepGraph, "phase": PhaseGraph, "pae": PaeGraph}


def export_graph(model: Model, name: str) -> bytes:
    """One graph as ONNX bytes (opset 18, symbolic batch)."""
    wrapper = WRAPPERS[name](model).eval()
    args = example_inputs(model)[name]
    ins, outs = map(list, GRAPH_IO[name])
    batch = Dim("batch", min=1, max=4096)
    dyn = {n: {0: batch} for n in ins}
    if name == "style":
        dyn["clip"] = {0: batch, 2: Dim("frames", min=9, max=4096)}
    if name == "step":
        sf = Dim("style_frames", min=1, max=4096)
        for n in ("film1_keys", "film1_values", "film2_keys", "film2_values"):
            dyn[n] = {0: batch, 1: sf}
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        prog = torch.onnx.export(wrapper, args, dynamo=True, opset_version=OPSET, external_data=False,
                                 input_names=ins, output_names=outs, dynamic_shapes={k: dyn[k] for k in ins},
                                 verbose=False, report=False)
    buf = io.BytesIO()
    prog.save(buf)
    return name_initializers(buf.getvalue(), model)


TRANSPOSED = "__T"  # initializer-name suffix: the tensor is the named parameter transposed


def name_initializers(onnx_bytes: bytes, model: Model) -> bytes:
    """Give the initializers that dynamo renamed (transposed weights become `t_3`, reshaped buffers
    `unsqueeze_1`) the name of the parameter they hold, with TRANSPOSED appended when transposed,
    so that training can restore a model from a bundle (`train --init-from`; the manifold encoder is
    training-only and in no graph, so it is the one part a bundle cannot restore). A tensor is named
    only when exactly one parameter holds those values; the graph computes the same either way."""
    m = onnx.load_from_string(onnx_bytes)
    g = m.graph
    state, seen = {}, set()
    for k, v in model.state_dict(keep_vars=True).items():  # a shared module's tensors once
        if v.is_floating_point() and v.data_ptr() not in seen:
            seen.add(v.data_ptr())
            state[k] = v.detach().cpu().numpy()
    taken = {i.name for i in g.initializer}
    rename = {}
    for init in g.initializer:
        if init.name in state:
            continue
        arr = numpy_helper.to_array(init)
        if arr.dtype != np.float32 or arr.size < 2:
            continue
        hits = []
        for k, v in state.items():
            if v.size != arr.size:
                continue
            if arr.shape == v.shape and np.array_equal(arr, v):
                hits.append(k)
            elif v.ndim == 2 and arr.shape == v.T.shape and np.array_equal(arr, v.T):
                hits.append(k + TRANSPOSED)
            elif v.ndim != 2 and arr.shape != v.shape and np.array_equal(arr.reshape(-1), v.reshape(-1)):
                hits.append(k)  # a reshaped buffer (e.g. a per-channel mean unsqueezed to (1, C, 1))
        if len(hits) == 1 and hits[0] not in taken:
            rename[init.name] = hits[0]
            taken.add(hits[0])
    if not rename:
        return onnx_bytes
    for init in g.initializer:
        init.name = rename.get(init.name, init.name)
    for node in g.node:
        for i, x in enumerate(node.input):
            if x in rename:
                node.input[i] = rename[x]
    onnx.checker.check_model(m)
    return m.SerializeToString()


def to_f16_storage(onnx_bytes: bytes) -> bytes:
    """f32 initializers of 16 elements or more -> f16 initializers each followed by a Cast to f32
    (`f16` precision, docs/bundle.md §4): half the bytes, the same f32 arithmetic."""
    m = onnx.load_from_string(onnx_bytes)
    g = m.graph
    new_inits, casts = [], []
    for init in g.initializer:
        if init.data_type == onnx.TensorProto.FLOAT and np.prod(init.dims) >= 16:
            arr = numpy_helper.to_array(init).astype(np.float16)
            half = numpy_helper.from_array(arr, init.name + "__f16")
            new_inits.append(half)
            casts.append(helper.make_node("Cast", [half.name], [init.name], to=onnx.TensorProto.FLOAT,
                                          name=init.name + "__cast"))
        else:
            new_inits.append(init)
    del g.initializer[:]
    g.initializer.extend(new_inits)
    nodes = list(g.node)
    del g.node[:]
    g.node.extend(casts + nodes)
    onnx.checker.check_model(m)
    return m.SerializeToString()


F16_GRAPHS = ("style", "target", "step", "phase")  # the offline `pae` graph stays f32 (its DFT needs it)


def round_weights_f16(model: Model):
    """Round every weight the f16 export stores to f16 (the reference the f16 bundle is held to)."""
    with torch.no_grad():
        for name, p in list(model.named_parameters()) + list(model.named_buffers()):
            if p.dtype == torch.float32 and p.numel() >= 16 and not name.startswith("pae."):
                p.copy_(p.half().float())
    return model


def export_all(model: Model, f16: bool) -> dict:
    graphs = {}
    for name in ("style", "target", "step", "phase", "pae"):
        data = export_graph(model, name)
        graphs[name] = to_f16_storage(data) if f16 and name in F16_GRAPHS else data
    return graphs


class TorchRunner:
    """The Runner interface of rollout.py over the PyTorch model (float32, like the graphs)."""

    def __init__(self, model):
        self.model = model.eval()
        self.wrappers = {n: w(model).eval() for n, w in WRAPPERS.items()}

    def run(self, graph: str, feeds: dict) -> dict:
        ins, outs = GRAPH_IO[graph]
        args = [torch.from_numpy(np.ascontiguousarray(feeds[n], dtype=np.float32)) for n in ins]
        with torch.no_grad():
            res = self.wrappers[graph](*args)
        if isinstance(res, torch.Tensor):
            res = (res,)
        return {n: r.numpy() for n, r in zip(outs, res)}
