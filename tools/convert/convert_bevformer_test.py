#!/usr/bin/python3
"""Tests convert_bevformer.py on a small fake checkpoint that uses BEVFormer's real key names.

Runs the CLI (in-process, and as a subprocess where the exit status matters) and reads its
output back with an independent reader written here from the format description (struct, json,
numpy).
"""

import collections
import contextlib
import hashlib
import io
import json
import os
import struct
import subprocess
import sys
import tempfile
import unittest

import numpy as np
import torch

SCRIPT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "convert_bevformer.py")
sys.path.insert(0, os.path.dirname(SCRIPT))
import convert_bevformer  # noqa: E402  (the module under test)

ENC = "pts_bbox_head.transformer.encoder.layers.0."
DEC = "pts_bbox_head.transformer.decoder.layers.1."
TR = "pts_bbox_head.transformer."

# Keys that map by identity, with small shapes.
IDENTITY = {
    "img_backbone.conv1.weight": (4, 3, 3, 3),
    "img_backbone.bn1.weight": (4,),
    "img_backbone.bn1.running_var": (4,),
    "img_backbone.layer1.0.conv1.weight": (2, 4, 1, 1),
    "img_backbone.layer1.0.bn3.bias": (8,),
    "img_backbone.layer1.0.downsample.0.weight": (8, 4, 1, 1),
    "img_backbone.layer1.0.downsample.1.running_mean": (8,),
    "img_backbone.layer3.0.conv2.weight": (2, 2, 3, 3),
    "img_neck.lateral_convs.0.conv.weight": (6, 8, 1, 1),
    "img_neck.lateral_convs.0.conv.bias": (6,),
    "img_neck.fpn_convs.0.conv.weight": (6, 6, 3, 3),
    "pts_bbox_head.bev_embedding.weight": (16, 6),
    "pts_bbox_head.positional_encoding.row_embed.weight": (4, 3),
    "pts_bbox_head.positional_encoding.col_embed.weight": (4, 3),
    TR + "level_embeds": (4, 6),
    TR + "cams_embeds": (6, 6),
    TR + "reference_points.weight": (3, 6),
    TR + "reference_points.bias": (3,),
    TR + "can_bus_mlp.0.weight": (3, 18),
    TR + "can_bus_mlp.2.bias": (6,),
    ENC + "attentions.1.deformable_attention.sampling_offsets.weight": (16, 6),
    ENC + "attentions.1.deformable_attention.sampling_offsets.bias": (16,),
    ENC + "attentions.1.deformable_attention.attention_weights.weight": (8, 6),
    ENC + "attentions.1.deformable_attention.value_proj.weight": (6, 6),
    ENC + "attentions.1.output_proj.weight": (6, 6),
    ENC + "attentions.1.output_proj.bias": (6,),
    ENC + "ffns.0.layers.0.0.weight": (12, 6),
    ENC + "ffns.0.layers.1.bias": (6,),
    ENC + "norms.0.weight": (6,),
    ENC + "norms.2.bias": (6,),
    DEC + "attentions.1.sampling_offsets.weight": (8, 6),
    DEC + "attentions.1.attention_weights.bias": (4,),
    DEC + "attentions.1.value_proj.weight": (6, 6),
    DEC + "attentions.1.output_proj.bias": (6,),
    DEC + "ffns.0.layers.0.0.weight": (12, 6),
    DEC + "norms.1.weight": (6,),
    "pts_bbox_head.cls_branches.0.0.weight": (6, 6),
    "pts_bbox_head.cls_branches.0.6.bias": (10,),
    "pts_bbox_head.reg_branches.5.4.weight": (10, 6),
}
# Mapped too, in other dtypes.
HALF_KEY = "pts_bbox_head.query_embedding.weight"
BF16_KEY = TR + "can_bus_mlp.norm.weight"

TSA = [ENC + "attentions.0.sampling_offsets.weight", ENC + "attentions.0.value_proj.bias",
       ENC + "attentions.0.output_proj.weight"]
DECODER_SA = {DEC + "attentions.0.attn.in_proj_weight": (18, 6),
              DEC + "attentions.0.attn.in_proj_bias": (18,),
              DEC + "attentions.0.attn.out_proj.weight": (6, 6),
              DEC + "attentions.0.attn.out_proj.bias": (6,)}
DCN = ["img_backbone.layer3.0.conv2.conv_offset.weight",
       "img_backbone.layer3.0.conv2.conv_offset.bias"]
COUNTERS = ["img_backbone.bn1.num_batches_tracked",
            "img_backbone.layer1.0.downsample.1.num_batches_tracked"]
CODE_WEIGHTS = "pts_bbox_head.code_weights"


def fake_state_dict():
    torch.manual_seed(0)
    sd = collections.OrderedDict()
    for key, shape in IDENTITY.items():
        sd[key] = torch.randn(shape)
    sd[HALF_KEY] = torch.randn(5, 12).half()
    sd[BF16_KEY] = torch.randn(6).bfloat16()
    for key in TSA:
        sd[key] = torch.randn(4, 6)
    for key, shape in DECODER_SA.items():
        sd[key] = torch.randn(shape)
    sd[DCN[0]] = torch.randn(27, 2, 3, 3)
    sd[DCN[1]] = torch.randn(27)
    for key in COUNTERS:
        sd[key] = torch.tensor(1234, dtype=torch.int64)
    sd[CODE_WEIGHTS] = torch.tensor([1.0] * 8 + [0.2, 0.2])
    return sd


NUMPY = {"F32": "<f4", "F16": "<f2", "F64": "<f8", "I64": "<i8", "I32": "<i4", "I16": "<i2",
         "I8": "|i1", "U8": "|u1", "BOOL": "|b1"}


def read_safetensors(path):
    """(tensors, metadata, header, header_length) of a safetensors file, validating its layout."""
    with open(path, "rb") as f:
        data = f.read()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8:8 + n].decode("utf-8"))
    metadata = header.pop("__metadata__", {})
    base, covered, tensors = 8 + n, 0, {}
    for name, info in sorted(header.items(), key=lambda kv: kv[1]["data_offsets"]):
        begin, end = info["data_offsets"]
        assert begin == covered, f"{name}: not contiguous"
        covered = end
        raw = data[base + begin:base + end]
        if info["dtype"] == "BF16":
            bits = torch.from_numpy(np.frombuffer(raw, "<i2").copy())
            tensors[name] = bits.view(torch.bfloat16).reshape(info["shape"])
        else:
            array = np.frombuffer(raw, NUMPY[info["dtype"]]).reshape(info["shape"])
            tensors[name] = torch.from_numpy(array.copy())
    assert base + covered == len(data), "trailing bytes"
    return tensors, metadata, header, n


class ConvertBevformerTest(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.TemporaryDirectory()
        self.addCleanup(self.tmp.cleanup)
        self.sd = fake_state_dict()

    def path(self, name):
        return os.path.join(self.tmp.name, name)

    def save_checkpoint(self, obj, name="ckpt.pth"):
        path = self.path(name)
        torch.save(obj, path)
        return path

    def run_converter(self, *args, in_process=True):
        """(exit status, parsed stdout summary or None, stderr). In-process saves a torch import
        per call; the CLI tests run the script as a subprocess."""
        if in_process:
            out, err = io.StringIO(), io.StringIO()
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                try:
                    rc = convert_bevformer.main(list(args))
                except SystemExit as e:  # as the interpreter reports an uncaught one
                    rc = e.code if isinstance(e.code, int) else 1
                    if not isinstance(e.code, int):
                        print(e.code, file=sys.stderr)
            stdout, stderr = out.getvalue(), err.getvalue()
        else:
            result = subprocess.run([sys.executable, SCRIPT, *args], capture_output=True, text=True)
            rc, stdout, stderr = result.returncode, result.stdout, result.stderr
        return rc, (json.loads(stdout) if stdout.strip() else None), stderr

    def mmcv_checkpoint(self):
        return {"meta": {"epoch": 24, "CLASSES": ("car", "truck"), "config": "model = dict()",
                         "seed": np.int64(7)},
                "state_dict": self.sd,
                "optimizer": {"state": {}, "param_groups": [{"lr": 2e-4}]}}

    def test_converts_mmcv_checkpoint(self):
        ckpt = self.save_checkpoint(self.mmcv_checkpoint())
        out = self.path("out.safetensors")
        rc, summary, stderr = self.run_converter(ckpt, out, in_process=False)
        self.assertEqual(rc, 0, stderr)

        tensors, metadata, _, _ = read_safetensors(out)
        expected = set(IDENTITY) | {HALF_KEY, BF16_KEY}
        self.assertEqual(set(tensors), expected)
        for key in expected:
            self.assertEqual(tensors[key].dtype, self.sd[key].dtype, key)
            self.assertTrue(torch.equal(tensors[key], self.sd[key]), key)

        with open(ckpt, "rb") as f:
            ckpt_sha = hashlib.sha256(f.read()).hexdigest()
        self.assertEqual(metadata["source_sha256"], ckpt_sha)
        self.assertEqual(metadata["source"], "BEVFormer")
        self.assertEqual(metadata["keep_self_attention"], "false")
        with open(out, "rb") as f:
            self.assertEqual(summary["output_sha256"], hashlib.sha256(f.read()).hexdigest())

        dropped = {d["key"]: d["reason"] for d in summary["dropped"]}
        self.assertEqual(set(dropped), set(TSA) | set(DECODER_SA) | set(COUNTERS) | {CODE_WEIGHTS})
        self.assertIn("TemporalMamba", dropped[TSA[0]])
        self.assertIn("Mamba query interaction", dropped[DEC + "attentions.0.attn.in_proj_weight"])
        self.assertIn("BatchNorm step counter", dropped[COUNTERS[0]])
        self.assertEqual([u["key"] for u in summary["unsupported"]], sorted(DCN))
        self.assertIn("deformable convolution", summary["unsupported"][0]["reason"])
        self.assertEqual(len(summary["warnings"]), 1)
        self.assertTrue(summary["warnings"][0].startswith("img_backbone.layer3.0.conv2: "))
        self.assertEqual(summary["unknown"], [])
        self.assertEqual(summary["counts"], {"mapped": len(expected), "dropped": len(dropped),
                                             "unsupported": 2, "unknown": 0})
        entry = next(m for m in summary["mapped"] if m["from"] == HALF_KEY)
        self.assertEqual(entry,
                         {"from": HALF_KEY, "to": HALF_KEY, "dtype": "F16", "shape": [5, 12]})

    def test_keep_self_attention_keeps_mmcv_attn(self):
        ckpt = self.save_checkpoint(self.mmcv_checkpoint())
        out = self.path("sa.safetensors")
        rc, summary, stderr = self.run_converter(ckpt, out, "--keep-self-attention")
        self.assertEqual(rc, 0, stderr)
        tensors, metadata, _, _ = read_safetensors(out)
        for key in DECODER_SA:
            self.assertTrue(torch.equal(tensors[key], self.sd[key]), key)
        self.assertIn(DEC + "attentions.0.attn.in_proj_weight", tensors)
        dropped = {d["key"] for d in summary["dropped"]}
        self.assertTrue(set(TSA) <= dropped)  # temporal self-attention is dropped regardless
        self.assertFalse(set(DECODER_SA) & dropped)
        self.assertEqual(metadata["keep_self_attention"], "true")

    def test_raw_and_module_prefixed_state_dicts(self):
        for name, sd in [("raw.pth", self.sd),
                         ("ddp.pth", {"module." + k: v for k, v in self.sd.items()})]:
            out = self.path(name + ".safetensors")
            rc, summary, stderr = self.run_converter(self.save_checkpoint(sd, name), out)
            self.assertEqual(rc, 0, stderr)
            tensors, _, _, _ = read_safetensors(out)
            self.assertIn("img_backbone.conv1.weight", tensors)
            self.assertEqual(summary["counts"]["mapped"], len(IDENTITY) + 2)

    def test_unknown_keys_fail_unless_allowed(self):
        self.sd["pts_bbox_head.transformer.mystery.weight"] = torch.zeros(2)
        self.sd[ENC + "attentions.2.value_proj.weight"] = torch.zeros(2)
        ckpt = self.save_checkpoint({"state_dict": self.sd})
        out = self.path("unknown.safetensors")
        rc, summary, stderr = self.run_converter(ckpt, out, in_process=False)
        self.assertEqual(rc, 1)
        self.assertFalse(os.path.exists(out))
        self.assertEqual(summary["unknown"], sorted([ENC + "attentions.2.value_proj.weight",
                                                     "pts_bbox_head.transformer.mystery.weight"]))
        self.assertIn("2 unknown keys", stderr)

        rc, summary, stderr = self.run_converter(ckpt, out, "--allow-unknown")
        self.assertEqual(rc, 0, stderr)
        tensors, _, _, _ = read_safetensors(out)
        self.assertNotIn("pts_bbox_head.transformer.mystery.weight", tensors)
        self.assertEqual(len(summary["unknown"]), 2)

    def test_layout_matches_reference_writer(self):
        sd = {"b": torch.ones(3, dtype=torch.uint8), "a": torch.ones(2, dtype=torch.float64),
              "c": torch.ones(1, dtype=torch.float32), "flag": torch.tensor([True, False]),
              "i": torch.arange(3, dtype=torch.int64)}
        out = self.path("layout.safetensors")
        convert_bevformer.write_safetensors(out, sd, {"k": "v"})
        tensors, metadata, header, n = read_safetensors(out)
        self.assertEqual(n % 8, 0)
        with open(out, "rb") as f:
            raw_header = f.read(8 + n)[8:].decode("utf-8")
        self.assertEqual(raw_header.rstrip(" ")[-1], "}")
        self.assertTrue(raw_header.startswith('{"__metadata__":{"k":"v"},"a":'))
        begins = {k: v["data_offsets"][0] for k, v in header.items()}
        # Descending alignment: I64 before F64 before F32 before U8 before BOOL.
        self.assertEqual(begins, {"i": 0, "a": 24, "c": 40, "b": 44, "flag": 47})
        self.assertEqual(metadata, {"k": "v"})
        for key, value in sd.items():
            self.assertTrue(torch.equal(tensors[key], value), key)

    def test_refuses_unsafe_pickle_globals_unless_trusted(self):
        ckpt = self.save_checkpoint({"state_dict": self.sd,
                                     "meta": {"counts": collections.Counter("aab")}})
        out = self.path("unsafe.safetensors")
        rc, _, stderr = self.run_converter(ckpt, out)
        self.assertEqual(rc, 1)
        self.assertIn("global 'collections.Counter' is not allowed", stderr)
        self.assertIn("--trust-pickle", stderr)
        self.assertFalse(os.path.exists(out))
        rc, _, stderr = self.run_converter(ckpt, out, "--trust-pickle")
        self.assertEqual(rc, 0, stderr)

    def test_restricted_loader_rebuilds_views_parameters_and_dtypes(self):
        base = torch.arange(6.0).reshape(2, 3)
        sd = {"t": base.t(), "view": base[1:], "p": torch.nn.Parameter(torch.ones(2)),
              "h": torch.randn(3).half(), "b": torch.randn(4).bfloat16(), "n": torch.tensor(5),
              "e": torch.zeros(0), "m": torch.tensor([True, False])}
        loaded = convert_bevformer.load_state_dict(self.save_checkpoint({"state_dict": sd}), False)
        for key, value in sd.items():
            self.assertEqual(loaded[key].dtype, value.dtype, key)
            self.assertTrue(torch.equal(loaded[key], value.detach()), key)

    def test_unreadable_checkpoint_fails(self):
        bad = self.path("bad.pth")
        with open(bad, "wb") as f:
            f.write(b"not a checkpoint")
        rc, _, stderr = self.run_converter(bad, self.path("x.safetensors"))
        self.assertEqual(rc, 1)
        self.assertIn("cannot load checkpoint", stderr)


def official_state_dict(preset):
    """A checkpoint with every key and the official shape of BEVFormer's `preset` (as its
    expected_keys say, with level_embeds' four rows), BatchNorm step counters and code_weights.
    Values are zero-stride views (no memory) except where `values` marks them."""
    state = collections.OrderedDict()
    for key, shape in convert_bevformer.expected_keys(preset).items():
        state[key] = torch.zeros(1).expand(convert_bevformer.checkpoint_shape(key, shape))
        if key.endswith(".running_mean"):
            state[key[:-len("running_mean")] + "num_batches_tracked"] = torch.tensor(5)
    state["pts_bbox_head.code_weights"] = torch.ones(10)
    return state


TINY_TSA = TR + "encoder.layers.2.attentions.0.sampling_offsets.weight"
TINY_DECODER_SA = TR + "decoder.layers.5.attentions.0.attn.in_proj_weight"


class StrictPresetTest(unittest.TestCase):
    """--preset: a whole BEVFormer checkpoint, every key mapped or named in an error."""

    def setUp(self):
        self.tmp = tempfile.TemporaryDirectory()
        self.addCleanup(self.tmp.cleanup)
        torch.manual_seed(3)
        self.sd = official_state_dict("bevformer-tiny")
        for key in (TINY_TSA, TINY_DECODER_SA, TR + "level_embeds", "img_backbone.conv1.weight"):
            self.sd[key] = torch.randn(self.sd[key].shape)

    def convert(self, sd, preset="bevformer-tiny"):
        ckpt = os.path.join(self.tmp.name, "bevformer.pth")
        torch.save({"meta": {"epoch": 24}, "state_dict": sd}, ckpt)
        out = os.path.join(self.tmp.name, "model")
        result = subprocess.run([sys.executable, SCRIPT, ckpt, out, "--preset", preset],
                                capture_output=True, text=True)
        summary = json.loads(result.stdout) if result.stdout.strip() else None
        return result.returncode, summary, result.stderr, out

    def test_every_key_of_an_official_checkpoint_maps(self):
        rc, summary, stderr, out = self.convert(self.sd)
        self.assertEqual(rc, 0, stderr)
        with open(os.path.join(out, "config.json")) as f:
            self.assertEqual(json.load(f), {"preset": "bevformer-tiny"})
        tensors, metadata, _, _ = read_safetensors(os.path.join(out, "model.safetensors"))
        expected = convert_bevformer.expected_keys("bevformer-tiny")
        self.assertEqual(len(expected), 589)
        self.assertEqual(set(tensors), set(expected))
        for key, shape in expected.items():
            self.assertEqual(list(tensors[key].shape), shape, key)
        for key in (TINY_TSA, TINY_DECODER_SA, "img_backbone.conv1.weight"):
            self.assertTrue(torch.equal(tensors[key], self.sd[key]), key)
        # level_embeds: [4, 256] in the checkpoint, the one level's row kept.
        self.assertEqual(list(self.sd[TR + "level_embeds"].shape), [4, 256])
        self.assertEqual(list(tensors[TR + "level_embeds"].shape), [1, 256])
        self.assertTrue(torch.equal(tensors[TR + "level_embeds"], self.sd[TR + "level_embeds"][:1]))
        self.assertEqual(metadata["preset"], "bevformer-tiny")
        dropped = {d["key"]: d["reason"] for d in summary["dropped"]}
        self.assertEqual(len(dropped), 1 + sum(k.endswith(".num_batches_tracked") for k in self.sd))
        self.assertIn("training only", dropped["pts_bbox_head.code_weights"])
        self.assertEqual(summary["errors"], [])
        self.assertEqual(summary["counts"]["mapped"], 589)

    def test_left_over_missing_and_misshaped_keys_are_named(self):
        del self.sd[TINY_TSA]
        self.sd[TR + "encoder.layers.3.norms.0.weight"] = torch.zeros(256)
        self.sd["img_backbone.fc.weight"] = torch.zeros(1000, 2048)
        self.sd["pts_bbox_head.extra.num_batches_tracked"] = torch.tensor(1)
        self.sd[TR + "cams_embeds"] = torch.zeros(5, 256)
        rc, summary, stderr, out = self.convert(self.sd)
        self.assertEqual(rc, 1)
        self.assertFalse(os.path.exists(out))
        self.assertEqual(sorted(summary["errors"]), sorted([
            TINY_TSA + ": missing (BEVFormer's bevformer-tiny has it, shape [128, 512])",
            TR + "encoder.layers.3.norms.0.weight: not a key of BEVFormer's bevformer-tiny "
                 "(left over)",
            "img_backbone.fc.weight: not a key of BEVFormer's bevformer-tiny (left over)",
            "pts_bbox_head.extra.num_batches_tracked: not a key of BEVFormer's bevformer-tiny "
            "(left over)",
            TR + "cams_embeds: shape [5, 256], BEVFormer's bevformer-tiny has [6, 256]"]))
        self.assertIn("5 keys do not map onto bevformer-tiny; nothing written", stderr)
        self.assertIn("  " + TINY_TSA + ": missing", stderr)

    def test_small_and_base_backbones_cannot_be_mapped(self):
        # BEVFormer-small and -base: R101 with DCNv2 in stages 3 and 4 (conv2.conv_offset).
        for preset in ("bevformer-small", "bevformer-base"):
            sd = official_state_dict(preset)
            for stage, blocks in ((3, 23), (4, 3)):
                for b in range(blocks):
                    offset = f"img_backbone.layer{stage}.{b}.conv2.conv_offset."
                    sd[offset + "weight"] = torch.zeros(1).expand(27, 256 * 2 ** (stage - 3), 3, 3)
                    sd[offset + "bias"] = torch.zeros(27)
            _, summary, errors = convert_bevformer.convert_strict(sd, preset)
            self.assertEqual(len(errors), 2 * 26, preset)
            self.assertTrue(all(": cannot be mapped: deformable convolution (DCNv2)" in e
                                for e in errors), errors[0])
            self.assertIn("img_backbone.layer3.22.conv2.conv_offset.weight: cannot be mapped",
                          "\n".join(errors))
            self.assertEqual(summary["counts"]["mapped"],
                             len(convert_bevformer.expected_keys(preset)))

    def test_preset_excludes_the_shared_parts_options(self):
        result = subprocess.run([sys.executable, SCRIPT, "a.pth", "out", "--preset",
                                 "bevformer-tiny", "--allow-unknown"], capture_output=True,
                                text=True)
        self.assertEqual(result.returncode, 2)
        self.assertIn("--preset converts every key strictly", result.stderr)


if __name__ == "__main__":
    unittest.main()
