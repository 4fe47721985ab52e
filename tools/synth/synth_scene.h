// Turns a SynthWorld into scene frames (docs/scene_format.md): ground truth in the ego and
// global frames, point counts, motion and planning futures, CAN signals, the driving command and
// the six rendered camera images. Deterministic: the same world and options give the same
// frames and identical image bytes.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "scene/scene.h"
#include "tools/synth/rasterizer.h"
#include "tools/synth/synth_world.h"

namespace mambabev {

// Timestamp of frame 0 of scene 0; scene k starts k * 1000 s later.
inline constexpr int64_t kSynthEpochUs = 1535000000000000;

inline constexpr int kMaxSynthFrames = 2000;

// InvalidArgument naming the field when an option is out of range (frames in 1..2000, hz in
// (0, 20], width and height in [16, 4096], objects in [0, 500], scene_index >= 0).
absl::Status ValidateSynthOptions(const SynthOptions& options);

// "synth-<seed>-<scene index, 3 digits>".
std::string SyntheticSceneName(const SynthOptions& options);

struct RenderedFrame {
  Frame frame;                       // with ground truth; image paths images/%06d/<CAM>.jpg
  std::vector<RenderTarget> images;  // one per camera, in frame.cameras order
};

// Frame `frame_index` (time frame_index / hz): objects whose centre lies in the annotated square
// are annotated and drawn (id = their index in world.objects()); nothing else is drawn.
// `out` is overwritten; its image buffers are reused.
void RenderFrame(const SynthWorld& world, const SynthOptions& options, int frame_index,
                 RenderedFrame* out);

// The JPEG bytes (quality 90) the generator writes for a rendered image. Throws cv::Exception
// only if OpenCV's encoder fails.
std::vector<uint8_t> EncodeJpeg(const RenderTarget& image);

// Renders every frame of `world` into `dir` (created if needed): JPEG images (quality 90) and
// scene.json, written last, through WriteScene.
absl::Status WriteSyntheticScene(const SynthWorld& world, const SynthOptions& options,
                                 const std::string& dir);

}  // namespace mambabev
