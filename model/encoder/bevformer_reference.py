#!/usr/bin/python3
"""BEVFormer's encoder computation in plain PyTorch, for equivalence tests of the C++ network.

Written from the operations of BEVFormer's published code (fundamentalvision/BEVFormer:
TemporalSelfAttention, SpatialCrossAttention with MSDeformableAttention3D, BEVFormerEncoder's
reference points and point_sampling, BEVFormerLayer's ('self_attn', 'norm', 'cross_attn', 'norm',
'ffn', 'norm'), PerceptionTransformer.get_bev_features' rotation and shift) and mmcv's
multi_scale_deformable_attn_pytorch, with its batch of one and its tensor layouts
(queue-major stacking, (num_query, bs, C) where it uses them). torchvision's rotate is called as
BEVFormer calls it. Weights are a dict of tensors under BEVFormer's own names.

    bevformer_reference.py layer OUT_DIR
    bevformer_reference.py network OUT_DIR [IMAGE_HEIGHT IMAGE_WIDTH]

`layer` writes OUT_DIR/bevformer_layer.safetensors for model/encoder/temporal_self_attention_test.cpp:
`config.*` (the sizes, as 0-d tensors), the weights of one encoder layer under
`layer.<BEVFormer name>`, the inputs under `input.*` and, per case, the reference outputs under
`<case>.*`. `network` writes OUT_DIR/bevformer_network.safetensors for
model/bevformer_network_test.cpp: the whole bevformer-tiny forward (BEVFormer.simple_test's
path: ResNet-50, FPN, BEVFormerHead, PerceptionTransformer, DetectionTransformerDecoder with box
refinement, NMSFreeCoder) on random weights (`weights.<BEVFormer name>`), six random images of
the given padded size (bevformer-tiny's 480 x 800 by default), a first frame and a second one
after a turn that reads the first frame's BEV map. Fixed seeds: the same file on every run.
Needs torch, torchvision and numpy.
"""

import json
import math
import os
import struct
import sys

import numpy as np
import torch
import torch.nn.functional as F
from torchvision.transforms.functional import rotate


# ---- mmcv's multi_scale_deformable_attn_pytorch --------------------------------------------

def multi_scale_deformable_attn(value, shapes, sampling_locations, attention_weights):
    """value [bs, S, heads, dh]; sampling_locations [bs, Q, heads, levels, points, 2] in [0, 1];
    attention_weights [bs, Q, heads, levels, points]. Returns [bs, Q, heads * dh]."""
    bs, _, heads, dh = value.shape
    _, nq, _, levels, points, _ = sampling_locations.shape
    value_list = value.split([h * w for h, w in shapes], dim=1)
    grids = 2 * sampling_locations - 1
    sampled = []
    for level, (h, w) in enumerate(shapes):
        v = value_list[level].flatten(2).transpose(1, 2).reshape(bs * heads, dh, h, w)
        g = grids[:, :, :, level].transpose(1, 2).flatten(0, 1)
        sampled.append(F.grid_sample(v, g, mode="bilinear", padding_mode="zeros",
                                     align_corners=False))
    weights = attention_weights.transpose(1, 2).reshape(bs * heads, 1, nq, levels * points)
    out = (torch.stack(sampled, dim=-2).flatten(-2) * weights).sum(-1).view(bs, heads * dh, nq)
    return out.transpose(1, 2).contiguous()


def linear(w, name, x):
    return F.linear(x, w[name + ".weight"], w[name + ".bias"])


# ---- TemporalSelfAttention.forward (batch_first, bs = 1, num_bev_queue = 2) ----------------

def temporal_self_attention(w, query, value, query_pos, reference_points, bev_h, bev_w, heads,
                            points):
    """query [1, Q, C]; value [2, Q, C] (queue-major) or None; reference_points [2, Q, 1, 2]."""
    if value is None:
        value = torch.cat([query, query], 0)
    identity = query
    query = query + query_pos
    bs, nq, _ = query.shape
    num_value = value.shape[1]
    query = torch.cat([value[0:1], query], -1)
    value = linear(w, "value_proj", value).reshape(2, num_value, heads, -1)
    offsets = linear(w, "sampling_offsets", query).view(bs, nq, heads, 2, 1, points, 2)
    weights = linear(w, "attention_weights", query).view(bs, nq, heads, 2, points).softmax(-1)
    weights = weights.view(bs, nq, heads, 2, 1, points)
    weights = weights.permute(3, 0, 1, 2, 4, 5).reshape(bs * 2, nq, heads, 1, points)
    offsets = offsets.permute(3, 0, 1, 2, 4, 5, 6).reshape(bs * 2, nq, heads, 1, points, 2)
    normalizer = torch.tensor([[bev_w, bev_h]], dtype=query.dtype)
    locations = (reference_points[:, :, None, :, None, :]
                 + offsets / normalizer[None, None, None, :, None, :])
    out = multi_scale_deformable_attn(value, [(bev_h, bev_w)], locations, weights)
    out = out.permute(1, 2, 0)
    out = (out[..., :bs] + out[..., bs:]) / 2
    out = out.permute(2, 0, 1)
    return linear(w, "output_proj", out) + identity


# ---- SpatialCrossAttention + MSDeformableAttention3D (bs = 1) -------------------------------

def deformable_attention_3d(w, query, value, reference_points, shapes, heads, points):
    bs, nq, _ = query.shape
    levels = len(shapes)
    value = linear(w, "value_proj", value).view(bs, value.shape[1], heads, -1)
    offsets = linear(w, "sampling_offsets", query).view(bs, nq, heads, levels, points, 2)
    weights = linear(w, "attention_weights", query).view(bs, nq, heads, levels * points)
    weights = weights.softmax(-1).view(bs, nq, heads, levels, points)
    normalizer = torch.tensor([[wd, h] for h, wd in shapes], dtype=query.dtype)
    anchors = reference_points.shape[2]
    reference_points = reference_points[:, :, None, None, None, :, :]
    offsets = offsets / normalizer[None, None, None, :, None, :]
    offsets = offsets.view(bs, nq, heads, levels, points // anchors, anchors, 2)
    locations = (reference_points + offsets).view(bs, nq, heads, levels, points, 2)
    return multi_scale_deformable_attn(value, shapes, locations, weights)


def spatial_cross_attention(w, query, feats, reference_points_cam, bev_mask, shapes, heads,
                            points):
    """query [1, Q, C]; feats [cams, S, 1, C]; reference_points_cam [cams, 1, Q, D, 2];
    bev_mask [cams, 1, Q, D]. No positional encoding (BEVFormerLayer passes none)."""
    inp_residual = query
    slots = torch.zeros_like(query)
    bs, nq, c = query.shape
    cams = feats.shape[0]
    anchors = reference_points_cam.shape[3]
    indexes = [mask[0].sum(-1).nonzero().squeeze(-1) for mask in bev_mask]
    max_len = max(len(i) for i in indexes)
    queries_rebatch = query.new_zeros([bs, cams, max_len, c])
    reference_rebatch = reference_points_cam.new_zeros([bs, cams, max_len, anchors, 2])
    for i, index in enumerate(indexes):
        queries_rebatch[0, i, :len(index)] = query[0, index]
        reference_rebatch[0, i, :len(index)] = reference_points_cam[i][0, index]
    value = feats.permute(2, 0, 1, 3).reshape(bs * cams, feats.shape[1], c)
    out = deformable_attention_3d(
        {k[len("deformable_attention."):]: v for k, v in w.items()
         if k.startswith("deformable_attention.")},
        queries_rebatch.view(bs * cams, max_len, c), value,
        reference_rebatch.view(bs * cams, max_len, anchors, 2), shapes, heads, points)
    out = out.view(bs, cams, max_len, c)
    for i, index in enumerate(indexes):
        slots[0, index] += out[0, i, :len(index)]
    count = (bev_mask.sum(-1) > 0).permute(1, 2, 0).sum(-1).clamp(min=1.0)
    slots = slots / count[..., None]
    return linear(w, "output_proj", slots) + inp_residual


# ---- BEVFormerEncoder's geometry ------------------------------------------------------------

def reference_points_3d(bev_h, bev_w, z, anchors):
    zs = torch.linspace(0.5, z - 0.5, anchors).view(-1, 1, 1).expand(anchors, bev_h, bev_w) / z
    xs = torch.linspace(0.5, bev_w - 0.5, bev_w).view(1, 1, bev_w).expand(anchors, bev_h, bev_w) / bev_w
    ys = torch.linspace(0.5, bev_h - 0.5, bev_h).view(1, bev_h, 1).expand(anchors, bev_h, bev_w) / bev_h
    ref_3d = torch.stack((xs, ys, zs), -1).permute(0, 3, 1, 2).flatten(2).permute(0, 2, 1)
    return ref_3d[None]


def reference_points_2d(bev_h, bev_w):
    ref_y, ref_x = torch.meshgrid(torch.linspace(0.5, bev_h - 0.5, bev_h),
                                  torch.linspace(0.5, bev_w - 0.5, bev_w), indexing="ij")
    ref_2d = torch.stack((ref_x.reshape(-1)[None] / bev_w, ref_y.reshape(-1)[None] / bev_h), -1)
    return ref_2d.unsqueeze(2)  # [1, HW, 1, 2]


def point_sampling(ref_3d, pc_range, lidar2img, img_h, img_w):
    """ref_3d [1, D, Q, 3]; lidar2img [1, cams, 4, 4]. Returns ([cams, 1, Q, D, 2], [cams, 1, Q, D])."""
    ref = ref_3d.clone()
    ref[..., 0:1] = ref[..., 0:1] * (pc_range[3] - pc_range[0]) + pc_range[0]
    ref[..., 1:2] = ref[..., 1:2] * (pc_range[4] - pc_range[1]) + pc_range[1]
    ref[..., 2:3] = ref[..., 2:3] * (pc_range[5] - pc_range[2]) + pc_range[2]
    ref = torch.cat((ref, torch.ones_like(ref[..., :1])), -1).permute(1, 0, 2, 3)
    d, b, nq = ref.shape[:3]
    cams = lidar2img.shape[1]
    ref = ref.view(d, b, 1, nq, 4).repeat(1, 1, cams, 1, 1).unsqueeze(-1)
    l2i = lidar2img.view(1, b, cams, 1, 4, 4).repeat(d, 1, 1, nq, 1, 1)
    cam = torch.matmul(l2i.float(), ref.float()).squeeze(-1)
    eps = 1e-5
    mask = cam[..., 2:3] > eps
    cam = cam[..., 0:2] / torch.maximum(cam[..., 2:3], torch.ones_like(cam[..., 2:3]) * eps)
    cam[..., 0] /= img_w
    cam[..., 1] /= img_h
    mask = (mask & (cam[..., 1:2] > 0.0) & (cam[..., 1:2] < 1.0) & (cam[..., 0:1] < 1.0)
            & (cam[..., 0:1] > 0.0))
    mask = torch.nan_to_num(mask)
    return cam.permute(2, 1, 3, 0, 4), mask.permute(2, 1, 3, 0, 4).squeeze(-1)


# ---- PerceptionTransformer.get_bev_features: the shift and the rotated previous map ---------

def can_bus_motion(prev_pose, cur_pose):
    """BEVFormer's can_bus entries from two ego poses (x, y, yaw rad) in the global frame, as
    its dataset and detector make them: [0:2] the global translation since the previous frame,
    [-2] the current patch angle (yaw in degrees, in [0, 360), as radians), [-1] the change of
    the patch angle in degrees."""
    def patch_angle(yaw):
        a = yaw / np.pi * 180
        return a + 360 if a < 0 else a
    dx, dy = cur_pose[0] - prev_pose[0], cur_pose[1] - prev_pose[1]
    return dx, dy, patch_angle(cur_pose[2]) / 180 * np.pi, patch_angle(cur_pose[2]) - patch_angle(prev_pose[2])


def bev_shift(dx, dy, ego_angle_rad, bev_h, bev_w, pc_range):
    real_h, real_w = pc_range[4] - pc_range[1], pc_range[3] - pc_range[0]
    grid_length_y, grid_length_x = real_h / bev_h, real_w / bev_w
    delta_x, delta_y = np.array([dx]), np.array([dy])
    ego_angle = np.array([ego_angle_rad / np.pi * 180])
    translation_length = np.sqrt(delta_x ** 2 + delta_y ** 2)
    translation_angle = np.arctan2(delta_y, delta_x) / np.pi * 180
    bev_angle = ego_angle - translation_angle
    shift_y = translation_length * np.cos(bev_angle / 180 * np.pi) / grid_length_y / bev_h
    shift_x = translation_length * np.sin(bev_angle / 180 * np.pi) / grid_length_x / bev_w
    return torch.from_numpy(np.stack([shift_x, shift_y])).float().permute(1, 0)  # [1, 2]


def rotate_prev_bev(prev_bev, angle_deg, bev_h, bev_w, rotate_center):
    """prev_bev [HW, 1, C] -> rotated, as get_bev_features rotates it."""
    tmp = prev_bev[:, 0].reshape(bev_h, bev_w, -1).permute(2, 0, 1)
    tmp = rotate(tmp, float(angle_deg), center=list(rotate_center))
    return tmp.permute(1, 2, 0).reshape(bev_h * bev_w, 1, -1)


# ---- BEVFormerEncoder.forward + BEVFormerLayer.forward (bs = 1) -----------------------------

def encoder(layers, bev_query, bev_pos, feats, shapes, lidar2img, img_hw, cfg, prev_bev=None,
            shift=None):
    """bev_query, bev_pos [Q, 1, C]; prev_bev [Q, 1, C] already rotated, or None; shift [1, 2]
    (zeros without history). Returns [1, Q, C]."""
    bev_h, bev_w, pc_range = cfg["bev_h"], cfg["bev_w"], cfg["pc_range"]
    ref_3d = reference_points_3d(bev_h, bev_w, pc_range[5] - pc_range[2], cfg["pillar_points"])
    ref_2d = reference_points_2d(bev_h, bev_w)
    reference_points_cam, bev_mask = point_sampling(ref_3d, pc_range, lidar2img, *img_hw)
    shift_ref_2d = ref_2d  # BEVFormer's published code aliases: ref_2d is shifted too
    shift_ref_2d += (shift if shift is not None else torch.zeros(1, 2))[:, None, None, :]
    bev_query = bev_query.permute(1, 0, 2)
    bev_pos = bev_pos.permute(1, 0, 2)
    bs, len_bev, levels, _ = ref_2d.shape
    if prev_bev is not None:
        prev_bev = prev_bev.permute(1, 0, 2)
        prev_bev = torch.stack([prev_bev, bev_query], 1).reshape(bs * 2, len_bev, -1)
        hybrid_ref_2d = torch.stack([shift_ref_2d, ref_2d], 1).reshape(bs * 2, len_bev, levels, 2)
    else:
        hybrid_ref_2d = torch.stack([ref_2d, ref_2d], 1).reshape(bs * 2, len_bev, levels, 2)
    for w in layers:
        bev_query = encoder_layer(w, bev_query, bev_pos, prev_bev, hybrid_ref_2d, feats, shapes,
                                  reference_points_cam, bev_mask, cfg)
    return bev_query


def sub(w, prefix):
    return {k[len(prefix):]: v for k, v in w.items() if k.startswith(prefix)}


def encoder_layer(w, query, bev_pos, prev_bev, ref_2d, feats, shapes, reference_points_cam,
                  bev_mask, cfg):
    c = query.shape[-1]
    query = temporal_self_attention(sub(w, "attentions.0."), query, prev_bev, bev_pos, ref_2d,
                                    cfg["bev_h"], cfg["bev_w"], cfg["tsa_heads"], cfg["tsa_points"])
    query = F.layer_norm(query, (c,), w["norms.0.weight"], w["norms.0.bias"])
    query = spatial_cross_attention(sub(w, "attentions.1."), query, feats, reference_points_cam,
                                    bev_mask, shapes, cfg["sca_heads"], cfg["sca_points"])
    query = F.layer_norm(query, (c,), w["norms.1.weight"], w["norms.1.bias"])
    hidden = F.relu(linear(w, "ffns.0.layers.0.0", query))
    query = query + linear(w, "ffns.0.layers.1", hidden)
    return F.layer_norm(query, (c,), w["norms.2.weight"], w["norms.2.bias"])


# ---- Fixture ---------------------------------------------------------------------------------

def write_safetensors(path, tensors):
    """Minimal safetensors writer (F32, F64 and I64 only): header keys sorted, data in the same
    order."""
    header, blobs, offset = {}, [], 0
    for name in sorted(tensors):
        t = tensors[name].detach().contiguous()
        dtype, np_dtype = {torch.float32: ("F32", "<f4"), torch.float64: ("F64", "<f8"),
                           torch.int64: ("I64", "<i8")}[t.dtype]
        blob = t.numpy().astype(np_dtype).tobytes()
        header[name] = {"dtype": dtype, "shape": list(t.shape),
                        "data_offsets": [offset, offset + len(blob)]}
        blobs.append(blob)
        offset += len(blob)
    text = json.dumps(header, separators=(",", ":")).encode("utf-8")
    text += b" " * ((8 - len(text) % 8) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(text)))
        f.write(text)
        for blob in blobs:
            f.write(blob)


def random_layer_weights(cfg, generator):
    c, f = cfg["embed_dims"], cfg["ffn_dims"]
    th, tp = cfg["tsa_heads"], cfg["tsa_points"]
    sh, sp, levels = cfg["sca_heads"], cfg["sca_points"], cfg["levels"]
    shapes = {
        "attentions.0.sampling_offsets": (2 * th * tp * 2, 2 * c),
        "attentions.0.attention_weights": (2 * th * tp, 2 * c),
        "attentions.0.value_proj": (c, c),
        "attentions.0.output_proj": (c, c),
        "attentions.1.deformable_attention.sampling_offsets": (sh * levels * sp * 2, c),
        "attentions.1.deformable_attention.attention_weights": (sh * levels * sp, c),
        "attentions.1.deformable_attention.value_proj": (c, c),
        "attentions.1.output_proj": (c, c),
        "ffns.0.layers.0.0": (f, c),
        "ffns.0.layers.1": (c, f),
    }
    w = {}
    for name, (out, inp) in shapes.items():
        w[name + ".weight"] = torch.randn(out, inp, generator=generator) / math.sqrt(inp)
        w[name + ".bias"] = torch.randn(out, generator=generator) * 0.1
    # Offsets of a few cells, like trained ones (the init's grid is 1..points cells).
    for name in ("attentions.0.sampling_offsets", "attentions.1.deformable_attention.sampling_offsets"):
        w[name + ".weight"] *= 0.5
        w[name + ".bias"] = torch.randn(w[name + ".bias"].shape, generator=generator) * 2.0
    for i in range(3):
        w[f"norms.{i}.weight"] = 1 + 0.1 * torch.randn(c, generator=generator)
        w[f"norms.{i}.bias"] = 0.1 * torch.randn(c, generator=generator)
    return w


def camera_rig(cams, img_h, img_w):
    """lidar2img [1, cams, 4, 4]: pinhole cameras at 1.5 m, yawed 360/cams apart (from 0.1 rad),
    looking out horizontally (camera z forward, x right, y down). The odd yaw offset and focal
    length keep the image borders off the BEV cells' exact diagonals, where a rounding would
    decide whether a pillar is seen."""
    mats = []
    for i in range(cams):
        yaw = 0.1 + 2 * np.pi * i / cams
        forward = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        right = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
        down = np.array([0.0, 0.0, -1.0])
        r = np.stack([right, down, forward])  # rows: camera axes in the lidar frame
        t = -r @ np.array([0.0, 0.0, 1.5])
        f = 0.43 * img_w
        k = np.array([[f, 0, img_w / 2.0], [0, f, img_h / 2.0], [0, 0, 1]])
        m = np.eye(4)
        m[:3, :3] = k @ r
        m[:3, 3] = k @ t
        mats.append(m)
    return torch.tensor(np.stack(mats)[None], dtype=torch.float32)


LAYER_CFG = {"bev_h": 20, "bev_w": 24, "embed_dims": 64, "ffn_dims": 128, "tsa_heads": 8,
             "tsa_points": 4, "sca_heads": 8, "sca_points": 8, "pillar_points": 4, "levels": 1,
             "cams": 6, "image_height": 128, "image_width": 224, "feat_h": 8, "feat_w": 14,
             "pc_range": [-51.2, -51.2, -5.0, 51.2, 51.2, 3.0], "rotate_center": [10.0, 8.0]}
# Previous and current ego poses (x, y, yaw rad) in the global frame: a turn to the left while
# moving; yaws on both sides of 0 so the patch angles wrap as BEVFormer's do.
PREV_POSE = (412.25, 1180.5, -0.05)
TURN_POSE = (414.0, 1181.75, 0.19)


def write_layer_fixture(out_dir):
    cfg = LAYER_CFG
    g = torch.Generator().manual_seed(24)
    c, q = cfg["embed_dims"], cfg["bev_h"] * cfg["bev_w"]
    w = random_layer_weights(cfg, g)
    bev_query = torch.randn(q, 1, c, generator=g)
    bev_pos = torch.randn(q, 1, c, generator=g) * 0.5
    prev_bev = torch.randn(q, 1, c, generator=g)
    shapes = [(cfg["feat_h"], cfg["feat_w"])]
    feats = torch.randn(cfg["cams"], shapes[0][0] * shapes[0][1], 1, c, generator=g)
    lidar2img = camera_rig(cfg["cams"], cfg["image_height"], cfg["image_width"])
    img_hw = (cfg["image_height"], cfg["image_width"])
    out = {f"layer.{k}": v for k, v in w.items()}
    out.update({f"config.{k}": torch.tensor(v) for k, v in cfg.items()
                if isinstance(v, int)})
    out.update({"input.bev_query": bev_query[:, 0], "input.bev_pos": bev_pos[:, 0],
                "input.prev_bev": prev_bev[:, 0], "input.features": feats[:, :, 0],
                "input.lidar2img": lidar2img[0],
                "input.prev_pose": torch.tensor(PREV_POSE, dtype=torch.float32),
                "input.cur_pose": torch.tensor(TURN_POSE, dtype=torch.float32)})
    dx, dy, ego_angle, dyaw = can_bus_motion(PREV_POSE, TURN_POSE)
    shift = bev_shift(dx, dy, ego_angle, cfg["bev_h"], cfg["bev_w"], cfg["pc_range"])
    rotated = rotate_prev_bev(prev_bev, dyaw, cfg["bev_h"], cfg["bev_w"], cfg["rotate_center"])
    ref_2d = reference_points_2d(cfg["bev_h"], cfg["bev_w"])

    # TSA alone: without history ([q, q], no shift), with a previous map (rotated, shifted).
    tsa = sub(w, "attentions.0.")
    args = (cfg["bev_h"], cfg["bev_w"], cfg["tsa_heads"], cfg["tsa_points"])
    query = bev_query.permute(1, 0, 2)
    pos = bev_pos.permute(1, 0, 2)
    out["tsa_no_prev.output"] = temporal_self_attention(
        tsa, query, None, pos, torch.cat([ref_2d, ref_2d]), *args)[0]
    shifted = ref_2d + shift[:, None, None, :]
    value = torch.stack([rotated.permute(1, 0, 2), query], 1).reshape(2, q, c)
    out["tsa_turn.output"] = temporal_self_attention(
        tsa, query, value, pos, torch.cat([shifted, shifted]), *args)[0]
    out["tsa_turn.rotated_prev"] = rotated[:, 0]
    out["tsa_turn.shift"] = shift[0]

    # Two encoder layers (the same weights) over a query: without and with the previous map.
    layers = [w, w]
    out["layer_no_prev.output"] = encoder(layers, bev_query, bev_pos, feats, shapes, lidar2img,
                                          img_hw, cfg)[0]
    out["layer_turn.output"] = encoder(layers, bev_query, bev_pos, feats, shapes, lidar2img,
                                       img_hw, cfg, prev_bev=rotated, shift=shift)[0]
    os.makedirs(out_dir, exist_ok=True)
    write_safetensors(os.path.join(out_dir, "bevformer_layer.safetensors"), out)


# ---- The whole bevformer-tiny network (BEVFormer.simple_test, batch of one) ---------------

TINY = {"bev_h": 50, "bev_w": 50, "embed_dims": 256, "ffn_dims": 512, "tsa_heads": 8,
        "tsa_points": 4, "sca_heads": 8, "sca_points": 8, "pillar_points": 4, "levels": 1,
        "encoder_layers": 3, "decoder_layers": 6, "queries": 900, "classes": 10, "cams": 6,
        "decoder_heads": 8, "decoder_points": 4, "max_num": 300,
        "pc_range": [-51.2, -51.2, -5.0, 51.2, 51.2, 3.0],
        "post_center_range": [-61.2, -61.2, -10.0, 61.2, 61.2, 10.0],
        "rotate_center": [100, 100]}


def inverse_sigmoid(x, eps=1e-5):
    x = x.clamp(min=0, max=1)
    return torch.log(x.clamp(min=eps) / (1 - x).clamp(min=eps))


def image_features(w, images):
    """images [N, 3, H, W] -> the FPN's one level [N, C, h, w] (ResNet-50 C5, mmdet FPN with
    one input and one output)."""
    import torchvision
    net = torchvision.models.resnet50()
    net.load_state_dict({k[len("img_backbone."):]: v for k, v in w.items()
                         if k.startswith("img_backbone.")}, strict=False)
    net.eval()
    x = net.maxpool(net.relu(net.bn1(net.conv1(images))))
    x = net.layer4(net.layer3(net.layer2(net.layer1(x))))
    lateral = F.conv2d(x, w["img_neck.lateral_convs.0.conv.weight"],
                       w["img_neck.lateral_convs.0.conv.bias"])
    return F.conv2d(lateral, w["img_neck.fpn_convs.0.conv.weight"],
                    w["img_neck.fpn_convs.0.conv.bias"], padding=1)


def learned_positional_encoding(w, bev_h, bev_w):
    x_embed = w["pts_bbox_head.positional_encoding.col_embed.weight"][torch.arange(bev_w)]
    y_embed = w["pts_bbox_head.positional_encoding.row_embed.weight"][torch.arange(bev_h)]
    pos = torch.cat((x_embed.unsqueeze(0).repeat(bev_h, 1, 1),
                     y_embed.unsqueeze(1).repeat(1, bev_w, 1)), dim=-1)
    return pos.permute(2, 0, 1).unsqueeze(0)  # [1, C, h, w]


def can_bus_mlp(w, can_bus):
    tr = "pts_bbox_head.transformer.can_bus_mlp."
    x = F.relu(linear(w, tr + "0", can_bus))
    x = F.relu(linear(w, tr + "2", x))
    return F.layer_norm(x, (x.shape[-1],), w[tr + "norm.weight"], w[tr + "norm.bias"])


def mmcv_multihead_attention(w, query, query_pos, heads):
    """mmcv MultiheadAttention (batch_first=False): q = k = query + pos, v = query."""
    identity = query
    q = query + query_pos
    out = F.multi_head_attention_forward(
        q, q, query, q.shape[-1], heads, w["attn.in_proj_weight"], w["attn.in_proj_bias"],
        None, None, False, 0.0, w["attn.out_proj.weight"], w["attn.out_proj.bias"],
        training=False, need_weights=False)[0]
    return identity + out


def custom_ms_deformable_attention(w, query, value, query_pos, reference_points, shapes, heads,
                                   points):
    """query [Q, 1, C], value [S, 1, C] (batch_first=False); reference_points [1, Q, 1, 2]."""
    identity = query
    query = (query + query_pos).permute(1, 0, 2)
    value = value.permute(1, 0, 2)
    bs, nq, _ = query.shape
    levels = len(shapes)
    value = linear(w, "value_proj", value).view(bs, value.shape[1], heads, -1)
    offsets = linear(w, "sampling_offsets", query).view(bs, nq, heads, levels, points, 2)
    weights = linear(w, "attention_weights", query).view(bs, nq, heads, levels * points)
    weights = weights.softmax(-1).view(bs, nq, heads, levels, points)
    normalizer = torch.tensor([[wd, h] for h, wd in shapes], dtype=query.dtype)
    locations = (reference_points[:, :, None, :, None, :]
                 + offsets / normalizer[None, None, None, :, None, :])
    out = multi_scale_deformable_attn(value, shapes, locations, weights)
    out = linear(w, "output_proj", out).permute(1, 0, 2)
    return out + identity


def decoder(w, query, query_pos, bev, reference_points, cfg):
    """DetectionTransformerDecoder with box refinement. query, query_pos [Q, 1, C]; bev [S, 1, C];
    reference_points [1, Q, 3]. Returns (hidden states [L, Q, 1, C], references [L, 1, Q, 3])."""
    c = query.shape[-1]
    shapes = [(cfg["bev_h"], cfg["bev_w"])]
    output, states, references = query, [], []
    for lid in range(cfg["decoder_layers"]):
        lw = sub(w, f"pts_bbox_head.transformer.decoder.layers.{lid}.")
        ref_input = reference_points[..., :2].unsqueeze(2)
        x = mmcv_multihead_attention(sub(lw, "attentions.0."), output, query_pos,
                                     cfg["decoder_heads"])
        x = F.layer_norm(x, (c,), lw["norms.0.weight"], lw["norms.0.bias"])
        x = custom_ms_deformable_attention(sub(lw, "attentions.1."), x, bev, query_pos, ref_input,
                                           shapes, cfg["decoder_heads"], cfg["decoder_points"])
        x = F.layer_norm(x, (c,), lw["norms.1.weight"], lw["norms.1.bias"])
        x = x + linear(lw, "ffns.0.layers.1", F.relu(linear(lw, "ffns.0.layers.0.0", x)))
        output = F.layer_norm(x, (c,), lw["norms.2.weight"], lw["norms.2.bias"])
        out_b = output.permute(1, 0, 2)
        tmp = reg_branch(w, lid, out_b)
        new_reference = torch.zeros_like(reference_points)
        new_reference[..., :2] = tmp[..., :2] + inverse_sigmoid(reference_points[..., :2])
        new_reference[..., 2:3] = tmp[..., 4:5] + inverse_sigmoid(reference_points[..., 2:3])
        reference_points = new_reference.sigmoid()
        states.append(output)
        references.append(reference_points)
    return torch.stack(states), torch.stack(references)


def cls_branch(w, lid, x):
    b = f"pts_bbox_head.cls_branches.{lid}."
    c = x.shape[-1]
    x = F.relu(F.layer_norm(linear(w, b + "0", x), (c,), w[b + "1.weight"], w[b + "1.bias"]))
    x = F.relu(F.layer_norm(linear(w, b + "3", x), (c,), w[b + "4.weight"], w[b + "4.bias"]))
    return linear(w, b + "6", x)


def reg_branch(w, lid, x):
    b = f"pts_bbox_head.reg_branches.{lid}."
    return linear(w, b + "4", F.relu(linear(w, b + "2", F.relu(linear(w, b + "0", x)))))


def nms_free_decode(cls_scores, bbox_preds, cfg):
    """NMSFreeCoder.decode_single: [Q, classes], [Q, 10] -> boxes [K, 9], scores, labels, and
    the query each came from."""
    scores, indexes = cls_scores.sigmoid().view(-1).topk(cfg["max_num"])
    labels = indexes % cfg["classes"]
    queries = torch.div(indexes, cfg["classes"], rounding_mode="floor")
    bbox_preds = bbox_preds[queries]
    rot = torch.atan2(bbox_preds[..., 6:7], bbox_preds[..., 7:8])
    boxes = torch.cat([bbox_preds[..., 0:2], bbox_preds[..., 4:5], bbox_preds[..., 2:3].exp(),
                       bbox_preds[..., 3:4].exp(), bbox_preds[..., 5:6].exp(), rot,
                       bbox_preds[..., 8:10]], dim=-1)
    r = torch.tensor(cfg["post_center_range"])
    mask = (boxes[..., :3] >= r[:3]).all(1) & (boxes[..., :3] <= r[3:]).all(1)
    return boxes[mask], scores[mask], labels[mask], queries[mask]


def network_forward(w, features, lidar2img, img_hw, can_bus, cfg, prev_bev=None):
    """One frame. features [N, C, h, w]; can_bus [18] float64, BEVFormer's after forward_test's
    prev-delta step (bevformer_can_bus); prev_bev [1, HW, C] or None. As get_bev_features, the
    shift and the rotation come from can_bus in float64 and the MLP reads it in float32. Returns
    (bev [1, HW, C], boxes in the LiDAR frame, scores, labels, queries)."""
    bev_h, bev_w, c = cfg["bev_h"], cfg["bev_w"], cfg["embed_dims"]
    tr = "pts_bbox_head.transformer."
    bev_queries = w["pts_bbox_head.bev_embedding.weight"].unsqueeze(1)  # [HW, 1, C]
    bev_pos = learned_positional_encoding(w, bev_h, bev_w).flatten(2).permute(2, 0, 1)
    shift = bev_shift(can_bus[0].item(), can_bus[1].item(), can_bus[-2].item(), bev_h, bev_w,
                      cfg["pc_range"])
    if prev_bev is not None:
        prev = rotate_prev_bev(prev_bev.permute(1, 0, 2), can_bus[-1].item(), bev_h, bev_w,
                               cfg["rotate_center"])
    else:
        prev = None
    bev_queries = bev_queries + can_bus_mlp(w, can_bus.float().view(1, 18))[None, :, :]
    h, wd = features.shape[-2:]
    feat = features.view(1, cfg["cams"], c, h, wd).flatten(3).permute(1, 0, 3, 2)
    feat = feat + w[tr + "cams_embeds"][:, None, None, :]
    feat = feat + w[tr + "level_embeds"][None, None, 0:1, :]
    feat = feat.permute(0, 2, 1, 3)  # [cams, hw, 1, C]
    layers = [sub(w, tr + f"encoder.layers.{n}.") for n in range(cfg["encoder_layers"])]
    bev = encoder(layers, bev_queries, bev_pos, feat, [(h, wd)], lidar2img, img_hw, cfg,
                  prev_bev=prev, shift=shift)  # [1, HW, C]
    query_pos, query = torch.split(w["pts_bbox_head.query_embedding.weight"], c, dim=1)
    query_pos, query = query_pos.unsqueeze(0), query.unsqueeze(0)
    reference_points = linear(w, tr + "reference_points", query_pos).sigmoid()
    states, references = decoder(w, query.permute(1, 0, 2), query_pos.permute(1, 0, 2),
                                 bev.permute(1, 0, 2), reference_points, cfg)
    last = cfg["decoder_layers"] - 1
    hs = states[last].permute(1, 0, 2)  # [1, Q, C]
    reference = inverse_sigmoid(references[last - 1])
    outputs_class = cls_branch(w, last, hs)
    tmp = reg_branch(w, last, hs)
    tmp[..., 0:2] = (tmp[..., 0:2] + reference[..., 0:2]).sigmoid()
    tmp[..., 4:5] = (tmp[..., 4:5] + reference[..., 2:3]).sigmoid()
    pc = cfg["pc_range"]
    tmp[..., 0:1] = tmp[..., 0:1] * (pc[3] - pc[0]) + pc[0]
    tmp[..., 1:2] = tmp[..., 1:2] * (pc[4] - pc[1]) + pc[1]
    tmp[..., 4:5] = tmp[..., 4:5] * (pc[5] - pc[2]) + pc[2]
    return (bev, *nms_free_decode(outputs_class[0], tmp[0], cfg))


def random_network_weights(cfg, generator):
    """BEVFormer-tiny's keys (tools/convert's expected_keys, level_embeds with its four rows),
    random: kaiming-scaled convolutions, BatchNorms near identity, 1/sqrt(fan_in) linears."""
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..",
                                    "tools", "convert"))
    import convert_bevformer
    w = {}
    for key, shape in convert_bevformer.expected_keys("bevformer-tiny").items():
        shape = convert_bevformer.checkpoint_shape(key, shape)
        if key.endswith("running_var"):
            w[key] = 0.5 + torch.rand(shape, generator=generator)
        elif key.endswith("running_mean") or (key.endswith(".bias") and "bn" in key):
            w[key] = 0.1 * torch.randn(shape, generator=generator)
        elif len(shape) == 4:
            fan_in = shape[1] * shape[2] * shape[3]
            w[key] = torch.randn(shape, generator=generator) * math.sqrt(2.0 / fan_in)
        elif len(shape) == 2 and not key.endswith("embeds") and "embed" not in key:
            w[key] = torch.randn(shape, generator=generator) / math.sqrt(shape[1])
        elif len(shape) == 2:
            w[key] = torch.randn(shape, generator=generator)
        elif key.endswith(".weight") and ("norm" in key or "bn" in key or "downsample.1" in key
                                          or ".1.weight" in key or ".4.weight" in key):
            w[key] = 1 + 0.1 * torch.randn(shape, generator=generator)
        else:
            w[key] = 0.1 * torch.randn(shape, generator=generator)
    for key in w:  # offsets of a few cells, as trained ones
        if key.endswith("sampling_offsets.bias"):
            w[key] = 2.0 * torch.randn(w[key].shape, generator=generator)
    return w


# nuScenes' nominal LIDAR_TOP mounting (ModelConfig's default lidar_to_ego): 0.94 m ahead of the
# ego origin, 1.84 m up, turned by -90 degrees about z (LiDAR x to the ego's right).
LIDAR2EGO_TRANSLATION = (0.943713, 0.0, 1.84023)
LIDAR2EGO_ROTATION = (math.cos(-math.pi / 4), 0.0, 0.0, math.sin(-math.pi / 4))  # w, x, y, z
# Ego poses (x, y, z, yaw rad) in the global frame for the network's two frames: a left turn of
# 13.75 degrees across yaw 0 while moving 2.1 m and climbing 4 cm.
EGO_POSES = ((412.25, 1180.5, 0.61, -0.05), (414.0, 1181.75, 0.65, 0.19))


def quaternion_matrix(q):
    """pyquaternion's rotation_matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def matrix_quaternion(r):
    """The unit quaternion (w, x, y, z, w >= 0) of a rotation matrix."""
    t = np.trace(r)
    if t > 0:
        s = 2 * np.sqrt(1 + t)
        q = [s / 4, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2 * np.sqrt(1 + r[i, i] - r[j, j] - r[k, k])
        q = [0.0] * 4
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = s / 4
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    q = np.array(q)
    return q if q[0] >= 0 else -q


def rigid(rotation, translation):
    m = np.eye(4)
    m[:3, :3] = rotation
    m[:3, 3] = translation
    return m


def lidar2ego_matrix():
    return rigid(quaternion_matrix(LIDAR2EGO_ROTATION), LIDAR2EGO_TRANSLATION)


def yaw_quaternion(yaw):
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


def ego_rig(cams, img_h, img_w):
    """The cameras as a server's client sends them: cam_to_ego [cams, 7] (translation, then the
    quaternion w, x, y, z) and intrinsics [cams, 3, 3]. Their optical centres sit 1.5 m above the
    LiDAR, yawed 360/cams apart from 0.1 rad off the LiDAR's x axis, looking out horizontally
    (camera z forward, x right, y down): the odd yaw offset and focal length keep the image
    borders off the BEV cells' exact diagonals, where a rounding would decide whether a pillar
    is seen."""
    poses, intrinsics = [], []
    for i in range(cams):
        yaw = 0.1 + 2 * np.pi * i / cams
        forward = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        right = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
        down = np.array([0.0, 0.0, -1.0])
        cam2lidar = rigid(np.stack([right, down, forward], 1), [0.0, 0.0, 1.5])
        cam2ego = lidar2ego_matrix() @ cam2lidar
        poses.append(np.concatenate([cam2ego[:3, 3], matrix_quaternion(cam2ego[:3, :3])]))
        f = 0.43 * img_w
        intrinsics.append(np.array([[f, 0, img_w / 2.0], [0, f, img_h / 2.0], [0, 0, 1]]))
    return np.stack(poses), np.stack(intrinsics)


def bevformer_lidar2img(cam_to_ego, intrinsics):
    """lidar2img [1, cams, 4, 4] as BEVFormer's NuScenesDataset.get_data_info builds it from the
    info file's sensor2lidar (nuScenes' converter: camera -> ego -> LiDAR at one ego pose) and
    cam_intrinsic."""
    lidar2ego = lidar2ego_matrix()
    mats = []
    for pose, intrinsic in zip(cam_to_ego, intrinsics):
        sensor2lidar = np.linalg.inv(lidar2ego) @ rigid(quaternion_matrix(pose[3:]), pose[:3])
        lidar2cam_r = np.linalg.inv(sensor2lidar[:3, :3])
        lidar2cam_t = sensor2lidar[:3, 3] @ lidar2cam_r.T
        lidar2cam_rt = np.eye(4)
        lidar2cam_rt[:3, :3] = lidar2cam_r.T
        lidar2cam_rt[3, :3] = -lidar2cam_t
        viewpad = np.eye(4)
        viewpad[:3, :3] = intrinsic
        mats.append(viewpad @ lidar2cam_rt.T)
    return torch.tensor(np.stack(mats)[None], dtype=torch.float32)


def bevformer_can_bus(signals, pose, prev_pose):
    """can_bus [18] float64 as BEVFormer's get_data_info fills it (ego2global translation in
    [0:3], its rotation in [3:7], the pose message's accel, rotation_rate and vel in [7:16], the
    patch angle in radians in [-2] and degrees in [-1]) and then BEVFormer.forward_test's
    prev-delta step: with a previous frame, [0:3] and [-1] minus the previous frame's; without
    one, zeros."""
    def filled(p):
        can = np.zeros(18)
        can[:3] = p[:3]
        can[3:7] = yaw_quaternion(p[3])
        can[7:16] = signals
        patch_angle = p[3] / np.pi * 180  # quaternion_yaw of a rotation about z
        if patch_angle < 0:
            patch_angle += 360
        can[-2] = patch_angle / 180 * np.pi
        can[-1] = patch_angle
        return can
    can = filled(pose)
    if prev_pose is None:
        can[:3] = 0
        can[-1] = 0
    else:
        prev = filled(prev_pose)
        can[:3] -= prev[:3]
        can[-1] -= prev[-1]
    return torch.from_numpy(can)


def boxes_to_ego(boxes):
    """[K, 9] LiDAR-frame boxes -> the ego frame, as a nuScenes evaluation of BEVFormer's output
    does it: mmdet3d's output_to_nusc_box (heading -yaw - pi/2, about z; velocity (vx, vy, 0)),
    then NuScenesBox.rotate(lidar2ego_rotation) and translate(lidar2ego_translation). Returns
    (x, y, z, w, l, h, yaw, vx, vy) with yaw nuScenes' quaternion_yaw of the box."""
    b = boxes.double().numpy()
    r = quaternion_matrix(LIDAR2EGO_ROTATION)
    out = np.zeros_like(b)
    for i, box in enumerate(b):
        heading = -box[6] - np.pi / 2
        orientation = r @ quaternion_matrix(yaw_quaternion(heading))
        out[i, :3] = r @ box[:3] + np.array(LIDAR2EGO_TRANSLATION)
        out[i, 3:6] = box[3:6]
        out[i, 6] = np.arctan2(orientation[1, 0], orientation[0, 0])
        out[i, 7:9] = (r @ np.array([box[7], box[8], 0.0]))[:2]
    return torch.from_numpy(out).float()


def write_network_fixture(out_dir, img_h, img_w):
    cfg = dict(TINY)
    g = torch.Generator().manual_seed(2024)
    w = random_network_weights(cfg, g)
    images = torch.randn(cfg["cams"], 3, img_h, img_w, generator=g)
    cam_to_ego, intrinsics = ego_rig(cfg["cams"], img_h, img_w)
    lidar2img = bevformer_lidar2img(cam_to_ego, intrinsics)
    features = image_features(w, images)
    signals = torch.randn(18, generator=g, dtype=torch.float64)[7:16].numpy()
    first = bevformer_can_bus(signals, EGO_POSES[0], None)  # the first frame of a scene
    second = bevformer_can_bus(signals, EGO_POSES[1], EGO_POSES[0])
    img_hw = (img_h, img_w)
    bev1, boxes1, scores1, labels1, queries1 = network_forward(w, features, lidar2img, img_hw,
                                                               first, cfg)
    bev2, boxes2, scores2, labels2, queries2 = network_forward(
        w, features, lidar2img, img_hw, second, cfg, prev_bev=bev1)
    out = {f"weights.{k}": v for k, v in w.items()}
    out.update({"input.images": images,
                "input.cam_to_ego": torch.from_numpy(cam_to_ego).float(),
                "input.intrinsics": torch.from_numpy(intrinsics).float(),
                "input.can_signals": torch.from_numpy(signals).float(),
                "input.ego_poses": torch.tensor(EGO_POSES, dtype=torch.float64),
                "input.lidar_to_ego": torch.tensor(LIDAR2EGO_TRANSLATION + LIDAR2EGO_ROTATION),
                "first.bev": bev1[0], "first.boxes": boxes_to_ego(boxes1), "first.scores": scores1,
                "first.labels": labels1, "first.queries": queries1, "turn.bev": bev2[0],
                "turn.boxes": boxes_to_ego(boxes2), "turn.scores": scores2,
                "turn.labels": labels2, "turn.queries": queries2})
    os.makedirs(out_dir, exist_ok=True)
    write_safetensors(os.path.join(out_dir, "bevformer_network.safetensors"), out)


def main(argv):
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    with torch.no_grad():
        if len(argv) == 3 and argv[1] == "layer":
            write_layer_fixture(argv[2])
        elif len(argv) in (3, 5) and argv[1] == "network":
            size = (int(argv[3]), int(argv[4])) if len(argv) == 5 else (480, 800)
            write_network_fixture(argv[2], *size)
        else:
            sys.exit("usage: bevformer_reference.py layer OUT_DIR | "
                     "network OUT_DIR [IMAGE_HEIGHT IMAGE_WIDTH]")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
