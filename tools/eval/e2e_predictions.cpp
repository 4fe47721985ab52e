#include "tools/eval/e2e_predictions.h"

#include <unordered_map>

#include "absl/strings/str_cat.h"
#include "base/status_macros.h"

namespace mambabev {
namespace {

constexpr char kFormatName[] = "mambabev.e2e_predictions";
constexpr int kFormatVersion = 1;

absl::StatusOr<Trajectory> ParseTrajectory(const JsonCursor& c) {
  Trajectory t;
  const std::string what = absl::StrCat("expected ", kFutureSteps, "x2 numbers");
  if (!c.value().is_array() || c.value().size() != kFutureSteps) return c.Error(what);
  for (int s = 0; s < kFutureSteps; ++s) {
    if (!c.Element(s).Numbers(2, t[s].data()).ok()) return c.Error(what);
  }
  return t;
}

absl::StatusOr<PredictedAgent> ParseAgent(const JsonCursor& c) {
  PredictedAgent a;
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor name, c.Field("class_name"));
  MAMBABEV_ASSIGN_OR_RETURN(std::string class_name, name.String());
  a.class_index = DetectionClassIndex(class_name);
  if (a.class_index < 0) return name.Error(absl::StrCat("unknown class \"", class_name, "\""));
  MAMBABEV_ASSIGN_OR_RETURN(a.score, c.NumberField("score"));
  MAMBABEV_RETURN_IF_ERROR(c.NumbersField("center_ego", 3, a.center_ego.data()));
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor size, c.Field("size_wlh"));
  MAMBABEV_RETURN_IF_ERROR(size.Numbers(3, a.size_wlh.data()));
  for (double s : a.size_wlh) {
    if (!(s > 0.0)) return size.Error(absl::StrCat("sizes must be > 0, got ", s));
  }
  MAMBABEV_ASSIGN_OR_RETURN(a.yaw_ego, c.NumberField("yaw_ego"));
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor modes, c.Field("modes"));
  MAMBABEV_ASSIGN_OR_RETURN(size_t n, modes.ArraySize());
  if (n == 0) return modes.Error("expected at least one mode");
  for (size_t m = 0; m < n; ++m) {
    MAMBABEV_ASSIGN_OR_RETURN(Trajectory t, ParseTrajectory(modes.Element(m)));
    a.modes.push_back(t);
  }
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor scores, c.Field("mode_scores"));
  a.mode_scores.resize(n);
  MAMBABEV_RETURN_IF_ERROR(scores.Numbers(n, a.mode_scores.data()));
  return a;
}

absl::StatusOr<E2eSamplePrediction> ParseSample(const JsonCursor& c,
                                                const E2eRequirements& required) {
  E2eSamplePrediction p;
  MAMBABEV_RETURN_IF_ERROR(c.ExpectObject());
  MAMBABEV_ASSIGN_OR_RETURN(std::optional<JsonCursor> agents, c.OptionalField("agents"));
  if (required.agents && !agents.has_value()) {
    return c.Error("missing field agents (needed by the motion evaluation)");
  }
  if (agents.has_value()) {
    MAMBABEV_ASSIGN_OR_RETURN(size_t n, agents->ArraySize());
    for (size_t i = 0; i < n; ++i) {
      MAMBABEV_ASSIGN_OR_RETURN(PredictedAgent a, ParseAgent(agents->Element(i)));
      p.agents.push_back(std::move(a));
    }
  }
  MAMBABEV_ASSIGN_OR_RETURN(std::optional<JsonCursor> plan, c.OptionalField("ego_plan"));
  if (required.ego_plan && !plan.has_value()) {
    return c.Error("missing field ego_plan (needed by the planning evaluation)");
  }
  if (plan.has_value()) {
    MAMBABEV_ASSIGN_OR_RETURN(p.ego_plan, ParseTrajectory(*plan));
  }
  return p;
}

}  // namespace

absl::StatusOr<E2ePredictions> ParseE2ePredictions(const Json& doc, const std::string& file,
                                                   const E2eRequirements& required) {
  const JsonCursor root(doc, file);
  MAMBABEV_RETURN_IF_ERROR(root.ExpectFormat(kFormatName, kFormatVersion));
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor results, root.Field("results"));
  MAMBABEV_RETURN_IF_ERROR(results.ExpectObject());
  E2ePredictions out;
  for (auto it = results.value().begin(); it != results.value().end(); ++it) {
    const JsonCursor sample(it.value(), file, absl::StrCat("results[\"", it.key(), "\"]"));
    MAMBABEV_ASSIGN_OR_RETURN(E2eSamplePrediction p, ParseSample(sample, required));
    out.results.emplace_back(it.key(), std::move(p));
  }
  return out;
}

absl::StatusOr<std::vector<E2eSamplePrediction>> PredictionsForFrames(
    const std::vector<Scene>& scenes, E2ePredictions predictions, const std::string& file) {
  std::unordered_map<std::string, size_t> index;
  for (size_t i = 0; i < predictions.results.size(); ++i) {
    index[predictions.results[i].first] = i;
  }
  std::vector<E2eSamplePrediction> out;
  for (const Scene& scene : scenes) {
    for (const Frame& f : scene.frames) {
      auto it = index.find(f.sample_token);
      if (it == index.end()) {
        return absl::InvalidArgumentError(
            absl::StrCat(file, ": results: sample \"", f.sample_token, "\" of scene \"", scene.name,
                         "\" is missing (every sample must be present)"));
      }
      out.push_back(std::move(predictions.results[it->second].second));
      index.erase(it);
    }
  }
  if (!index.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(file, ": results[\"", index.begin()->first,
                                                   "\"]: sample is not in the evaluated scenes"));
  }
  return out;
}

}  // namespace mambabev
