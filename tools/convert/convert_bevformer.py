#!/usr/bin/python3
"""Converts a BEVFormer checkpoint (.pth) into MambaBEV weights (safetensors).

    convert_bevformer.py IN.pth OUT.safetensors [--keep-self-attention] [--allow-unknown]
    convert_bevformer.py IN.pth MODEL_DIR --preset bevformer-tiny
    convert_bevformer.py --expected-keys bevformer-tiny

With --preset (bevformer-tiny | bevformer-small | bevformer-base) the whole checkpoint is served
as it is: every key must be one the preset's network has, under BEVFormer's name and with the
official shape (temporal self-attention and decoder self-attention included), or a training-only
one (BatchNorm step counters, code_weights, dropped); any other key, any missing key and any
other shape is an error naming it, and nothing is written. The output is a model directory
(config.json naming the preset, model.safetensors) for mambabev-server --model=DIR. The one
key whose shape differs: level_embeds, [4, C] in every BEVFormer checkpoint (its
PerceptionTransformer's default num_feature_levels), of which BEVFormer reads only the rows of
the levels its FPN has; the first fpn_levels rows are kept. The published bevformer-small and
-base checkpoints are refused: their caffe-style ResNet-101 has DCNv2 in stages 3 and 4, whose
conv2.conv_offset keys nothing here can take. --expected-keys prints the preset's keys and
official shapes as JSON.

Without --preset, MambaBEV's shared parts are taken:
MambaBEV names its modules after BEVFormer's tree, so the parts the two share (ResNet backbone,
FPN neck, BEV/query/positional embeddings, CAN-bus MLP, spatial cross-attention, decoder
cross-attention, FFNs, norms, class and box branches) map by identity. The parts MambaBEV
replaces are dropped and reported: the encoder's temporal self-attention (attentions.0, replaced
by TemporalMamba) and the decoder's self-attention (attentions.0, replaced by the Mamba query
interaction) unless --keep-self-attention, which keeps the latter for the query_interaction =
self_attention ablation (whose decoder keeps mmcv's attentions.0.attn.* names). Deformable-convolution
offsets (conv_offset) are reported as unsupported: MambaBEV's ResNet has plain convolutions.

Prints a JSON summary on stdout (mapped, dropped with reasons, unsupported, unknown, warnings).
Exit status: 0 on success; 1 when the checkpoint has keys no rule knows (nothing is written
unless --allow-unknown) or cannot be read. Tensors keep their dtype; the C++ loader converts
floating dtypes on request (LoadOptions::allow_dtype_conversion). See docs/weights.md.

The checkpoint is unpickled with an allow-list of globals (containers, tensors, numpy scalars),
so a malicious file cannot run code; --trust-pickle (plain torch.load) lifts it for files from a
trusted source and for legacy (non-zip, torch < 1.6) checkpoints.
Needs only torch and numpy (Debian's python3-torch); the safetensors file is written by hand.
"""

import argparse
import hashlib
import io
import json
import os
import pickle
import re
import struct
import sys
import zipfile

import numpy as np
import torch

MAP, DROP, UNSUPPORTED = "map", "drop", "unsupported"

# safetensors dtype name, numpy little-endian dtype (None: written through int16), and rank in the
# reference writer's order (data is laid out by descending rank, then name).
DTYPES = {
    torch.bool: ("BOOL", "|b1", 0),
    torch.uint8: ("U8", "|u1", 1),
    torch.int8: ("I8", "|i1", 2),
    torch.int16: ("I16", "<i2", 3),
    torch.float16: ("F16", "<f2", 4),
    torch.bfloat16: ("BF16", None, 5),
    torch.int32: ("I32", "<i4", 6),
    torch.float32: ("F32", "<f4", 7),
    torch.float64: ("F64", "<f8", 8),
    torch.int64: ("I64", "<i8", 9),
}

_BN = r"(weight|bias|running_mean|running_var)"
_WB = r"(weight|bias)"
_HEAD = r"pts_bbox_head\."
_TR = _HEAD + r"transformer\."
_ENC = _TR + r"encoder\.layers\.\d+\."
_DEC = _TR + r"decoder\.layers\.\d+\."
_MSDA = r"(sampling_offsets|attention_weights|value_proj|output_proj)\." + _WB
_MHA = r"(in_proj_weight|in_proj_bias|out_proj\.weight|out_proj\.bias)"
_FFN_NORMS = r"(ffns\.0\.layers\.0\.0\.|ffns\.0\.layers\.1\.|norms\.[0-2]\.)" + _WB

REASON_BN_COUNTER = "BatchNorm step counter (training only)"
REASON_TSA = "encoder temporal self-attention: replaced by TemporalMamba"
REASON_DECODER_SA = ("decoder self-attention: replaced by the Mamba query interaction "
                     "(--keep-self-attention keeps it)")
REASON_CODE_WEIGHTS = "regression loss weights (training only)"
REASON_DCN = "deformable convolution (DCN) offsets: MambaBEV's ResNet has plain convolutions"


def build_rules(keep_self_attention):
    """Returns [(compiled regex, action, reason or rename function)]; the first match wins."""
    identity = lambda key: key  # noqa: E731
    rules = [
        (r".*\.num_batches_tracked", DROP, REASON_BN_COUNTER),
        (r"img_backbone\..*\.conv_offset\." + _WB, UNSUPPORTED, REASON_DCN),
        (r"img_backbone\.(conv1\.weight|bn1\." + _BN + ")", MAP, identity),
        (r"img_backbone\.layer[1-4]\.\d+\.(conv[1-3]\.weight|bn[1-3]\." + _BN +
         r"|downsample\.0\.weight|downsample\.1\." + _BN + ")", MAP, identity),
        (r"img_neck\.(lateral_convs|fpn_convs)\.\d+\.conv\." + _WB, MAP, identity),
        (_HEAD + r"(bev_embedding|query_embedding)\.weight", MAP, identity),
        (_HEAD + r"positional_encoding\.(row_embed|col_embed)\.weight", MAP, identity),
        (_HEAD + r"(cls_branches|reg_branches)\.\d+\.\d+\." + _WB, MAP, identity),
        (_HEAD + r"code_weights", DROP, REASON_CODE_WEIGHTS),
        (_TR + r"(level_embeds|cams_embeds)", MAP, identity),
        (_TR + r"reference_points\." + _WB, MAP, identity),
        (_TR + r"can_bus_mlp\.(0|2|norm)\." + _WB, MAP, identity),
        (_ENC + r"attentions\.0\." + _MSDA, DROP, REASON_TSA),
        (_ENC + r"attentions\.1\.(deformable_attention\.(sampling_offsets|attention_weights|"
         r"value_proj)|output_proj)\." + _WB, MAP, identity),
        (_ENC + _FFN_NORMS, MAP, identity),
        (_DEC + r"attentions\.1\." + _MSDA, MAP, identity),
        (_DEC + _FFN_NORMS, MAP, identity),
    ]
    decoder_sa = _DEC + r"attentions\.0\.attn\." + _MHA
    if keep_self_attention:
        rules.append((decoder_sa, MAP, identity))
    else:
        rules.append((decoder_sa, DROP, REASON_DECODER_SA))
    return [(re.compile(pattern + r"\Z"), action, arg) for pattern, action, arg in rules]


# ---- Strict conversion of a whole BEVFormer checkpoint (--preset) ----------------------------

# The sizes of BEVFormer's projects/configs/bevformer/bevformer_{tiny,small,base}.py that decide
# its keys and shapes (the rest is common: 256 channels, FFN 512, 900 queries, 6 decoder layers,
# 6 cameras, 10 classes, 8 heads everywhere, TSA 4 points, SCA 8 points, decoder 4 points).
BEVFORMER_PRESETS = {
    "bevformer-tiny": {"depth": 50, "fpn_inputs": [2048], "fpn_levels": 1, "bev": 50,
                       "encoder_layers": 3, "dcn_stages": []},
    "bevformer-small": {"depth": 101, "fpn_inputs": [2048], "fpn_levels": 1, "bev": 150,
                        "encoder_layers": 3, "dcn_stages": [3, 4]},
    "bevformer-base": {"depth": 101, "fpn_inputs": [512, 1024, 2048], "fpn_levels": 4, "bev": 200,
                       "encoder_layers": 6, "dcn_stages": [3, 4]},
}
RESNET_BLOCKS = {50: [3, 4, 6, 3], 101: [3, 4, 23, 3]}
C, FFN, QUERIES, DECODER_LAYERS, CAMERAS, CLASSES, CODE, HEADS = 256, 512, 900, 6, 6, 10, 10, 8
TSA_POINTS, SCA_POINTS, DECODER_POINTS = 4, 8, 4
# PerceptionTransformer's num_feature_levels, which no published config sets.
CHECKPOINT_LEVEL_EMBEDS = 4
LEVEL_EMBEDS = "pts_bbox_head.transformer.level_embeds"
REASON_DCN_STRICT = ("deformable convolution (DCNv2) offsets: MambaBEV's ResNet has plain "
                     "convolutions (and puts the stride on the 3x3 conv, where BEVFormer-small "
                     "and -base's caffe-style ResNet puts it on the first 1x1), so this backbone "
                     "cannot be served")


def _linear(keys, name, out_features, in_features):
    keys[name + ".weight"] = [out_features, in_features]
    keys[name + ".bias"] = [out_features]


def _norm(keys, name, channels, batch_norm=False):
    keys[name + ".weight"] = [channels]
    keys[name + ".bias"] = [channels]
    if batch_norm:
        keys[name + ".running_mean"] = [channels]
        keys[name + ".running_var"] = [channels]


def expected_keys(preset):
    """{key: official shape} of the network a BEVFormer checkpoint of `preset` fills (no BatchNorm
    step counters, no code_weights). level_embeds has the model's [fpn_levels, C] here."""
    p = BEVFORMER_PRESETS[preset]
    keys = {"img_backbone.conv1.weight": [64, 3, 7, 7]}
    _norm(keys, "img_backbone.bn1", 64, batch_norm=True)
    in_channels = 64
    for stage, blocks in enumerate(RESNET_BLOCKS[p["depth"]], start=1):
        planes = 64 * 2 ** (stage - 1)
        for b in range(blocks):
            prefix = f"img_backbone.layer{stage}.{b}."
            keys[prefix + "conv1.weight"] = [planes, in_channels, 1, 1]
            keys[prefix + "conv2.weight"] = [planes, planes, 3, 3]
            keys[prefix + "conv3.weight"] = [planes * 4, planes, 1, 1]
            for i, channels in ((1, planes), (2, planes), (3, planes * 4)):
                _norm(keys, prefix + f"bn{i}", channels, batch_norm=True)
            if b == 0:
                keys[prefix + "downsample.0.weight"] = [planes * 4, in_channels, 1, 1]
                _norm(keys, prefix + "downsample.1", planes * 4, batch_norm=True)
            in_channels = planes * 4
    for i, channels in enumerate(p["fpn_inputs"]):
        keys[f"img_neck.lateral_convs.{i}.conv.weight"] = [C, channels, 1, 1]
        keys[f"img_neck.lateral_convs.{i}.conv.bias"] = [C]
    for i in range(p["fpn_levels"]):
        keys[f"img_neck.fpn_convs.{i}.conv.weight"] = [C, C, 3, 3]
        keys[f"img_neck.fpn_convs.{i}.conv.bias"] = [C]
    head, tr = "pts_bbox_head.", "pts_bbox_head.transformer."
    keys[head + "bev_embedding.weight"] = [p["bev"] ** 2, C]
    keys[head + "query_embedding.weight"] = [QUERIES, 2 * C]
    keys[head + "positional_encoding.row_embed.weight"] = [p["bev"], C // 2]
    keys[head + "positional_encoding.col_embed.weight"] = [p["bev"], C // 2]
    keys[tr + "level_embeds"] = [p["fpn_levels"], C]
    keys[tr + "cams_embeds"] = [CAMERAS, C]
    _linear(keys, tr + "reference_points", 3, C)
    _linear(keys, tr + "can_bus_mlp.0", C // 2, 18)
    _linear(keys, tr + "can_bus_mlp.2", C, C // 2)
    _norm(keys, tr + "can_bus_mlp.norm", C)

    def ffn_and_norms(prefix):
        _linear(keys, prefix + "ffns.0.layers.0.0", FFN, C)
        _linear(keys, prefix + "ffns.0.layers.1", C, FFN)
        for i in range(3):
            _norm(keys, prefix + f"norms.{i}", C)

    for n in range(p["encoder_layers"]):
        layer = tr + f"encoder.layers.{n}."
        _linear(keys, layer + "attentions.0.sampling_offsets", 2 * HEADS * TSA_POINTS * 2, 2 * C)
        _linear(keys, layer + "attentions.0.attention_weights", 2 * HEADS * TSA_POINTS, 2 * C)
        _linear(keys, layer + "attentions.0.value_proj", C, C)
        _linear(keys, layer + "attentions.0.output_proj", C, C)
        sca = layer + "attentions.1.deformable_attention."
        _linear(keys, sca + "sampling_offsets", HEADS * p["fpn_levels"] * SCA_POINTS * 2, C)
        _linear(keys, sca + "attention_weights", HEADS * p["fpn_levels"] * SCA_POINTS, C)
        _linear(keys, sca + "value_proj", C, C)
        _linear(keys, layer + "attentions.1.output_proj", C, C)
        ffn_and_norms(layer)
    for n in range(DECODER_LAYERS):
        layer = tr + f"decoder.layers.{n}."
        keys[layer + "attentions.0.attn.in_proj_weight"] = [3 * C, C]
        keys[layer + "attentions.0.attn.in_proj_bias"] = [3 * C]
        _linear(keys, layer + "attentions.0.attn.out_proj", C, C)
        _linear(keys, layer + "attentions.1.sampling_offsets", HEADS * DECODER_POINTS * 2, C)
        _linear(keys, layer + "attentions.1.attention_weights", HEADS * DECODER_POINTS, C)
        _linear(keys, layer + "attentions.1.value_proj", C, C)
        _linear(keys, layer + "attentions.1.output_proj", C, C)
        ffn_and_norms(layer)
    for n in range(DECODER_LAYERS):
        cls, reg = head + f"cls_branches.{n}.", head + f"reg_branches.{n}."
        _linear(keys, cls + "0", C, C)
        _norm(keys, cls + "1", C)
        _linear(keys, cls + "3", C, C)
        _norm(keys, cls + "4", C)
        _linear(keys, cls + "6", CLASSES, C)
        _linear(keys, reg + "0", C, C)
        _linear(keys, reg + "2", C, C)
        _linear(keys, reg + "4", CODE, C)
    return keys


def checkpoint_shape(key, shape):
    """The shape BEVFormer's checkpoint holds for one of expected_keys()."""
    return [CHECKPOINT_LEVEL_EMBEDS, shape[1]] if key == LEVEL_EMBEDS else shape


def training_only_reason(key, expected):
    """Why a key the network does not need is dropped: the step counter of one of its BatchNorms,
    or the loss's code_weights. None for any other key."""
    counter = ".num_batches_tracked"
    if key.endswith(counter) and key[:-len(counter)] + ".running_mean" in expected:
        return REASON_BN_COUNTER
    if key == "pts_bbox_head.code_weights":
        return REASON_CODE_WEIGHTS
    return None


def convert_strict(state, preset):
    """Maps a whole BEVFormer checkpoint onto the preset's network. Returns (tensors, summary,
    errors); errors name every key left over, missing or mis-shaped."""
    expected = expected_keys(preset)
    dcn = re.compile(r"img_backbone\.layer\d\.\d+\.conv2\.conv_offset\." + _WB + r"\Z")
    tensors, mapped, dropped, errors = {}, [], [], []
    for key in sorted(state):
        tensor = state[key]
        if key in expected:
            want = checkpoint_shape(key, expected[key])
            if list(tensor.shape) != want:
                errors.append(f"{key}: shape {list(tensor.shape)}, BEVFormer's {preset} has {want}")
                continue
            if tensor.dtype not in DTYPES:
                errors.append(f"{key}: unsupported dtype {tensor.dtype}")
                continue
            if key == LEVEL_EMBEDS:
                tensor = tensor[:expected[key][0]].clone()
            tensors[key] = tensor
            mapped.append({"from": key, "to": key, "dtype": DTYPES[tensor.dtype][0],
                           "shape": list(tensor.shape)})
            continue
        reason = training_only_reason(key, expected)
        if reason is not None:
            dropped.append({"key": key, "reason": reason})
        elif dcn.match(key):
            errors.append(f"{key}: cannot be mapped: {REASON_DCN_STRICT}")
        else:
            errors.append(f"{key}: not a key of BEVFormer's {preset} (left over)")
    for key in sorted(set(expected) - set(state)):
        errors.append(f"{key}: missing (BEVFormer's {preset} has it, shape "
                      f"{checkpoint_shape(key, expected[key])})")
    summary = {"preset": preset, "mapped": mapped, "dropped": dropped, "errors": errors,
               "counts": {"mapped": len(mapped), "dropped": len(dropped), "errors": len(errors)}}
    return tensors, summary, errors


def file_sha256(path):
    sha = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            sha.update(chunk)
    return sha.hexdigest()


# Storage classes a checkpoint's pickle names, and the dtype of their elements.
STORAGE_DTYPES = {
    "BoolStorage": torch.bool, "ByteStorage": torch.uint8, "CharStorage": torch.int8,
    "ShortStorage": torch.int16, "HalfStorage": torch.float16, "BFloat16Storage": torch.bfloat16,
    "IntStorage": torch.int32, "FloatStorage": torch.float32, "DoubleStorage": torch.float64,
    "LongStorage": torch.int64,
}
# Globals allowed as they are: containers and numpy scalars (mmcv metadata; their bytes are
# pickled through _codecs.encode).
SAFE_GLOBALS = {
    ("_codecs", "encode"),
    ("collections", "OrderedDict"),
    ("numpy", "dtype"),
    ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"),
}


def _rebuild_tensor(storage, offset, size, stride, *unused):
    return torch.as_strided(storage, size, stride, offset)


def _rebuild_parameter(data, *unused):
    return data


class RestrictedUnpickler(pickle.Unpickler):
    """Reads the data.pkl of a torch zip checkpoint without running code from it: every global
    outside an allow-list (containers, tensor rebuilding, storages, numpy scalars) is refused, and
    tensors are rebuilt here from the archive's raw storages. (torch 1.13's weights_only loader
    would do, but it cannot read floats, which every mmcv checkpoint's optimizer state holds.)"""

    def __init__(self, archive, prefix):
        super().__init__(io.BytesIO(archive.read(prefix + "data.pkl")), encoding="utf-8")
        self.archive, self.prefix, self.storages = archive, prefix, {}

    def find_class(self, module, name):
        if module == "torch" and name in STORAGE_DTYPES:
            return STORAGE_DTYPES[name]
        if (module, name) == ("torch._utils", "_rebuild_tensor_v2"):
            return _rebuild_tensor
        if (module, name) == ("torch._utils", "_rebuild_parameter"):
            return _rebuild_parameter
        if (module, name) in SAFE_GLOBALS:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"global '{module}.{name}' is not allowed")

    def persistent_load(self, pid):
        if not (isinstance(pid, tuple) and pid[0] == "storage" and isinstance(pid[1], torch.dtype)):
            raise pickle.UnpicklingError(f"unexpected persistent id {pid!r}")
        dtype, key = pid[1], pid[2]
        if key not in self.storages:
            raw = bytearray(self.archive.read(f"{self.prefix}data/{key}"))
            self.storages[key] = (torch.frombuffer(raw, dtype=dtype) if raw
                                  else torch.empty(0, dtype=dtype))
        return self.storages[key]


def load_checkpoint(path, trust_pickle):
    """The unpickled checkpoint; restricted unless trust_pickle (then plain torch.load)."""
    if trust_pickle:
        return torch.load(path, map_location="cpu")
    if not zipfile.is_zipfile(path):
        raise ValueError("not a torch zip checkpoint (legacy formats need --trust-pickle)")
    with zipfile.ZipFile(path) as archive:
        pickles = [n for n in archive.namelist() if n.endswith("/data.pkl")]
        if len(pickles) != 1:
            raise ValueError("expected one data.pkl in the archive")
        return RestrictedUnpickler(archive, pickles[0][:-len("data.pkl")]).load()


def load_state_dict(path, trust_pickle):
    """The checkpoint's state dict: {'state_dict': ...} (mmcv) or a raw one; 'module.' stripped."""
    try:
        checkpoint = load_checkpoint(path, trust_pickle)
    except Exception as e:  # unpickling raises many types for unreadable or unsafe files
        hint = "" if trust_pickle else " (if you trust the file, --trust-pickle loads any pickle)"
        raise SystemExit(f"{path}: cannot load checkpoint: {e}{hint}")
    state = checkpoint.get("state_dict", checkpoint) if isinstance(checkpoint, dict) else None
    if not isinstance(state, dict) or not all(torch.is_tensor(v) for v in state.values()):
        raise SystemExit(f"{path}: expected a state dict of tensors or {{'state_dict': ...}}")
    if state and all(k.startswith("module.") for k in state):
        state = {k[len("module."):]: v for k, v in state.items()}
    return state


def convert(state, keep_self_attention):
    """Maps checkpoint keys onto MambaBEV names. Returns (tensors, summary)."""
    rules = build_rules(keep_self_attention)
    tensors, mapped, dropped, unsupported, unknown = {}, [], [], [], []
    for key in sorted(state):
        tensor = state[key]
        rule = next((r for r in rules if r[0].match(key)), None)
        if rule is None:
            unknown.append(key)
        elif rule[1] == DROP:
            dropped.append({"key": key, "reason": rule[2]})
        elif rule[1] == UNSUPPORTED:
            unsupported.append({"key": key, "reason": rule[2]})
        else:
            name = rule[2](key)
            if tensor.dtype not in DTYPES:
                raise SystemExit(f"{key}: unsupported dtype {tensor.dtype}")
            tensors[name] = tensor
            mapped.append({"from": key, "to": name, "dtype": DTYPES[tensor.dtype][0],
                           "shape": list(tensor.shape)})
    dcn_convs = sorted({e["key"].rsplit(".conv_offset.", 1)[0] for e in unsupported})
    warnings = [f"{conv}: a deformable convolution in the checkpoint; its weight was mapped onto a "
                "plain convolution, so features will differ" for conv in dcn_convs]
    summary = {"keep_self_attention": keep_self_attention, "mapped": mapped, "dropped": dropped,
               "unsupported": unsupported, "unknown": unknown, "warnings": warnings,
               "counts": {"mapped": len(mapped), "dropped": len(dropped),
                          "unsupported": len(unsupported), "unknown": len(unknown)}}
    return tensors, summary


def tensor_bytes(tensor):
    tensor = tensor.detach().cpu().contiguous()
    np_dtype = DTYPES[tensor.dtype][1]
    if np_dtype is None:  # bfloat16: numpy has no such dtype; same bits as int16
        return tensor.view(torch.int16).numpy().astype("<i2").tobytes()
    return tensor.numpy().astype(np_dtype).tobytes()


def write_safetensors(path, tensors, metadata):
    """Header keys sorted (metadata first), data by descending dtype rank then name, header padded
    with spaces to a multiple of 8, as the reference writer lays it out. Atomic (tmp + rename)."""
    order = sorted(tensors, key=lambda n: (-DTYPES[tensors[n].dtype][2], n))
    offsets, blobs, offset = {}, [], 0
    for name in order:
        blob = tensor_bytes(tensors[name])
        offsets[name] = (offset, offset + len(blob))
        blobs.append(blob)
        offset += len(blob)
    header = {"__metadata__": dict(sorted(metadata.items()))} if metadata else {}
    for name in sorted(tensors):
        header[name] = {"dtype": DTYPES[tensors[name].dtype][0],
                        "shape": list(tensors[name].shape),
                        "data_offsets": list(offsets[name])}
    text = json.dumps(header, separators=(",", ":"), ensure_ascii=False).encode("utf-8")
    text += b" " * ((8 - len(text) % 8) % 8)
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(struct.pack("<Q", len(text)))
        f.write(text)
        for blob in blobs:
            f.write(blob)
    os.replace(tmp, path)


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("input", nargs="?", help="BEVFormer checkpoint (.pth)")
    p.add_argument("output", nargs="?",
                   help="MambaBEV weights to write (.safetensors); with --preset a model directory")
    p.add_argument("--preset", choices=sorted(BEVFORMER_PRESETS),
                   help="convert the whole checkpoint strictly into this preset's model directory")
    p.add_argument("--expected-keys", choices=sorted(BEVFORMER_PRESETS), metavar="PRESET",
                   help="print the preset's BEVFormer keys and shapes as JSON, and exit")
    p.add_argument("--keep-self-attention", action="store_true",
                   help="keep the decoder self-attention "
                        "(the query_interaction=self_attention ablation)")
    p.add_argument("--allow-unknown", action="store_true",
                   help="skip keys no rule knows instead of failing")
    p.add_argument("--trust-pickle", action="store_true",
                   help="load the checkpoint with the full (unsafe) unpickler")
    args = p.parse_args(argv)
    if args.expected_keys is None and (args.input is None or args.output is None):
        p.error("the input checkpoint and the output are required")
    if args.preset and (args.keep_self_attention or args.allow_unknown):
        p.error("--preset converts every key strictly; --keep-self-attention and "
                "--allow-unknown are for MambaBEV's shared parts")
    return args


def main_strict(args, state):
    """--preset: the whole checkpoint into a model directory, or exit 1 naming every problem."""
    tensors, summary, errors = convert_strict(state, args.preset)
    summary = {"input": args.input, "input_sha256": file_sha256(args.input),
               "output": args.output, **summary}
    if not errors:
        os.makedirs(args.output, exist_ok=True)
        metadata = {"format": "pt", "source": "BEVFormer", "converter": "convert_bevformer.py",
                    "source_file": os.path.basename(args.input),
                    "source_sha256": summary["input_sha256"], "preset": args.preset}
        weights = os.path.join(args.output, "model.safetensors")
        write_safetensors(weights, tensors, metadata)
        with open(os.path.join(args.output, "config.json"), "w") as f:
            f.write(json.dumps({"preset": args.preset}) + "\n")
        summary["output_sha256"] = file_sha256(weights)
    print(json.dumps(summary, indent=2))
    if errors:
        print(f"error: {len(errors)} keys do not map onto {args.preset}; nothing written:",
              file=sys.stderr)
        for e in errors:
            print("  " + e, file=sys.stderr)
        return 1
    return 0


def main(argv):
    args = parse_args(argv)
    if args.expected_keys:
        print(json.dumps(expected_keys(args.expected_keys), indent=1))
        return 0
    state = load_state_dict(args.input, args.trust_pickle)
    if args.preset:
        return main_strict(args, state)
    tensors, summary = convert(state, args.keep_self_attention)
    summary = {"input": args.input, "input_sha256": file_sha256(args.input),
               "output": args.output, **summary}
    failed = bool(summary["unknown"]) and not args.allow_unknown
    if not failed:
        metadata = {"format": "pt", "source": "BEVFormer", "converter": "convert_bevformer.py",
                    "source_file": os.path.basename(args.input),
                    "source_sha256": summary["input_sha256"],
                    "keep_self_attention": str(args.keep_self_attention).lower()}
        write_safetensors(args.output, tensors, metadata)
        summary["output_sha256"] = file_sha256(args.output)
    print(json.dumps(summary, indent=2))
    if failed:
        print(f"error: {len(summary['unknown'])} unknown keys (first: {summary['unknown'][0]}); "
              "nothing written; --allow-unknown skips them", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
