// Reading, validating and writing scene directories (layout: docs/scene_format.md).
//
// Every error names the manifest and the field, e.g.
//   "data/s1/scene.json: frames[3].cameras[2].intrinsics: expected 3x3 numbers"
//   "data/s1/scene.json: frames[4].timestamp_us: 1000 is not after frames[3] (1000)"
// Codes: NotFound for a missing scene.json or image file, InvalidArgument for anything malformed
// or inconsistent. Functions are thread-compatible (no shared state).
#pragma once

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "scene/json_cursor.h"
#include "scene/scene.h"

namespace mambabev {

inline constexpr char kSceneManifestName[] = "scene.json";
// Largest accepted disagreement between a stored ego-frame field and the one derived from the
// global field and the ego pose (m for centres, rad for yaw, m/s for velocities).
inline constexpr double kEgoFrameTolerance = 1e-3;

struct SceneCheckOptions {
  // Require every camera image file to exist. Evaluation needs no pixels and turns this off.
  bool check_images = true;
};

// Reads and validates `scene_dir`/scene.json.
absl::StatusOr<Scene> ReadScene(const std::string& scene_dir,
                                const SceneCheckOptions& options = {});

// Validates `scene` (ValidateScene, images not checked: the caller writes them, before or after)
// and writes `scene_dir`/scene.json (the directory is created if needed; the file is replaced
// atomically). Image files are the caller's: this writes only the manifest.
absl::Status WriteScene(const Scene& scene, const std::string& scene_dir);

// Every semantic rule of the format (unit quaternions, increasing timestamps, known class and
// attribute names, size > 0, ego fields consistent with global ones, prefix validity masks,
// unique tokens, camera lists, images present if options.check_images). Errors are prefixed with
// "<scene_dir>/scene.json".
absl::Status ValidateScene(const Scene& scene, const std::string& scene_dir,
                           const SceneCheckOptions& options = {});

// JSON conversion without file I/O. SceneFromJson checks types only; `file` prefixes errors.
Json SceneToJson(const Scene& scene);
absl::StatusOr<Scene> SceneFromJson(const Json& doc, const std::string& file);

// Expands a list of paths into scene directories: a path holding scene.json is a scene; any
// other directory contributes its immediate sub-directories that hold one (sorted by name).
// NotFound if a path yields no scene.
absl::StatusOr<std::vector<std::string>> FindSceneDirs(const std::vector<std::string>& paths);

}  // namespace mambabev
