// Model configuration: every architectural choice of MambaBEV, including the paper's ablation
// switches, as one plain struct. Presets (`tiny`, `base`, `small`) follow the paper and BEVFormer;
// a preset can also be read from a JSON file (see config_json.h).
//
// Units: metres for ranges and cells, pixels for image sizes. Threading: plain value type.
#pragma once

#include <array>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace mambabev {

// Thrown when a configuration is invalid; what() names the offending field ("bev_h must be
// positive; was 0").
class ConfigError : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

// Which module of each encoder layer fuses the previous BEV map with the current queries:
// MambaBEV's TemporalMamba or BEVFormer's temporal self-attention (model/encoder/
// temporal_self_attention.h).
enum class TemporalModule { kMamba, kSelfAttention };
// How the previous BEV map is brought into the current ego frame before fusion. kRigid: one
// bilinear resampling by the full rigid motion (AlignPreviousBev). kBevFormer: BEVFormer's
// convention, which its checkpoints were trained with: the map is rotated by the yaw change about
// `rotate_center` (nearest-neighbour, as torchvision's rotate) and the temporal self-attention's
// reference points are shifted by the ego translation (BevFormerAlignment in bev_geometry.h).
enum class PrevBevAlignment { kRigid, kBevFormer };
// The frame the BEV grid, its pc_range and the raw box codes are expressed in. kEgo: the ego
// frame (x forward, y left, z up), MambaBEV's. kLidar: BEVFormer's, the nuScenes LIDAR_TOP frame
// (x right, y forward, z up) at `lidar_to_ego`, with mmdet3d v0.17's box yaw (-heading - pi/2);
// the network projects through ego2img * lidar_to_ego and returns detections in the ego frame
// (model/grid_frame.h), so its inputs and outputs are the ego frame's either way.
enum class BevFrame { kEgo, kLidar };
// How the network reads BatchInput::can_bus (always CanBusVector's, the server's). kMambaBev: as
// it is. kBevFormer: turned into the vector BEVFormer's weights were trained on (BevFormerCanBus
// in model/grid_frame.h): [0:3] the global translation since the previous frame, [16] the patch
// angle in [0, 2 pi), [17] the unwrapped change of the patch angle in degrees.
enum class CanBusLayout { kMambaBev, kBevFormer };
// How TemporalMamba compresses [aligned previous BEV, current queries] (512 ch) to 256 ch.
enum class FusionBlock { kConv, kConcat };
// How decoder object queries interact with each other before cross-attention.
enum class QueryInteraction { kMamba, kSelfAttention };
// Which Mamba2 scan implementation runs (ResolveScanKernel, model/mamba2/mamba2.h). kSequential is
// the reference recurrence (under autograd the chunked scan runs instead), kChunked the chunked
// SSD on any device, kFused the fused CPU kernel and its backward (refused on any other device),
// kAuto the fused kernel on a CPU and the chunked scan elsewhere.
enum class ScanPath { kSequential, kChunked, kFused, kAuto };

struct Mamba2Config {
  int64_t d_state = 128;
  int64_t d_conv = 4;
  int64_t expand = 2;
  int64_t headdim = 64;
  int64_t ngroups = 1;
  int64_t chunk_size = 256;
  ScanPath scan = ScanPath::kAuto;
};

struct ModelConfig {
  std::string name = "tiny";

  // ---- Cameras and image input -------------------------------------------------------------
  int64_t num_cameras = 6;
  // Size of the (padded) image tensor the backbone sees; multiples of 32. Projection matrices
  // are in pixels of the resized image and normalised by this padded size.
  int64_t image_height = 480;
  int64_t image_width = 800;
  // Size of the image content before padding (the resized camera image, top-left aligned).
  int64_t content_height = 450;
  int64_t content_width = 800;
  // Per-channel normalisation applied by preprocessing: (pixel - mean) / std, channel order
  // RGB unless image_bgr.
  std::array<float, 3> image_mean = {123.675f, 116.28f, 103.53f};
  std::array<float, 3> image_std = {58.395f, 57.12f, 57.375f};
  bool image_bgr = false;

  // ---- Image encoder -----------------------------------------------------------------------
  int64_t backbone_depth = 50;                 // ResNet 18 | 34 | 50 | 101
  std::vector<int64_t> backbone_out_stages = {4};  // ResNet stages 1..4 (C2..C5) fed to the FPN
  int64_t fpn_levels = 1;                      // FPN outputs (extra levels by stride-2 conv)

  // ---- BEV encoder -------------------------------------------------------------------------
  int64_t embed_dims = 256;
  int64_t ffn_dims = 512;
  int64_t bev_h = 50;  // cells along y (rows of the BEV map)
  int64_t bev_w = 50;  // cells along x (columns of the BEV map)
  // Perception range in the ego frame: x_min, y_min, z_min, x_max, y_max, z_max (metres).
  std::array<float, 6> pc_range = {-51.2f, -51.2f, -5.0f, 51.2f, 51.2f, 3.0f};
  int64_t encoder_layers = 3;
  int64_t pillar_points = 4;  // height anchors per BEV pillar
  int64_t sca_heads = 8;
  int64_t sca_points = 8;
  // Whether spatial cross-attention reads the BEV positional encoding with its query (MambaBEV);
  // BEVFormer's layers give it none.
  bool sca_query_pos = true;
  float dropout = 0.1f;
  BevFrame bev_frame = BevFrame::kEgo;
  // The LiDAR frame in the ego frame under kLidar (translation in metres, unit quaternion w, x,
  // y, z). Default: nuScenes' nominal LIDAR_TOP mounting, 0.94 m ahead of the ego origin, 1.84 m
  // up, turned by -90 degrees about z (x to the right); a vehicle's calibration may replace it.
  std::array<float, 3> lidar_to_ego_translation = {0.943713f, 0.0f, 1.84023f};
  std::array<float, 4> lidar_to_ego_rotation = {0.70710678f, 0.0f, 0.0f, -0.70710678f};
  CanBusLayout can_bus_layout = CanBusLayout::kMambaBev;

  // ---- Temporal fusion ---------------------------------------------------------------------
  // Without temporal fusion the encoder layers have no temporal module and ignore the previous
  // map. JSON spells the pair as one field: temporal_fusion "none" | "mamba" | "tsa".
  bool temporal_fusion = true;
  TemporalModule temporal_module = TemporalModule::kMamba;
  PrevBevAlignment alignment = PrevBevAlignment::kRigid;  // kBevFormer needs temporal_module tsa
  // BEVFormer's rotate_center: the point (column, row) of the BEV grid, in cells from the grid's
  // corner, that the previous map turns about under kBevFormer. BEVFormer's default (100, 100)
  // is the centre of a 200 x 200 grid; its tiny and small configs keep it.
  std::array<float, 2> rotate_center = {100.0f, 100.0f};
  int64_t tsa_heads = 8;   // temporal self-attention heads (BEVFormer: 8)
  int64_t tsa_points = 4;  // sampling points per head and queue entry (BEVFormer: 4)

  // ---- TemporalMamba -----------------------------------------------------------------------
  FusionBlock fusion = FusionBlock::kConv;
  int64_t fusion_window = 3;     // 3 | 5 (kernel of the spatial branch)
  int64_t scan_directions = 4;   // 1 (row-major only) | 4 (row, column, and their reverses)
  int64_t temporal_mamba_dim = 256;  // Mamba2 d_model inside TemporalMamba
  float temporal_dropout = 0.9f;     // dropout on the TemporalMamba residual branch (training)
  Mamba2Config mamba;

  // ---- Detection head ----------------------------------------------------------------------
  int64_t decoder_layers = 6;
  int64_t num_queries = 900;
  int64_t num_classes = 10;
  QueryInteraction query_interaction = QueryInteraction::kMamba;
  int64_t decoder_heads = 8;
  int64_t decoder_points = 4;
  int64_t max_detections = 300;
  // Decoded centres outside this range are dropped: x_min, y_min, z_min, x_max, y_max, z_max.
  std::array<float, 6> post_center_range = {-61.2f, -61.2f, -10.0f, 61.2f, 61.2f, 10.0f};
  int64_t code_size = 10;  // [cx, cy, log w, log l, cz, log h, sin, cos, vx, vy]

  // ---- Motion forecasting and planning (VAD-style heads, model/head/motion_head.h and
  // planning_head.h). Off in the detection presets; on in their "-e2e" variants. Both heads read
  // the top min(max_detections, num_queries) queries of the last decoder layer as agents.
  bool motion_head = false;    // motion_modes forecasts of future_steps positions per agent
  bool planning_head = false;  // one ego trajectory of future_steps positions per driving command
  int64_t motion_modes = 6;
  int64_t future_steps = 6;
  float future_step_s = 0.5f;  // seconds between consecutive future positions (nuScenes: 2 Hz)

  // Agents the motion and planning heads read: the top-scoring queries.
  int64_t motion_agents() const { return max_detections < num_queries ? max_detections : num_queries; }

  // Metres per BEV cell along x and y.
  float cell_size_x() const { return (pc_range[3] - pc_range[0]) / static_cast<float>(bev_w); }
  float cell_size_y() const { return (pc_range[4] - pc_range[1]) / static_cast<float>(bev_h); }

  // Throws ConfigError naming the first invalid field.
  void Validate() const;
};

// Built-in presets: "tiny" and "base" (the paper's), "small" (tests and CPU demos), and each of
// them with the motion and planning heads on: "tiny-e2e", "base-e2e", "small-e2e".
// "bevformer-tiny", "bevformer-small", "bevformer-base": BEVFormer's published configurations
// (temporal self-attention with BEVFormer's alignment, decoder self-attention, no positional
// encoding in spatial cross-attention), whose checkpoints tools/convert/convert_bevformer.py maps.
// Throws ConfigError for an unknown name.
ModelConfig Preset(const std::string& name);
std::vector<std::string> PresetNames();

// The nuScenes detection classes in the model's output order.
const std::vector<std::string>& ClassNames();

// The planning head's trajectories, one per driving command in VAD's order: turn right, turn left,
// go straight (index 0, 1, 2; the server's DrivingCommand values).
inline constexpr int64_t kDrivingCommands = 3;

}  // namespace mambabev
