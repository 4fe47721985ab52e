#include "client/scene/submission.h"

#include <cmath>
#include <fstream>

#include "base/attributes.h"
#include "scene/box_util.h"

namespace mambabev::client {

nlohmann::ordered_json SubmissionBox(const v1::Detection& detection, const Pose& ego_pose,
                             const std::string& sample_token) {
  const v1::Box3d& box = detection.ego_box();
  const Vec3 center =
      TransformPoint(ego_pose, {box.center().x(), box.center().y(), box.center().z()});
  const Quat rotation = Multiply(Normalized(ego_pose.rotation), YawToQuaternion(box.yaw()));
  const Vec3 velocity = Rotate(ego_pose.rotation, {box.velocity().x(), box.velocity().y(), 0.0});
  nlohmann::ordered_json out;
  out["sample_token"] = sample_token;
  out["translation"] = {center[0], center[1], center[2]};
  out["size"] = {box.width(), box.length(), box.height()};
  out["rotation"] = {rotation[0], rotation[1], rotation[2], rotation[3]};
  out["velocity"] = {velocity[0], velocity[1]};
  out["detection_name"] = detection.class_name();
  out["detection_score"] = detection.score();
  out["attribute_name"] =
      DefaultAttributeName(detection.class_name(), std::hypot(velocity[0], velocity[1]));
  return out;
}

void SubmissionBuilder::Add(const std::string& sample_token, const Pose& ego_pose,
                            const v1::FrameResult& result) {
  nlohmann::ordered_json boxes = nlohmann::ordered_json::array();
  for (const v1::Detection& detection : result.detections()) {
    boxes.push_back(SubmissionBox(detection, ego_pose, sample_token));
  }
  for (auto& [token, list] : samples_) {
    if (token == sample_token) {
      list = std::move(boxes);
      return;
    }
  }
  samples_.emplace_back(sample_token, std::move(boxes));
}

void SubmissionBuilder::AddEmpty(const std::string& sample_token) {
  Add(sample_token, Pose{}, v1::FrameResult());
}

nlohmann::ordered_json SubmissionBuilder::ToJson() const {
  nlohmann::ordered_json doc;
  doc["meta"] = {{"use_camera", true},
                 {"use_lidar", false},
                 {"use_radar", false},
                 {"use_map", false},
                 {"use_external", false}};
  nlohmann::ordered_json results = nlohmann::ordered_json::object();
  for (const auto& [token, boxes] : samples_) results[token] = boxes;
  doc["results"] = std::move(results);
  return doc;
}

bool SubmissionBuilder::Write(const std::string& path) const {
  std::ofstream out(path);
  out << ToJson().dump() << "\n";
  return static_cast<bool>(out);
}

}  // namespace mambabev::client
