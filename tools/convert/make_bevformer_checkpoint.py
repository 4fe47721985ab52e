#!/usr/bin/python3
"""Test fixture: turns a MambaBEV safetensors file into a BEVFormer-style mmcv checkpoint.

    make_bevformer_checkpoint.py IN.safetensors OUT.pth [--whole]

Keeps every tensor BEVFormer shares with MambaBEV under its name, drops MambaBEV's own parts
(TemporalMamba and the Mamba query interaction) and adds what a real BEVFormer checkpoint has
instead: temporal self-attention in each encoder layer's attentions.0, mmcv self-attention in each
decoder layer's attentions.0 (unless the input already has it), BatchNorm step counters and
code_weights, all inside {'meta': ..., 'state_dict': ...}. With --whole (a model of a bevformer-*
preset, which has BEVFormer's every part) every tensor is kept, level_embeds gets the four rows of
BEVFormer's checkpoints (the extra ones random) and the counters and code_weights are added.
Needs torch and numpy only.
"""

import json
import re
import struct
import sys

import numpy as np
import torch

NUMPY = {"F32": "<f4", "F64": "<f8", "I64": "<i8", "I32": "<i4", "F16": "<f2", "U8": "|u1",
         "BOOL": "|b1"}
MAMBA_PARTS = re.compile(r".*(encoder\.layers\.\d+\.attentions\.0\.|"
                         r"decoder\.layers\.\d+\.attentions\.0\.mamba\.).*")


def read_safetensors(path):
    with open(path, "rb") as f:
        data = f.read()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8:8 + n].decode("utf-8"))
    header.pop("__metadata__", None)
    tensors = {}
    for name, info in header.items():
        begin, end = info["data_offsets"]
        raw = data[8 + n + begin:8 + n + end]
        array = np.frombuffer(raw, NUMPY[info["dtype"]]).reshape(info["shape"])
        tensors[name] = torch.from_numpy(array.copy())
    return tensors


CHECKPOINT_LEVEL_EMBEDS = 4  # BEVFormer's PerceptionTransformer default num_feature_levels


def whole_checkpoint(ours):
    state = dict(ours)
    level_embeds = "pts_bbox_head.transformer.level_embeds"
    rows = state[level_embeds]
    extra = torch.randn(CHECKPOINT_LEVEL_EMBEDS - rows.shape[0], rows.shape[1])
    state[level_embeds] = torch.cat([rows, extra])
    for key in [k for k in ours if k.endswith(".running_mean")]:
        state[key[:-len("running_mean")] + "num_batches_tracked"] = torch.tensor(7)
    state["pts_bbox_head.code_weights"] = torch.ones(10)
    return state


def main(argv):
    src, dst = argv[1], argv[2]
    ours = read_safetensors(src)
    if argv[3:] == ["--whole"]:
        torch.save({"meta": {"epoch": 24}, "state_dict": whole_checkpoint(ours)}, dst)
        return 0
    state = {k: v for k, v in ours.items() if not MAMBA_PARTS.match(k)}
    layers = sorted({int(m.group(2)) for k in ours
                     for m in [re.match(r".*\.(encoder|decoder)\.layers\.(\d+)\.", k)] if m})
    c = ours["pts_bbox_head.transformer.reference_points.weight"].shape[1]
    for i in layers:
        enc = f"pts_bbox_head.transformer.encoder.layers.{i}.attentions.0."
        dec = f"pts_bbox_head.transformer.decoder.layers.{i}.attentions.0.attn."
        if any(k.startswith(f"pts_bbox_head.transformer.encoder.layers.{i}.") for k in ours):
            state[enc + "sampling_offsets.weight"] = torch.randn(128, 2 * c)
            state[enc + "value_proj.weight"] = torch.randn(c, c)
        if any(k.startswith(f"pts_bbox_head.transformer.decoder.layers.{i}.") for k in ours) \
                and dec + "in_proj_weight" not in ours:
            state[dec + "in_proj_weight"] = torch.randn(3 * c, c)
            state[dec + "out_proj.weight"] = torch.randn(c, c)
    state["img_backbone.bn1.num_batches_tracked"] = torch.tensor(7)
    state["pts_bbox_head.code_weights"] = torch.ones(10)
    torch.save({"meta": {"epoch": 24, "lr": 2e-4}, "state_dict": state}, dst)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
