#include "foxglove/scene_messages.h"

#include <array>
#include <cmath>
#include <vector>

#include "absl/strings/escaping.h"

namespace mambabev::foxglove {
namespace {

using nlohmann::json;

// JSON Schemas of the fields this recorder writes, under Foxglove's schema names (viewers pick
// the panel by the name; the schema describes the JSON).
const json kTime = {{"type", "object"},
                    {"properties", {{"sec", {{"type", "integer"}}}, {"nsec", {{"type", "integer"}}}}}};
const json kVector3 = {{"type", "object"},
                       {"properties",
                        {{"x", {{"type", "number"}}}, {"y", {{"type", "number"}}}, {"z", {{"type", "number"}}}}}};
const json kQuaternion = {{"type", "object"},
                          {"properties",
                           {{"x", {{"type", "number"}}}, {"y", {{"type", "number"}}},
                            {"z", {{"type", "number"}}}, {"w", {{"type", "number"}}}}}};
const json kPose = {{"type", "object"},
                    {"properties", {{"position", kVector3}, {"orientation", kQuaternion}}}};
const json kColor = {{"type", "object"},
                     {"properties",
                      {{"r", {{"type", "number"}}}, {"g", {{"type", "number"}}},
                       {"b", {{"type", "number"}}}, {"a", {{"type", "number"}}}}}};
const json kNumbers = {{"type", "array"}, {"items", {{"type", "number"}}}};

json ObjectSchema(const std::string& title, json properties) {
  return {{"title", title}, {"type", "object"}, {"properties", std::move(properties)}};
}

}  // namespace

std::string SchemaText(const std::string& name) {
  if (name == "foxglove.FrameTransform") {
    return ObjectSchema(name, {{"timestamp", kTime},
                               {"parent_frame_id", {{"type", "string"}}},
                               {"child_frame_id", {{"type", "string"}}},
                               {"translation", kVector3},
                               {"rotation", kQuaternion}})
        .dump();
  }
  if (name == "foxglove.CompressedImage") {
    return ObjectSchema(name, {{"timestamp", kTime},
                               {"frame_id", {{"type", "string"}}},
                               {"data", {{"type", "string"}, {"contentEncoding", "base64"}}},
                               {"format", {{"type", "string"}}}})
        .dump();
  }
  if (name == "foxglove.CameraCalibration") {
    return ObjectSchema(name, {{"timestamp", kTime},
                               {"frame_id", {{"type", "string"}}},
                               {"width", {{"type", "integer"}}},
                               {"height", {{"type", "integer"}}},
                               {"distortion_model", {{"type", "string"}}},
                               {"D", kNumbers},
                               {"K", kNumbers},
                               {"R", kNumbers},
                               {"P", kNumbers}})
        .dump();
  }
  const json cube = ObjectSchema("CubePrimitive", {{"pose", kPose}, {"size", kVector3}, {"color", kColor}});
  const json arrow = ObjectSchema("ArrowPrimitive", {{"pose", kPose},
                                                     {"shaft_length", {{"type", "number"}}},
                                                     {"shaft_diameter", {{"type", "number"}}},
                                                     {"head_length", {{"type", "number"}}},
                                                     {"head_diameter", {{"type", "number"}}},
                                                     {"color", kColor}});
  const json line = ObjectSchema("LinePrimitive", {{"type", {{"type", "integer"}}},
                                                   {"pose", kPose},
                                                   {"thickness", {{"type", "number"}}},
                                                   {"scale_invariant", {{"type", "boolean"}}},
                                                   {"points", {{"type", "array"}, {"items", kVector3}}},
                                                   {"color", kColor}});
  const json key_value = ObjectSchema("KeyValuePair", {{"key", {{"type", "string"}}},
                                                       {"value", {{"type", "string"}}}});
  const json entity = ObjectSchema(
      "SceneEntity", {{"timestamp", kTime},
                      {"frame_id", {{"type", "string"}}},
                      {"id", {{"type", "string"}}},
                      {"lifetime", kTime},
                      {"frame_locked", {{"type", "boolean"}}},
                      {"metadata", {{"type", "array"}, {"items", key_value}}},
                      {"cubes", {{"type", "array"}, {"items", cube}}},
                      {"arrows", {{"type", "array"}, {"items", arrow}}},
                      {"lines", {{"type", "array"}, {"items", line}}}});
  const json deletion = ObjectSchema("SceneEntityDeletion", {{"timestamp", kTime},
                                                             {"type", {{"type", "integer"}}},
                                                             {"id", {{"type", "string"}}}});
  return ObjectSchema(name, {{"deletions", {{"type", "array"}, {"items", deletion}}},
                             {"entities", {{"type", "array"}, {"items", entity}}}})
      .dump();
}

namespace {

json Time(int64_t timestamp_us) {
  return {{"sec", timestamp_us / 1'000'000}, {"nsec", (timestamp_us % 1'000'000) * 1000}};
}

json Vector(double x, double y, double z) { return {{"x", x}, {"y", y}, {"z", z}}; }
json Rotation(const v1::Quaternion& q) { return {{"x", q.x()}, {"y", q.y()}, {"z", q.z()}, {"w", q.w()}}; }
json Yaw(double yaw) {
  return {{"x", 0.0}, {"y", 0.0}, {"z", std::sin(yaw / 2)}, {"w", std::cos(yaw / 2)}};
}
json Pose(double x, double y, double z, double yaw) {
  return {{"position", Vector(x, y, z)}, {"orientation", Yaw(yaw)}};
}
json Rgba(const std::array<double, 3>& rgb, double a = 0.8) {
  return {{"r", rgb[0]}, {"g", rgb[1]}, {"b", rgb[2]}, {"a", a}};
}

// A colour per class label, spread around the hue circle.
std::array<double, 3> ClassColour(int label) {
  const double hue = std::fmod(label * 0.61803398875, 1.0) * 6.0;
  const double x = 1.0 - std::fabs(std::fmod(hue, 2.0) - 1.0);
  switch (static_cast<int>(hue)) {
    case 0: return {1.0, x, 0.2};
    case 1: return {x, 1.0, 0.2};
    case 2: return {0.2, 1.0, x};
    case 3: return {0.2, x, 1.0};
    case 4: return {x, 0.2, 1.0};
    default: return {1.0, 0.2, x};
  }
}

json LineStrip(const json& points, const std::array<double, 3>& rgb, double thickness) {
  return {{"type", 0},  // LINE_STRIP
          {"pose", Pose(0, 0, 0, 0)},
          {"thickness", thickness},
          {"scale_invariant", false},
          {"points", points},
          {"color", Rgba(rgb, 1.0)}};
}

json Entity(int64_t timestamp_us, const std::string& id) {
  return {{"timestamp", Time(timestamp_us)},
          {"frame_id", "ego"},
          {"id", id},
          {"lifetime", Time(0)},  // until deleted
          {"frame_locked", false},
          {"metadata", json::array()},
          {"cubes", json::array()},
          {"arrows", json::array()},
          {"lines", json::array()}};
}

json DetectionEntity(int64_t timestamp_us, const v1::Detection& d, int index) {
  const v1::Box3d& b = d.ego_box();
  json e = Entity(timestamp_us, "detection-" + std::to_string(index));
  e["metadata"] = {{{"key", "class"}, {"value", d.class_name()}},
                   {{"key", "score"}, {"value", std::to_string(d.score())}},
                   {{"key", "attribute"}, {"value", d.attribute()}}};
  const auto colour = ClassColour(d.label());
  e["cubes"].push_back({{"pose", Pose(b.center().x(), b.center().y(), b.center().z(), b.yaw())},
                        {"size", Vector(b.length(), b.width(), b.height())},
                        {"color", Rgba(colour)}});
  const double speed = std::hypot(b.velocity().x(), b.velocity().y());
  if (speed > 0.0) {
    e["arrows"].push_back(
        {{"pose", Pose(b.center().x(), b.center().y(), b.center().z(),
                       std::atan2(b.velocity().y(), b.velocity().x()))},
         {"shaft_length", speed},  // the distance covered in one second
         {"shaft_diameter", 0.1},
         {"head_length", 0.3},
         {"head_diameter", 0.3},
         {"color", Rgba(colour, 1.0)}});
  }
  for (const v1::Forecast& f : d.forecasts()) {
    json points = json::array();
    points.push_back(Vector(b.center().x(), b.center().y(), b.center().z()));
    for (const v1::TrajectoryPoint& p : f.points()) {
      points.push_back(Vector(p.ego_position().x(), p.ego_position().y(), b.center().z()));
    }
    e["lines"].push_back(LineStrip(points, colour, 0.05 + 0.15 * f.probability()));
  }
  return e;
}

}  // namespace

json SceneUpdate(const v1::FrameResult& result) {
  const int64_t timestamp_us = result.timestamp_us();
  json update = {{"deletions", json::array({{{"timestamp", Time(timestamp_us)},
                                             {"type", 1},  // ALL: the last frame's entities
                                             {"id", ""}}})},
                 {"entities", json::array()}};
  for (int i = 0; i < result.detections_size(); ++i) {
    update["entities"].push_back(DetectionEntity(timestamp_us, result.detections(i), i));
  }
  // The ego vehicle: a car-sized box (4.5 x 1.9 x 1.6 m) centred 1.5 m ahead of the ego origin.
  json ego = Entity(timestamp_us, "ego");
  ego["cubes"].push_back(
      {{"pose", Pose(1.5, 0.0, 0.8, 0.0)}, {"size", Vector(4.5, 1.9, 1.6)}, {"color", Rgba({1, 1, 1}, 0.5)}});
  if (result.has_plan()) {
    json points = json::array({Vector(0, 0, 0)});
    for (const v1::TrajectoryPoint& p : result.plan().points()) {
      points.push_back(Vector(p.ego_position().x(), p.ego_position().y(), 0.0));
    }
    ego["lines"].push_back(LineStrip(points, {0.1, 1.0, 0.1}, 0.3));
  }
  update["entities"].push_back(ego);
  return update;
}

json FrameTransform(int64_t timestamp_us, const std::string& parent_frame_id,
                    const std::string& child_frame_id, const v1::Pose& pose) {
  const v1::Vector3& t = pose.translation();
  return {{"timestamp", Time(timestamp_us)},
          {"parent_frame_id", parent_frame_id},
          {"child_frame_id", child_frame_id},
          {"translation", Vector(t.x(), t.y(), t.z())},
          {"rotation", Rotation(pose.rotation())}};
}

const char* CompressedImageFormat(const v1::Camera& camera) {
  switch (camera.encoding()) {
    case v1::IMAGE_ENCODING_JPEG: return "jpeg";
    case v1::IMAGE_ENCODING_PNG: return "png";
    default: return nullptr;
  }
}

json CompressedImage(int64_t timestamp_us, const v1::Camera& camera) {
  return CompressedImage(timestamp_us, camera.name(), CompressedImageFormat(camera), camera.data());
}

json CompressedImage(int64_t timestamp_us, const std::string& frame_id, const char* format,
                     std::string_view data) {
  return {{"timestamp", Time(timestamp_us)},
          {"frame_id", frame_id},
          {"data", absl::Base64Escape(absl::string_view(data.data(), data.size()))},
          {"format", format}};
}

json CameraCalibration(int64_t timestamp_us, const v1::Camera& camera) {
  const auto& k = camera.intrinsics();
  return {{"timestamp", Time(timestamp_us)},
          {"frame_id", camera.name()},
          {"width", camera.width()},
          {"height", camera.height()},
          {"distortion_model", "plumb_bob"},
          {"D", json::array({0, 0, 0, 0, 0})},
          {"K", json(std::vector<double>(k.begin(), k.end()))},
          {"R", json::array({1, 0, 0, 0, 1, 0, 0, 0, 1})},
          {"P", json::array({k[0], k[1], k[2], 0, k[3], k[4], k[5], 0, k[6], k[7], k[8], 0})}};
}

}  // namespace mambabev::foxglove
