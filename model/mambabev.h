// MambaBEV: the whole network as a pure function over a batch of frames.
//
//   forward(batch of {6 images, projections, CAN vector, ego motion, previous BEV or none})
//     -> {decoded detections per sample, the new BEV map per sample, raw per-layer outputs}
//
// The model keeps no state between calls: the caller (the session store) owns each scene's
// previous BEV map and passes it back in. Samples are independent: a sample's output does not
// depend on what else is in the batch (in eval mode). Module names follow BEVFormer's tree
// (img_backbone.*, img_neck.*, pts_bbox_head.*) so BEVFormer checkpoints map onto the shared parts.
//
// BEV grid convention (ego frame: x forward, y left, z up; metres; under bev_frame lidar the same
// in the LiDAR frame, x right, y forward: model/grid_frame.h):
//   cell (ix, iy), query index iy * bev_w + ix, has centre
//     x = pc_range.x_min + (ix + 0.5) * cell_x,   y = pc_range.y_min + (iy + 0.5) * cell_y.
//   Cell (0, 0) is the rear-right corner; ix grows forward (x), iy grows to the left (y).
//
// Threading: one thread at a time per instance (the inference worker owns it).
#pragma once

#include <torch/torch.h>

#include <vector>

#include "model/attention/ms_deform_attn.h"
#include "model/backbone/fpn.h"
#include "model/backbone/resnet.h"
#include "model/core/config.h"

namespace mambabev {

// Inputs for a batch of B samples. All tensors on the model's device; float tensors in the
// model's dtype unless noted.
struct BatchInput {
  torch::Tensor images;       // [B, Ncam, 3, image_height, image_width], normalised, padded
  torch::Tensor ego2img;      // [B, Ncam, 4, 4] float32: ego frame (m) -> pixels of the resized image
  torch::Tensor can_bus;      // [B, 18] float32, CanBusVector's layout (can_bus_layout converts)
  torch::Tensor cur_to_prev;  // [B, 4, 4] float32: current ego frame -> previous ego frame
  torch::Tensor prev_bev;     // [B, bev_h * bev_w, embed_dims]; ignored where !has_prev
  torch::Tensor has_prev;     // [B] bool: previous BEV map present for this sample
};

// Decoded detections of one sample, in the ego frame, sorted by descending score.
struct Detections {
  torch::Tensor boxes;   // [K, 9] float32: x, y, z (centre, m), w, l, h (m), yaw (rad), vx, vy (m/s)
  torch::Tensor scores;  // [K] float32 in (0, 1)
  torch::Tensor labels;  // [K] int64 index into ClassNames()
  torch::Tensor query_index;  // [K] int64: the decoder query each detection came from
  // With the motion head (else undefined): per detection, motion_modes forecasts of future_steps
  // absolute x, y positions in the ego frame (m) at future_step_s, 2 * future_step_s, ...,
  // modes in descending probability, and the probabilities (softmax over modes).
  torch::Tensor forecasts;        // [K, modes, steps, 2] float32
  torch::Tensor forecast_scores;  // [K, modes] float32, each row sums to 1
};

struct BatchOutput {
  std::vector<Detections> detections;  // one per sample
  torch::Tensor bev;                   // [B, bev_h * bev_w, embed_dims]: next frame's prev_bev
  torch::Tensor cls_logits;            // [decoder_layers, B, num_queries, num_classes]
  torch::Tensor box_codes;             // [decoder_layers, B, num_queries, 10], cx/cy/cz in metres,
                                       // in the grid's frame (config.bev_frame)
  torch::Tensor query_features;        // [B, num_queries, embed_dims]: last decoder layer output
  // End-to-end heads (undefined when the config has neither): the agents both heads read (the
  // top config.motion_agents() queries), the motion head's raw outputs (MotionOutput) and the
  // planning head's trajectories (PlanningHeadImpl::forward). With a head on, detections are
  // decoded from the agents only (the same top-k: a detection's query is always an agent).
  torch::Tensor agent_query_index;  // [B, A] int64
  torch::Tensor motion_positions;   // [B, A, modes, steps, 2]: offsets from the agent centre, m
  torch::Tensor motion_logits;      // [B, A, modes]
  torch::Tensor plan;               // [B, kDrivingCommands, steps, 2]: ego frame, m
};

// BEVFormer's PerceptionTransformer (`pts_bbox_head.transformer`): camera and level embeddings,
// the CAN-bus MLP, the BEV encoder, the object-query reference points and the decoder.
class PerceptionTransformerImpl;
// BEVFormer's head (`pts_bbox_head`): BEV queries, positional encoding, object queries, the
// transformer and the per-layer prediction branches.
class DetectionHeadImpl;

// Whether MambaBEV::forward goes on past the decoder to the end-to-end heads and decoding.
enum class EndToEndHeads {
  // The full output: the heads (those in the config) run on the top-scoring agents and, in eval
  // mode, detections are decoded.
  kRun,
  // The raw outputs only: bev, cls_logits, box_codes and query_features are set (equal to kRun's);
  // detections stays empty and agent_query_index, motion_positions, motion_logits and plan stay
  // undefined, with the heads in the config or not. For training, where the trainer runs the
  // heads itself on the training agents and decodes nothing.
  kSkip,
};

class MambaBEVImpl : public torch::nn::Module {
 public:
  // Builds the network with freshly initialised weights (the published initialisation, drawn
  // from the caller's torch::manual_seed). Validates the config (throws ConfigError).
  explicit MambaBEVImpl(const ModelConfig& config);

  BatchOutput forward(const BatchInput& input, EndToEndHeads heads = EndToEndHeads::kRun);

  // The BEV encoder alone: forward(input).bev without the decoder, the prediction branches and
  // decoding ([B, bev_h * bev_w, embed_dims]). BEVFormer's history frames in training need no
  // more (its obtain_history_bev); equal to forward's map in eval mode.
  torch::Tensor EncodeBev(const BatchInput& input);

  // Caches BatchNorm-folded backbone weights for eval-mode inference; call again after the
  // weights change (e.g. after loading). Training mode never uses the cache.
  void PrepareForInference();

  const ModelConfig& config() const { return config_; }
  // Number of image feature levels the FPN feeds the encoder.
  int64_t feature_levels() const { return config_.fpn_levels; }

 private:
  // The FPN levels flattened for the encoder: [B, Ncam, sum of h*w, C] with the camera and
  // level embeddings added, and each level's (h, w).
  struct ImageFeatures {
    torch::Tensor flat;
    LevelShapes shapes;
  };
  ImageFeatures EncodeImages(const BatchInput& input);

  ModelConfig config_;
  std::shared_ptr<ResNetImpl> img_backbone_;
  std::shared_ptr<FPNImpl> img_neck_;
  std::shared_ptr<DetectionHeadImpl> head_;
};
TORCH_MODULE(MambaBEV);

// An all-zero input for B samples without history (shapes from config), for tests and benchmarks.
BatchInput ZeroBatchInput(const ModelConfig& config, int64_t batch, const torch::Device& device);

}  // namespace mambabev
