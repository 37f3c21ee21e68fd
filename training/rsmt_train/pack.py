"""Data packs: a run's training data in one file small enough to hand to a GPU machine (Bandai
Namco: about 30 MB). No torch needed to read one.

A pack holds the original takes only (hip positions f32, local rotations f16), their table and
the preprocessing parameters, the phase labels of every frame (f16) and the weights of the phase
autoencoder that made them. Loading it makes the mirrored and re-timed copies again
(preprocess.prepare_motions with the pack's seed), so the takes, windows and splits are those of
the cache it was made from, and the labels line up frame for frame; the rounding of the
rotations to f16 moves the frames by about 0.05 degrees per joint.

    python -m rsmt_train.pack --dataset bandai --data DIR --cache DIR --run RUNDIR --out bandai.pack.npz

takes the preprocessing cache of DIR, and RUNDIR's labels.npz and phase.pt (the `phase` and
`label` stages' output). `train --cache bandai.pack.npz` trains from it.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from .datasets import CONFIGS, default_data_dir
from .preprocess import Prepared, prepare_motions, preprocess
from .skeleton import Motion, Skeleton

PACK_VERSION = 1
LABELS = ("phase", "amp", "freq")
_TAKE_COLUMNS = ("take_length", "take_style", "take_content", "take_name", "take_id", "take_source", "take_split")
# the parameters of prepare_motions kept in Prepared.meta
_PARAMS = ("heldout_styles", "augment", "seed", "val_fraction", "max_transition", "sampler_step")


def make_pack(prep: Prepared, labels: dict, pae_state: dict) -> dict:
    """The arrays of a pack (np.savez_compressed them): `prep`'s original takes, `labels`
    ("phase", "amp", "freq" per frame of every take, as labels.npz) and the phase autoencoder's
    weights (state dict keys "pae.*" -> arrays)."""
    orig = np.flatnonzero(prep.take_augment == "")
    frames = np.concatenate([np.arange(prep.take_start[t], prep.take_start[t] + prep.take_length[t]) for t in orig])
    head = {"version": PACK_VERSION, "skeleton": prep.skeleton.to_manifest(1.0), "fps": prep.fps,
            "styles": list(prep.styles), "contents": list(prep.contents), "meta": prep.meta}
    out = {"header": np.array(json.dumps(head)), "hip_pos": prep.hip_pos[frames].astype(np.float32),
           "local_rot": prep.local_rot[frames].astype(np.float16),
           "all_take_length": prep.take_length}  # every take, to check the copies made at load
    out.update({k: getattr(prep, k)[orig] for k in _TAKE_COLUMNS})
    out.update({f"label_{k}": labels[k].astype(np.float16) for k in LABELS})
    out.update({f"pae/{k}": np.asarray(v, np.float32) for k, v in pae_state.items()})
    return out


def load_pack(path: Path):
    """(Prepared with the augmented copies remade, labels {name: (F, ·) f32}, phase autoencoder
    weights {state dict key: array})."""
    with np.load(path, allow_pickle=False) as z:
        head = json.loads(str(z["header"]))
        arrays = {k: z[k] for k in z.files}
    if head.get("version") != PACK_VERSION:
        raise SystemExit(f"{path}: pack version {head.get('version')}, this code reads {PACK_VERSION}")
    sk = Skeleton.from_manifest(head["skeleton"], 1.0)
    meta = head["meta"]
    styles, contents = head["styles"], head["contents"]
    motions, a = [], 0
    for i, n in enumerate(arrays["take_length"]):
        rot = arrays["local_rot"][a:a + n].astype(np.float64)
        rot /= np.linalg.norm(rot, axis=-1, keepdims=True)
        motions.append(Motion(sk, arrays["hip_pos"][a:a + n].astype(np.float64), rot, head["fps"],
                              name=str(arrays["take_name"][i]), style=styles[arrays["take_style"][i]],
                              content=contents[arrays["take_content"][i]],
                              meta={"take": str(arrays["take_id"][i]), "source": str(arrays["take_source"][i])}))
        a += n
    base = {k: v for k, v in meta.items() if k not in _PARAMS + ("mirror_axis", "mirror_reflections")}
    params = {k: meta[k] for k in _PARAMS}
    params["heldout_styles"] = tuple(params["heldout_styles"])
    prep = prepare_motions(motions, meta=base, **params)
    # the pack's takes are the cache's: same styles, splits, copies and reflections
    if (prep.styles != tuple(styles) or prep.contents != tuple(contents)
            or not np.array_equal(prep.take_length, arrays["all_take_length"])
            or not np.array_equal(prep.take_split[:len(motions)], arrays["take_split"])
            or prep.meta["mirror_reflections"] != meta["mirror_reflections"]):
        raise SystemExit(f"{path}: the takes remade from the pack differ from those it was made from")
    labels = {k: arrays[f"label_{k}"].astype(np.float32) for k in LABELS}
    if labels["phase"].shape[0] != prep.hip_pos.shape[0]:
        raise SystemExit(f"{path}: the labels do not match the takes")
    pae = {k[len("pae/"):]: v for k, v in arrays.items() if k.startswith("pae/")}
    return prep, labels, pae


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rsmt_train.pack", description=__doc__.split("\n")[0])
    ap.add_argument("--dataset", choices=sorted(CONFIGS), default="bandai")
    ap.add_argument("--data", type=Path, default=None, help="data directory (default: $RSMT_DATA_DIR)")
    ap.add_argument("--cache", type=Path, required=True, help="the preprocessing cache directory")
    ap.add_argument("--heldout", default="", help="comma-separated styles kept out of training")
    ap.add_argument("--run", type=Path, required=True, help="a run with labels.npz and phase.pt")
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    import torch  # only to read the run's phase.pt; reading a pack needs no torch

    prep = preprocess(CONFIGS[a.dataset], a.data or default_data_dir(), a.cache,
                      heldout_styles=tuple(s for s in a.heldout.split(",") if s))
    with np.load(a.run / "labels.npz") as z:
        labels = {k: z[k] for k in LABELS}
    if labels["phase"].shape[0] != prep.hip_pos.shape[0]:
        raise SystemExit(f"{a.run}/labels.npz does not match the data")
    state = torch.load(a.run / "phase.pt", map_location="cpu", weights_only=False)["model"]
    pae = {k: v.numpy() for k, v in state.items() if k.startswith("pae.")}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    with open(a.out, "wb") as f:
        np.savez_compressed(f, **make_pack(prep, labels, pae))
    print(f"{a.out}: {int((prep.take_augment == '').sum())} takes, {prep.hip_pos.shape[0]} frames with the copies, "
          f"{a.out.stat().st_size / 2**20:.1f} MiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
