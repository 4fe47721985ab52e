#include "server/core/frame_validator.h"

#include <cmath>
#include <set>

#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "base/status_macros.h"
#include "server/core/image_header.h"

namespace mambabev::server {

namespace {

constexpr size_t kMaxSessionIdChars = 128;

absl::Status Invalid(const std::string& field, const std::string& problem) {
  return absl::InvalidArgumentError(absl::StrCat(field, ": ", problem));
}

bool SessionIdChar(char c) {
  return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '.' ||
         c == '_' || c == ':' || c == '-';
}

template <size_t N>
absl::Status CheckFinite(const std::array<double, N>& values, const std::string& field) {
  for (size_t i = 0; i < N; ++i) {
    if (!std::isfinite(values[i])) {
      return Invalid(absl::StrCat(field, "[", i, "]"), absl::StrCat("must be finite; was ", values[i]));
    }
  }
  return absl::OkStatus();
}

absl::Status CheckPose(const Pose& pose, double tolerance, const std::string& field) {
  MAMBABEV_RETURN_IF_ERROR(CheckFinite(pose.translation, field + ".translation"));
  MAMBABEV_RETURN_IF_ERROR(CheckFinite(pose.rotation, field + ".rotation"));
  const auto& q = pose.rotation;
  const double norm = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  if (std::abs(norm - 1.0) > tolerance) {
    return Invalid(field + ".rotation",
                   absl::StrFormat("must be a unit quaternion (w, x, y, z) within %g; norm was %g",
                                   tolerance, norm));
  }
  return absl::OkStatus();
}

absl::Status CheckCan(const CanSignals& can) {
  MAMBABEV_RETURN_IF_ERROR(CheckFinite(can.velocity_mps, "can.velocity_mps"));
  MAMBABEV_RETURN_IF_ERROR(CheckFinite(can.acceleration_mps2, "can.acceleration_mps2"));
  return CheckFinite(can.rotation_rate_radps, "can.rotation_rate_radps");
}

absl::Status CheckIntrinsics(const std::array<double, 9>& k, const std::string& field) {
  MAMBABEV_RETURN_IF_ERROR(CheckFinite(k, field));
  if (!(k[0] > 0.0)) return Invalid(field, absl::StrCat("fx must be positive; was ", k[0]));
  if (!(k[4] > 0.0)) return Invalid(field, absl::StrCat("fy must be positive; was ", k[4]));
  if (k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0) {
    return Invalid(field, absl::StrFormat("must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]]; row 2 "
                                          "was [%g, %g, %g] and K[1][0] %g",
                                          k[6], k[7], k[8], k[3]));
  }
  return absl::OkStatus();
}

absl::Status CheckOptions(const FrameOptions& o, const FrameValidatorOptions& limits) {
  if (!(o.score_threshold >= 0.0f && o.score_threshold <= 1.0f)) {
    return Invalid("options.score_threshold", absl::StrCat("must be in [0, 1]; was ", o.score_threshold));
  }
  if (o.max_detections < 0 || o.max_detections > limits.max_detections) {
    return Invalid("options.max_detections",
                   absl::StrCat("must be in [0, ", limits.max_detections, "] (0: the model's ",
                                limits.max_detections, "); was ", o.max_detections));
  }
  if (o.want_all_plans && !o.want_plan) {
    return Invalid("options.want_all_plans", "needs options.want_plan");
  }
  // A request the model cannot serve at all (not a malformed field): FAILED_PRECONDITION.
  if (o.want_forecasts && !limits.has_motion_head) {
    return absl::FailedPreconditionError(
        "options.want_forecasts: this model has no motion head (ModelInfo.has_motion_head)");
  }
  if (o.want_plan && !limits.has_planning_head) {
    return absl::FailedPreconditionError(
        "options.want_plan: this model has no planning head (ModelInfo.has_planning_head)");
  }
  return absl::OkStatus();
}

}  // namespace

const std::vector<std::string>& NuScenesCameraNames() {
  static const std::vector<std::string> kNames = {"CAM_FRONT",     "CAM_FRONT_RIGHT",
                                                  "CAM_FRONT_LEFT", "CAM_BACK",
                                                  "CAM_BACK_LEFT", "CAM_BACK_RIGHT"};
  return kNames;
}

absl::Status ValidateSessionId(const std::string& session_id, const std::string& field) {
  bool ok = !session_id.empty() && session_id.size() <= kMaxSessionIdChars;
  for (char c : session_id) ok = ok && SessionIdChar(c);
  if (ok) return absl::OkStatus();
  const std::string shown = session_id.size() > 40 ? session_id.substr(0, 40) + "..." : session_id;
  return Invalid(field, absl::StrFormat("must be 1..%d characters of [A-Za-z0-9._:-]; was \"%s\" "
                                        "(%d characters)",
                                        kMaxSessionIdChars, absl::CEscape(shown), session_id.size()));
}

absl::StatusOr<FrameValidator> FrameValidator::Create(const FrameValidatorOptions& options) {
  if (options.camera_names.empty()) {
    return absl::InvalidArgumentError("camera_names must not be empty");
  }
  const std::set<std::string> unique(options.camera_names.begin(), options.camera_names.end());
  if (unique.size() != options.camera_names.size()) {
    return absl::InvalidArgumentError("camera_names must not repeat a name");
  }
  if (options.max_image_width_px <= 0 || options.max_image_height_px <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_image_width_px and max_image_height_px must be positive; were ",
                     options.max_image_width_px, " and ", options.max_image_height_px));
  }
  if (options.max_encoded_image_bytes <= 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "max_encoded_image_bytes must be positive; was ", options.max_encoded_image_bytes));
  }
  if (options.max_detections <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_detections must be positive; was ", options.max_detections));
  }
  if (!(options.quaternion_tolerance > 0.0 && options.quaternion_tolerance <= 0.1)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "quaternion_tolerance must be in (0, 0.1]; was ", options.quaternion_tolerance));
  }
  return FrameValidator(options);
}

absl::Status FrameValidator::Validate(const FrameRequest& frame) const {
  MAMBABEV_RETURN_IF_ERROR(ValidateSessionId(frame.session_id));
  if (frame.timestamp_us < 0) {
    return Invalid("timestamp_us", absl::StrCat("must be non-negative; was ", frame.timestamp_us));
  }
  MAMBABEV_RETURN_IF_ERROR(CheckPose(frame.ego_pose, options_.quaternion_tolerance, "ego_pose"));
  if (frame.can.has_value()) MAMBABEV_RETURN_IF_ERROR(CheckCan(*frame.can));
  if (frame.cameras.size() != options_.camera_names.size()) {
    return Invalid("cameras", absl::StrCat("must hold ", options_.camera_names.size(),
                                           " cameras (the model's); was ", frame.cameras.size()));
  }
  for (size_t i = 0; i < frame.cameras.size(); ++i) {
    MAMBABEV_RETURN_IF_ERROR(ValidateCamera(frame.cameras[i], i));
  }
  const int command = static_cast<int>(frame.command);
  if (command < 0 || command > 2) {
    return Invalid("command", absl::StrCat("must be 0 (turn right), 1 (turn left) or 2 (go "
                                           "straight); was ", command));
  }
  return CheckOptions(frame.options, options_);
}

absl::Status FrameValidator::ValidateCamera(const CameraInput& camera, size_t index) const {
  const std::string field = absl::StrCat("cameras[", index, "]");
  const std::string& expected = options_.camera_names[index];
  if (camera.name != expected) {
    return Invalid(field + ".name", absl::StrFormat("must be %s (camera %d of the model's order); "
                                                    "was \"%s\"",
                                                    expected, index, absl::CEscape(camera.name)));
  }
  MAMBABEV_RETURN_IF_ERROR(CheckIntrinsics(camera.intrinsics, field + ".intrinsics"));
  MAMBABEV_RETURN_IF_ERROR(
      CheckPose(camera.cam_to_ego, options_.quaternion_tolerance, field + ".cam_to_ego"));
  return ValidateImage(camera, field);
}

absl::Status FrameValidator::ValidateImage(const CameraInput& camera, const std::string& field) const {
  const int encoding = static_cast<int>(camera.encoding);
  if (encoding < 0 || encoding > 2) {
    return Invalid(field + ".encoding", absl::StrCat("must be JPEG, PNG or raw RGB8; was ", encoding));
  }
  int width = camera.width;
  int height = camera.height;
  if (camera.encoding == ImageEncoding::kRawRgb8) {
    if (width <= 0 || height <= 0) {
      return Invalid(field + ".width", absl::StrCat("width and height must be positive for raw RGB; "
                                                    "were ", width, " and ", height));
    }
  } else {
    if (camera.data.empty()) return Invalid(field + ".data", "must not be empty");
    if (static_cast<int64_t>(camera.data.size()) > options_.max_encoded_image_bytes) {
      return Invalid(field + ".data", absl::StrCat("encoded image must be at most ",
                                                   options_.max_encoded_image_bytes,
                                                   " bytes; was ", camera.data.size()));
    }
    absl::StatusOr<ImageSize> size = ReadImageHeader(camera.encoding, camera.data);
    if (!size.ok()) return Invalid(field + ".data", std::string(size.status().message()));
    if ((width != 0 && width != size->width) || (height != 0 && height != size->height)) {
      return Invalid(field + ".width", absl::StrCat("width x height given as ", width, "x", height,
                                                    " but the image is ", size->width, "x",
                                                    size->height, " (send 0 to skip the check)"));
    }
    width = size->width;
    height = size->height;
  }
  if (width > options_.max_image_width_px || height > options_.max_image_height_px) {
    return Invalid(field + ".data", absl::StrCat("image must be at most ", options_.max_image_width_px,
                                                 "x", options_.max_image_height_px, "; was ", width,
                                                 "x", height));
  }
  if (camera.encoding == ImageEncoding::kRawRgb8 &&
      camera.data.size() != static_cast<size_t>(width) * static_cast<size_t>(height) * 3) {
    return Invalid(field + ".data", absl::StrCat("raw RGB must hold width * height * 3 = ",
                                                 static_cast<int64_t>(width) * height * 3,
                                                 " bytes; was ", camera.data.size()));
  }
  return absl::OkStatus();
}

}  // namespace mambabev::server
