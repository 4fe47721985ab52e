#include "client/scene/e2e_predictions_writer.h"

#include <fstream>

namespace mambabev::client {
namespace {

nlohmann::ordered_json Positions(const google::protobuf::RepeatedPtrField<v1::TrajectoryPoint>& points) {
  nlohmann::ordered_json out = nlohmann::ordered_json::array();
  for (const v1::TrajectoryPoint& p : points) out.push_back({p.ego_position().x(), p.ego_position().y()});
  return out;
}

nlohmann::ordered_json Agent(const v1::Detection& d) {
  const v1::Box3d& b = d.ego_box();
  nlohmann::ordered_json modes = nlohmann::ordered_json::array();
  nlohmann::ordered_json scores = nlohmann::ordered_json::array();
  for (const v1::Forecast& f : d.forecasts()) {
    modes.push_back(Positions(f.points()));
    scores.push_back(f.probability());
  }
  return {{"class_name", d.class_name()},
          {"score", d.score()},
          {"center_ego", {b.center().x(), b.center().y(), b.center().z()}},
          {"size_wlh", {b.width(), b.length(), b.height()}},
          {"yaw_ego", b.yaw()},
          {"modes", std::move(modes)},
          {"mode_scores", std::move(scores)}};
}

}  // namespace

void E2ePredictionsBuilder::Add(const std::string& sample_token, const v1::FrameResult& result) {
  nlohmann::ordered_json sample;
  nlohmann::ordered_json agents = nlohmann::ordered_json::array();
  for (const v1::Detection& d : result.detections())
    if (d.forecasts_size() > 0) agents.push_back(Agent(d));
  sample["agents"] = std::move(agents);
  if (result.has_plan()) sample["ego_plan"] = Positions(result.plan().points());
  samples_.emplace_back(sample_token, std::move(sample));
}

nlohmann::ordered_json E2ePredictionsBuilder::ToJson() const {
  nlohmann::ordered_json results = nlohmann::ordered_json::object();
  for (const auto& [token, sample] : samples_) results[token] = sample;
  return {{"format", "mambabev.e2e_predictions"}, {"format_version", 1}, {"results", std::move(results)}};
}

bool E2ePredictionsBuilder::Write(const std::string& path) const {
  std::ofstream out(path);
  out << ToJson().dump() << "\n";
  return static_cast<bool>(out);
}

}  // namespace mambabev::client
