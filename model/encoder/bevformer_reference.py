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

writes OUT_DIR/bevformer_layer.safetensors for model/encoder/temporal_self_attention_test.cpp:
`config.*` (the sizes, as 0-d tensors), the weights of one encoder layer under
`layer.<BEVFormer name>`, the inputs under `input.*` and, per case, the reference outputs under
`<case>.*`. Fixed seeds: the same file on every run. Needs torch, torchvision and numpy.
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
    """Minimal safetensors writer (F32 and I64 only): header keys sorted, data in the same order."""
    header, blobs, offset = {}, [], 0
    for name in sorted(tensors):
        t = tensors[name].detach().contiguous()
        dtype, np_dtype = {torch.float32: ("F32", "<f4"), torch.int64: ("I64", "<i8")}[t.dtype]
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
    """lidar2img [1, cams, 4, 4]: pinhole cameras at 1.5 m, yawed 360/cams apart, looking out
    horizontally (camera z forward, x right, y down)."""
    mats = []
    for i in range(cams):
        yaw = 2 * np.pi * i / cams
        forward = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        right = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
        down = np.array([0.0, 0.0, -1.0])
        r = np.stack([right, down, forward])  # rows: camera axes in the lidar frame
        t = -r @ np.array([0.0, 0.0, 1.5])
        k = np.array([[img_w / 2.0, 0, img_w / 2.0], [0, img_w / 2.0, img_h / 2.0], [0, 0, 1]])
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


def main(argv):
    if len(argv) != 3 or argv[1] != "layer":
        sys.exit("usage: bevformer_reference.py layer OUT_DIR")
    torch.set_num_threads(1)
    with torch.no_grad():
        write_layer_fixture(argv[2])
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
