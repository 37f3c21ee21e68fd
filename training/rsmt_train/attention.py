"""The FiLM blocks' style attention for training roll-outs (torch): the read of `nets.attend`,
with the style caches' gradients summed once per roll-out instead of once per frame.

A roll-out reads the same keys and values (N, T', d) at every frame. Autograd would build a
(N, T', d) outer product per frame for each and add it into their gradient; here each frame's
backward keeps only its (N, T') and (N, d) factors on a tape, and the caches' gradients are one
batched product over the frames when autograd reaches the caches, after every frame
(training/RESULTS.md, "Training speed"). The products use the row-vector layout
(N, 1, d) x (N, d, T'), which the CPU BLAS runs several times faster than (N, T', d) x (N, d, 1).
Under autocast the caches are cast to its dtype once per roll-out, not once per frame; the
softmax and the tape stay f32.
"""
from __future__ import annotations

import math

import torch


class AttentionTape:
    """One FiLM block's style caches in one roll-out: `caches(keys, values)` once, then
    `read(q, keys, values)` per frame with the tensors it returned."""

    def __init__(self):
        self.parts = []  # per frame: logit grads (N, T'), scaled query (N, d), weights (N, T'), output grad (N, d)

    def caches(self, keys, values):
        dev = keys.device.type
        dtype = torch.get_autocast_dtype(dev) if torch.is_autocast_enabled(dev) else keys.dtype
        return _Caches.apply(keys, values, self, dtype)

    def read(self, q, keys, values):
        return _Read.apply(q, keys, values, self)


class _Read(torch.autograd.Function):
    """softmax(keys · q / sqrt(d)) · values, (N, d) in q's dtype: products in the caches' dtype,
    the rest in it or f32, whichever is wider."""

    @staticmethod
    def forward(ctx, q, keys, values, tape):
        s = 1.0 / math.sqrt(q.shape[-1])
        wide = torch.promote_types(keys.dtype, torch.float32)
        with torch.autocast(keys.device.type, enabled=False):
            logits = torch.bmm(q.to(keys.dtype).unsqueeze(1), keys.transpose(1, 2)).squeeze(1)
            a = torch.softmax(logits.to(wide) * s, dim=-1)
            o = torch.bmm(a.to(values.dtype).unsqueeze(1), values).squeeze(1)
        ctx.save_for_backward(q, a, keys, values)
        ctx.tape, ctx.scale = tape, s
        return o.to(q.dtype)

    @staticmethod
    def backward(ctx, g_o):
        q, a, keys, values = ctx.saved_tensors
        g_a = torch.bmm(g_o.to(values.dtype).unsqueeze(1), values.transpose(1, 2)).squeeze(1).to(a.dtype)
        g_l = a * (g_a - (a * g_a).sum(-1, keepdim=True))
        ctx.tape.parts.append((g_l, q.to(a.dtype) * ctx.scale, a, g_o.to(a.dtype)))
        g_q = torch.bmm(g_l.to(keys.dtype).unsqueeze(1), keys).squeeze(1) * ctx.scale
        return g_q.to(q.dtype), None, None, None


class _Caches(torch.autograd.Function):
    """(keys, values) in `dtype`. Its backward, which autograd runs after every frame's, makes
    their gradients from the tape: the sums over frames of g_l ⊗ q·s and a ⊗ g_o."""

    @staticmethod
    def forward(ctx, keys, values, tape, dtype):
        ctx.tape = tape
        ctx.set_materialize_grads(False)
        return keys.to(dtype).view_as(keys), values.to(dtype).view_as(values)

    @staticmethod
    def backward(ctx, g_keys, g_values):
        parts, ctx.tape.parts = ctx.tape.parts, []
        if not parts:
            return g_keys, g_values, None, None
        g_l, q, a, g_o = (torch.stack(x, dim=-1) for x in zip(*parts))  # (N, T' or d, frames)
        dk = torch.bmm(g_l, q.transpose(1, 2))
        dv = torch.bmm(a, g_o.transpose(1, 2))
        dk = dk if g_keys is None else dk + g_keys
        dv = dv if g_values is None else dv + g_values
        return dk, dv, None, None
