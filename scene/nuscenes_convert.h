// nuScenes tables -> scene directories (docs/nuscenes.md): one scene per nuScenes scene, one
// frame per keyframe (sample), ground truth as the devkit's detection evaluation derives it.
//
// Frames: a frame's ego pose is the ego pose of its LIDAR_TOP keyframe (the devkit's reference
// for evaluation distances); a camera's camera_to_ego maps into that ego frame through the
// camera's own ego pose (inv(E_lidar) * E_camera * camera -> ego). Boxes are stored in the global
// frame as annotated and in the frame's ego frame. Errors name the table file, the row token and
// the field (dangling tokens, missing keyframes) or the missing image file.
#pragma once

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "scene/nuscenes_tables.h"
#include "scene/scene.h"

namespace mambabev {

// The devkit's max_time_diff of NuScenes.box_velocity (s).
inline constexpr double kNuScenesMaxVelocityTimeDiffS = 1.5;
inline constexpr char kNuScenesBicycleRackCategory[] = "static_object.bicycle_rack";
// The keyframe whose ego pose is the frame's.
inline constexpr char kNuScenesReferenceChannel[] = "LIDAR_TOP";

// The six camera channels of a nuScenes scene, in the order the scenes list them (BEVFormer's).
const std::vector<std::string>& NuScenesCameraChannels();

// The devkit's category_to_detection_name (nuscenes/eval/detection/utils.py): the detection
// class of a nuScenes category, or "" for categories the detection task drops.
std::string NuScenesDetectionClass(const std::string& category_name);

// The devkit's NuScenes.box_velocity, xy (global frame, m/s): the centred difference between the
// previous and the next annotation of the instance, one-sided (with the annotation itself) when
// one neighbour is missing, NaN when both are missing or when the time between the two
// annotations used exceeds kNuScenesMaxVelocityTimeDiffS (twice that for the centred
// difference). Times are those of the annotations' samples. Errors for dangling tokens.
absl::StatusOr<Vec2> NuScenesBoxVelocity(const NuScenesTables& tables,
                                         const NuScenesAnnotation& annotation);

// A camera image to place in a scene directory.
struct SceneImage {
  std::string source;      // the release's file, <dataroot>/<sample_data.filename>
  std::string image_path;  // relative to the scene directory, as the frame names it
};

struct ConvertedScene {
  Scene scene;
  std::vector<SceneImage> images;
};

// Converts the scenes named `scene_names` (all scenes in the scene table's order when empty)
// in memory. Every source image must exist (NotFound naming it); an unknown or repeated name is
// InvalidArgument naming the scene table. The converted scenes pass ValidateScene (images not
// checked: they are placed by WriteConvertedScene).
absl::StatusOr<std::vector<ConvertedScene>> ConvertNuScenes(
    const NuScenesTables& tables, const std::string& dataroot,
    const std::vector<std::string>& scene_names);

// Writes `converted` to <out_dir>/<scene name>: builds it in a hidden sibling directory (images
// hard-linked from the release, copied where a link is impossible, then scene.json) and renames
// it into place, replacing an earlier scene directory of that name. A failure leaves no scene
// directory behind. FailedPrecondition if the target exists and is not a scene directory;
// PermissionDenied / Internal for file system failures.
absl::Status WriteConvertedScene(const ConvertedScene& converted, const std::string& out_dir);

}  // namespace mambabev
