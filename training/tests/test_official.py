"""Our weights in the official implementation's layout (rsmt_train.official, docs/official-weights.md).

The expected shapes, key counts and parameter totals are those of the published modules at commit eb8a513
(read from src/Net/*.py and src/Module/*.py; totals as printed by the instantiated modules).
The official forward passes below are re-derived from the reference (§3-5), in the official key names, so
that a swapped pair of same-shaped tensors would be caught.
"""
import math

import pytest

pytestmark = pytest.mark.train

T_NET, VAE, PAE = "TransitionNet_phase", "StyleVAENet", "DeepPhaseNet"

PAPER_SHAPES = {
    T_NET: {
        "decoder.linears.0.weight": (8, 512, 263), "decoder.linears.0.bias": (8, 512),
        "decoder.linears.1.weight": (8, 512, 544), "decoder.mlp.weight": (8, 180, 512), "decoder.mlp.bias": (8, 180),
        "decoder.gate.0.weight": (128, 52), "decoder.gate.4.weight": (8, 128),
        "LSTMCell.weight_ih": (4096, 1024), "LSTMCell.weight_hh": (4096, 1024), "LSTMCell.bias_ih": (4096,),
        "LSTMCell.bias_hh": (4096,),
        "film_generator.conv_pre.weight": (512, 264, 1), "film_generator.conv_pre2.weight": (512, 512, 3),
        "film_generator.conv0.weight": (512, 512, 3), "film_generator.conv1.weight": (512, 512, 5),
        "state_encoder.layers.0.weight": (512, 222), "state_encoder.layers.1.weight": (256, 512),
        "target_encoder.layers.0.weight": (512, 222), "offset_encoder.layers.0.weight": (512, 180),
        "state_encoder.acts.0.w": (1,), "offset_encoder.acts.1.c": (1,),
        "embedding_style.linears.0.weight": (512, 256),
        "embedding_style.adains.0.affine2.weight": (512, 512), "embedding_style.adains.0.affine3.weight": (512, 512),
        "embedding_style.adains.0.affine4.weight": (1024, 512), "embedding_style.adains.0.affine4.bias": (1024,),
        "embedding_style.atns.0.f.weight": (512, 512), "embedding_style.atns.0.k.bias": (512,),
        "phase_predictor.linears.0.weight": (1024, 1556), "phase_predictor.linears.1.weight": (512, 1024),
        "phase_predictor.linears.2.weight": (512, 512), "phase_predictor.mlp.weight": (81, 512),
        "phase_predictor.atns.0.g.weight": (512, 512),
        "pos_mean": (23, 3), "vel_mean": (23, 3), "rot_mean": (23, 6), "pos_std": (1,), "rot_std": (1,),
        "embedding.ttaEncoding": (46, 256), "embedding512.ttaEncoding": (46, 512),
    },
    VAE: {
        "embedding_encoder.linears.0.weight": (512, 444), "embedding_encoder.linears.2.weight": (512, 512),
        "embedding_encoder.mlp.encode.weight": (64, 512), "decoder.linears.0.weight": (8, 512, 263),
        "decoder.mlp.bias": (8, 180),
    },
    PAE: {
        "model.conv1.weight": (23, 69, 61), "model.conv2.weight": (10, 23, 61), "model.deconv1.weight": (23, 10, 61),
        "model.deconv2.weight": (69, 23, 61), "model.bn_conv1.running_var": (23,), "model.bn_conv2.weight": (10,),
        "model.parallel_fc0.weight": (10, 61), "model.parallel_fc1.bias": (10,), "model.fc.9.weight": (2, 61),
        "model.bn.9.running_mean": (2,), "model.bn.0.num_batches_tracked": (), "model.tpi": (1,),
        "model.args": (61,), "model.freqs": (30,),
    },
}
# keys per published module (TransitionNet_phase: 102 less the 8 of the initial-phase predictor we lack)
PAPER_KEYS = {T_NET: 94, VAE: 20, PAE: 100}
# nn.Parameters per published module (33,486,371 in all, less the predictor's 10,519,582)
PAPER_PARAMS = {T_NET: 33_486_371 - 10_519_582, VAE: 4_862_696, PAE: 224_523}
BUFFER_MARKS = ("running_mean", "running_var", "num_batches_tracked", "ttaEncoding")
T_NET_BUFFERS = {"pos_mean", "vel_mean", "rot_mean", "pos_std", "vel_std", "rot_std"}


def _model(cfg_name="paper", seed=0, group_std=True):
    import torch

    from rsmt_train.config import get_config
    from rsmt_train.layout import Layout
    from rsmt_train.nets import Model

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    m = Model(Layout(23, 14), get_config(cfg_name))
    g = torch.Generator().manual_seed(seed + 100)
    with torch.no_grad():
        se = m.sampler.style_encoder
        se.mean.copy_(torch.randn(se.mean.shape, generator=g))
        std = torch.rand(se.std.shape, generator=g) + 0.5
        if group_std:
            Jm = 22
            for a, b in ((0, 3), (3, 6), (6, 12)):
                std[a * Jm: b * Jm] = std[a * Jm]
        se.std.copy_(std)
        for bn in (m.pae.enc[1], m.pae.enc[4], m.pae.dec[1], m.pae.shift_bn):
            bn.weight.copy_(1 + 0.2 * torch.randn(bn.weight.shape, generator=g))
            bn.bias.copy_(0.1 * torch.randn(bn.bias.shape, generator=g))
            bn.running_mean.copy_(0.1 * torch.randn(bn.running_mean.shape, generator=g))
            bn.running_var.copy_(1 + 0.2 * torch.rand(bn.running_var.shape, generator=g))
            bn.num_batches_tracked.fill_(11)
        for name, p in m.named_parameters():
            if name.endswith(".w") or name.endswith(".c"):
                p.add_(0.05 * torch.randn((), generator=g))
    return m.eval()


@pytest.fixture(scope="module")
def paper():
    from rsmt_train.official import official_state_dict

    m = _model("paper")
    return m, official_state_dict(m)


def _same_state(a, b):
    import torch

    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys()
    return [k for k in sa if not (sa[k].shape == sb[k].shape and torch.equal(sa[k], sb[k]))]


def test_paper_shapes_keys_and_totals_equal_the_official_modules(paper):
    _, sd = paper
    for module, shapes in PAPER_SHAPES.items():
        for key, shape in shapes.items():
            assert tuple(sd[module][key].shape) == shape, (module, key)
    for module, n in PAPER_KEYS.items():
        assert len(sd[module]) == n, module
        params = sum(v.numel() for k, v in sd[module].items()
                     if not any(b in k for b in BUFFER_MARKS) and not (module == T_NET and k in T_NET_BUFFERS))
        assert params == PAPER_PARAMS[module], module
    # the decoder is in both the sampler's and the VAE's dict, identical
    dec = [k for k in sd[T_NET] if k.startswith("decoder.")]
    assert len(dec) == 12 and all((sd[T_NET][k] == sd[VAE][k]).all() for k in dec)
    # affine3 is unused by the official AdaIN: emitted as zeros
    assert not sd[T_NET]["phase_predictor.adains.0.affine3.weight"].any()
    assert set(sd["rsmt_extra"]) == {f"phase_estimator.net.{i}.{p}" for i in (0, 2, 4) for p in ("weight", "bias")}


@pytest.mark.parametrize("cfg_name", ["paper", "compact", "tiny"])
def test_round_trip_is_exact(cfg_name):
    from rsmt_train.official import load_official_state_dict, official_state_dict

    a, b = _model(cfg_name, seed=1), _model(cfg_name, seed=2)
    assert _same_state(a, b)  # they start different
    res = load_official_state_dict(b, official_state_dict(a))
    assert _same_state(a, b) == []
    assert res.missing_keys == []
    assert all(k.split(".")[1] in ("embedding", "embedding512") or ".affine3." in k or ".fc." in k
               or k.endswith("model.tpi") for k in res.unexpected_keys), res.unexpected_keys


def test_round_trip_with_a_per_channel_style_std_goes_through_the_extras():
    from rsmt_train.official import load_official_state_dict, official_state_dict

    a, b = _model("tiny", seed=3, group_std=False), _model("tiny", seed=4)
    with pytest.warns(UserWarning, match="style std"):
        sd = official_state_dict(a)
    assert "sampler.style_encoder.std" in sd["rsmt_extra"]
    load_official_state_dict(b, sd)
    assert _same_state(a, b) == []


def test_loading_the_official_modules_alone_leaves_only_the_phase_estimator(paper):
    import torch

    from rsmt_train.official import INITIAL_STATE_PREDICTOR_KEYS, load_official_state_dict

    m, sd = paper
    only = {k: v for k, v in sd.items() if k != "rsmt_extra"}
    b = _model("paper", seed=5)
    res = load_official_state_dict(b, only)
    assert res.missing_keys == sorted(sd["rsmt_extra"])
    diff = _same_state(m, b)
    assert diff and all(k.startswith("phase_estimator.") for k in diff)
    # the style normalisation comes back from the official per-joint means and per-group stds
    assert torch.equal(m.sampler.style_encoder.mean, b.sampler.style_encoder.mean)
    assert torch.equal(m.sampler.style_encoder.std, b.sampler.style_encoder.std)
    # a published sampler also holds its initial-phase predictor: read past, reported as unexpected
    full = dict(sd[T_NET], **{k: torch.zeros(1) for k in INITIAL_STATE_PREDICTOR_KEYS})
    res = load_official_state_dict(b, {T_NET: full})
    assert {f"{T_NET}.{k}" for k in INITIAL_STATE_PREDICTOR_KEYS} <= set(res.unexpected_keys)
    with pytest.raises(KeyError):
        load_official_state_dict(b, {T_NET: {k: v for k, v in sd[T_NET].items() if k != "LSTMCell.weight_ih"}})
    bad = dict(sd[VAE], **{"decoder.mlp.bias": torch.zeros(8, 181)})
    with pytest.raises(ValueError):
        load_official_state_dict(b, {VAE: bad})


def test_moe_weight_blending_equals_our_output_blending(paper):
    import torch

    m, sd = paper
    dec = m.manifold.decoder
    g = torch.Generator().manual_seed(7)
    N = 6
    w = torch.softmax(3 * torch.randn(N, 8, generator=g), dim=-1)
    for ours, off in ((dec.l1, "linears.0"), (dec.l2, "linears.1"), (dec.l3, "mlp")):
        W, b = sd[T_NET][f"decoder.{off}.weight"], sd[T_NET][f"decoder.{off}.bias"]  # (8, out, in), (8, out)
        x = torch.randn(N, W.shape[2], generator=g)
        blended_w = torch.einsum("ne,eoi->noi", w, W)  # one weight matrix per sample
        blended_b = w @ b
        y_official = torch.einsum("noi,ni->no", blended_w, x) + blended_b
        with torch.no_grad():
            y_ours = ours(x, w)
        torch.testing.assert_close(y_ours, y_official, rtol=1e-5, atol=1e-5)


def test_decoder_and_vae_encoder_in_official_order(paper):
    import torch
    import torch.nn.functional as F

    m, sd = paper
    t, v = sd[T_NET], sd[VAE]
    g = torch.Generator().manual_seed(8)
    N = 5
    phase, z, cond = torch.randn(N, 20, generator=g), torch.randn(N, 32, generator=g), torch.randn(N, 231, generator=g)

    def lin(d, k, x):
        return F.linear(x, d[f"{k}.weight"], d[f"{k}.bias"])

    def moe(k, x, w):
        return torch.einsum("ne,eoi,ni->no", w, t[f"decoder.{k}.weight"], x) + w @ t[f"decoder.{k}.bias"]

    gate_in = torch.cat([phase, z], -1)
    hg = F.elu(lin(t, "decoder.gate.2", F.elu(lin(t, "decoder.gate.0", gate_in))))
    w = torch.softmax(lin(t, "decoder.gate.4", hg), -1)
    y = F.elu(moe("linears.0", torch.cat([cond, z], -1), w))
    y = F.elu(moe("linears.1", torch.cat([y, z], -1), w))
    y = moe("mlp", y, w)
    x = torch.randn(N, 444, generator=g)
    e = x
    for i in range(3):
        e = F.elu(lin(v, f"embedding_encoder.linears.{i}", e))
    e = lin(v, "embedding_encoder.mlp.encode", e)
    with torch.no_grad():
        torch.testing.assert_close(m.manifold.decoder(phase, z, cond), y, rtol=1e-5, atol=1e-5)
        mu, logvar = m.manifold.encoder(x)
    torch.testing.assert_close(torch.cat([mu, logvar], -1), e, rtol=1e-5, atol=1e-5)


def test_style_encoder_and_film_in_official_order(paper):
    import torch
    import torch.nn.functional as F

    m, sd = paper
    t = sd[T_NET]
    s = m.sampler
    g = torch.Generator().manual_seed(9)
    N, J = 2, 23
    clip = torch.randn(N, 264, 30, generator=g) * 2
    # official normalisation: per-joint means (joint 0 dropped), one std per group; channel c*22 + j-1
    mean = torch.cat([t["pos_mean"][1:], t["vel_mean"][1:], t["rot_mean"][1:]], -1).t().reshape(-1)
    std = torch.cat([t[f"{n}_std"].expand(k * (J - 1)) for n, k in (("pos", 3), ("vel", 3), ("rot", 6))])
    x = (clip - mean[None, :, None]) / std[None, :, None]
    for name in ("conv_pre", "conv_pre2", "conv0", "conv1"):
        x = F.relu(F.conv1d(x, t[f"film_generator.{name}.weight"], t[f"film_generator.{name}.bias"]))
    k = x.transpose(1, 2)  # (N, T', 512)

    def lin(key, v):
        return F.linear(v, t[f"{key}.weight"], t[f"{key}.bias"])

    def ln(v):
        return F.layer_norm(v, v.shape[-1:], eps=1e-5)

    def film(prefix, adain, atn, x):
        gb = lin(f"{prefix}.{adain}.affine4", F.elu(lin(f"{prefix}.{adain}.affine2", k.mean(1))))
        gamma, beta = gb.chunk(2, dim=-1)
        x = F.elu((1 + gamma) * ln(x) + beta)
        kn = (k - k.mean((1, 2), keepdim=True)) / torch.sqrt(k.var((1, 2), unbiased=False, keepdim=True) + 1e-5)
        G, H = lin(f"{prefix}.{atn}.g", kn), lin(f"{prefix}.{atn}.h", k)
        q = lin(f"{prefix}.{atn}.f", ln(x))
        a = torch.softmax(torch.einsum("ntc,nc->nt", G, q) / math.sqrt(G.shape[-1]), -1)
        return lin(f"{prefix}.{atn}.k", torch.einsum("nt,ntc->nc", a, H)) + x

    xs = torch.randn(N, 256, generator=g)
    hd = torch.randn(N, 1024, generator=g)
    e_sty = F.elu(film("embedding_style", "adains.0", "atns.0", lin("embedding_style.linears.0", xs)))
    head = F.elu(film("phase_predictor", "adains.0", "atns.0", lin("phase_predictor.linears.1", hd)))
    with torch.no_grad():
        torch.testing.assert_close(s.style_encoder(clip), k, rtol=1e-4, atol=1e-5)
        c = s.encode_style(clip)
        torch.testing.assert_close(F.elu(s.film1(s.style_in(xs), *c[:4])), e_sty, rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(F.elu(s.film2(s.head1(hd), *c[4:])), head, rtol=1e-4, atol=1e-5)


def test_phase_autoencoder_in_official_order(paper):
    import torch
    import torch.nn.functional as F

    m, sd = paper
    d = sd[PAE]
    g = torch.Generator().manual_seed(10)
    W = 61
    x = torch.randn(3, 69, W, generator=g)

    def conv(name, v):
        return F.conv1d(v, d[f"model.{name}.weight"], d[f"model.{name}.bias"], padding=W // 2)

    def bn(name, v):
        return F.batch_norm(v, d[f"{name}.running_mean"], d[f"{name}.running_var"], d[f"{name}.weight"],
                            d[f"{name}.bias"], training=False, eps=1e-5)

    lat = torch.tanh(bn("model.bn_conv2", conv("conv2", torch.tanh(bn("model.bn_conv1", conv("conv1", x))))))
    spec = torch.fft.rfft(lat, dim=-1)
    power = spec.abs()[..., 1:] ** 2
    freq = (d["model.freqs"] * power).sum(-1) / power.sum(-1) * W  # the official F divides by 1/W
    amp = 2 * torch.sqrt(power.sum(-1)) / W
    off = spec.real[..., 0] / W
    # phase shift: diagonal of the two parallel Linear(W -> P), then one BatchNorm1d(2) per channel
    sx = torch.einsum("npt,pt->np", lat, d["model.parallel_fc0.weight"]) + d["model.parallel_fc0.bias"]
    sy = torch.einsum("npt,pt->np", lat, d["model.parallel_fc1.weight"]) + d["model.parallel_fc1.bias"]
    v = torch.stack([sx, sy], -1)
    tv = torch.stack([bn(f"model.bn.{i}", v[:, i]) for i in range(10)], 1)
    shift = torch.atan2(tv[..., 1], tv[..., 0]) / d["model.tpi"]
    # the dead per-channel fc list holds the same map
    fc = torch.stack([torch.einsum("nt,kt->nk", lat[:, i], d[f"model.fc.{i}.weight"]) + d[f"model.fc.{i}.bias"]
                      for i in range(10)], 1)
    torch.testing.assert_close(fc, v, rtol=1e-5, atol=1e-5)
    curve = amp[..., None] * torch.sin(d["model.tpi"] * (freq[..., None] * d["model.args"] + shift[..., None])) \
        + off[..., None]
    y = conv("deconv2", torch.tanh(bn("model.bn_deconv1", conv("deconv1", curve))))
    with torch.no_grad():
        s, a2, f2, o2, _ = m.pae.encode(x)
        y2, _, _ = m.pae(x)
    torch.testing.assert_close(torch.atan2(s[..., 1], s[..., 0]) / (2 * math.pi), shift, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(a2, amp, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(f2, freq, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(o2, off, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(y2, y, rtol=1e-4, atol=1e-5)
