#include "tools/eval/detection_input.h"

#include <cmath>
#include <fstream>
#include <set>
#include <unordered_map>

#include "absl/strings/str_cat.h"
#include "base/status_macros.h"

namespace mambabev {
namespace {

absl::StatusOr<DetectionBox> ParsePredictedBox(const JsonCursor& c, const std::string& token) {
  DetectionBox b;
  MAMBABEV_RETURN_IF_ERROR(c.ExpectObject());
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor tok, c.Field("sample_token"));
  MAMBABEV_ASSIGN_OR_RETURN(std::string box_token, tok.String());
  if (box_token != token) {
    return tok.Error(absl::StrCat("\"", box_token, "\" differs from its results key"));
  }
  MAMBABEV_RETURN_IF_ERROR(c.NumbersField("translation", 3, b.translation.data()));
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor size, c.Field("size"));
  MAMBABEV_RETURN_IF_ERROR(size.Numbers(3, b.size_wlh.data()));
  for (double s : b.size_wlh) {
    if (!(s > 0.0)) return size.Error(absl::StrCat("sizes must be > 0, got ", s));
  }
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor rot, c.Field("rotation"));
  MAMBABEV_RETURN_IF_ERROR(rot.Numbers(4, b.rotation.data()));
  const double norm = Norm(b.rotation);
  if (std::fabs(norm - 1.0) > kUnitQuaternionTolerance) {
    return rot.Error(absl::StrCat("not a unit quaternion (norm ", norm, ")"));
  }
  MAMBABEV_RETURN_IF_ERROR(c.NumbersField("velocity", 2, b.velocity.data()));
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor name, c.Field("detection_name"));
  MAMBABEV_ASSIGN_OR_RETURN(std::string class_name, name.String());
  b.class_index = DetectionClassIndex(class_name);
  if (b.class_index < 0) {
    return name.Error(absl::StrCat("unknown detection_name \"", class_name, "\""));
  }
  MAMBABEV_ASSIGN_OR_RETURN(b.score, c.NumberField("detection_score"));
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor attr, c.Field("attribute_name"));
  MAMBABEV_ASSIGN_OR_RETURN(b.attribute_name, attr.String());
  if (!IsKnownAttribute(b.attribute_name)) {
    return attr.Error(absl::StrCat("unknown attribute_name \"", b.attribute_name, "\""));
  }
  return b;
}

DetectionBox GroundTruthDetectionBox(const GroundTruthBox& g) {
  DetectionBox b;
  b.class_index = DetectionClassIndex(g.class_name);
  b.translation = g.center_global;
  b.size_wlh = g.size_wlh;
  b.rotation = g.rotation_global;
  b.velocity = g.velocity_global;
  b.attribute_name = g.attribute_name;
  b.num_pts = g.NumPoints();
  return b;
}

std::string Quoted(const std::string& s) { return absl::StrCat("\"", s, "\""); }

// Streaming submission reader on nlohmann's parser callback: boxes (depth-3 objects under
// "results") are converted and discarded from the document as they complete. The first error
// aborts the parse (thrown as Abort, caught in Parse).
class SubmissionParser {
 public:
  SubmissionParser(std::string file, int max_boxes)
      : file_(std::move(file)), max_boxes_(max_boxes) {}

  template <typename Input>
  absl::StatusOr<Submission> Parse(Input&& input) {
    Json doc;
    try {
      doc = Json::parse(std::forward<Input>(input),
                        [this](int depth, Json::parse_event_t event, Json& parsed) {
                          return OnEvent(depth, event, parsed);
                        });
    } catch (const Abort&) {
      return error_;
    } catch (const Json::exception& e) {
      return absl::InvalidArgumentError(absl::StrCat(file_, ": not valid JSON: ", e.what()));
    }
    const JsonCursor root(doc, file_);
    MAMBABEV_ASSIGN_OR_RETURN(JsonCursor meta, root.Field("meta"));
    MAMBABEV_RETURN_IF_ERROR(meta.ExpectObject());
    MAMBABEV_ASSIGN_OR_RETURN(JsonCursor results, root.Field("results"));
    MAMBABEV_RETURN_IF_ERROR(results.ExpectObject());
    sub_.meta = meta.value();
    return std::move(sub_);
  }

 private:
  struct Abort {};
  using Event = Json::parse_event_t;

  [[noreturn]] void Fail(absl::Status status) {
    error_ = std::move(status);
    throw Abort{};
  }
  std::string SamplePath() const { return absl::StrCat("results[", Quoted(token_), "]"); }

  bool OnEvent(int depth, Event event, Json& parsed) {
    if (depth == 1 && event == Event::key) {
      top_key_ = parsed.get<std::string>();
      in_results_ = false;
    }
    if (depth == 1 && event == Event::object_start && top_key_ == "results") in_results_ = true;
    if (!in_results_ || depth < 2) return true;
    if (depth == 2) return OnSampleEvent(event, parsed);
    if (depth == 3 && event != Event::object_start && event != Event::object_end) {
      Fail(JsonCursor(parsed, file_, absl::StrCat(SamplePath(), "[", count_, "]"))
               .Error("expected an object"));
    }
    if (depth == 3 && event == Event::object_end) {
      const JsonCursor box(parsed, file_, absl::StrCat(SamplePath(), "[", count_, "]"));
      absl::StatusOr<DetectionBox> b = ParsePredictedBox(box, token_);
      if (!b.ok()) Fail(b.status());
      if (count_ < max_boxes_) sub_.results.back().second.push_back(*std::move(b));
      ++count_;
      return false;
    }
    return true;
  }

  bool OnSampleEvent(Event event, Json& parsed) {
    switch (event) {
      case Event::key:
        token_ = parsed.get<std::string>();
        if (!tokens_.insert(token_).second) {
          Fail(absl::InvalidArgumentError(
              absl::StrCat(file_, ": ", SamplePath(), ": sample appears twice")));
        }
        count_ = 0;
        sub_.results.emplace_back(token_, std::vector<DetectionBox>());
        return true;
      case Event::array_start:
        return true;
      case Event::array_end:
        if (count_ > max_boxes_) {
          Fail(absl::InvalidArgumentError(absl::StrCat(file_, ": ", SamplePath(), ": ", count_,
                                                       " boxes; at most ", max_boxes_,
                                                       " per sample are allowed")));
        }
        return false;  // the boxes are already converted
      default:
        Fail(JsonCursor(parsed, file_, SamplePath()).Error("expected an array"));
    }
  }

  std::string file_;
  int max_boxes_;
  Submission sub_;
  absl::Status error_;
  std::string top_key_;
  bool in_results_ = false;  // inside the "results" object (other types fail the final check)
  std::string token_;
  int64_t count_ = 0;
  std::set<std::string> tokens_;
};

}  // namespace

absl::StatusOr<Submission> ReadSubmission(const std::string& path, int max_boxes_per_sample) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat(path, ": cannot open file"));
  return SubmissionParser(path, max_boxes_per_sample).Parse(in);
}

absl::StatusOr<Submission> ParseSubmission(const std::string& json_text, const std::string& file,
                                           int max_boxes_per_sample) {
  return SubmissionParser(file, max_boxes_per_sample).Parse(json_text);
}

absl::StatusOr<std::vector<DetectionSample>> DetectionGroundTruth(
    const std::vector<Scene>& scenes) {
  std::vector<DetectionSample> samples;
  std::set<std::string> tokens;
  for (const Scene& scene : scenes) {
    for (size_t i = 0; i < scene.frames.size(); ++i) {
      const Frame& f = scene.frames[i];
      if (!f.ground_truth.has_value()) {
        return absl::InvalidArgumentError(absl::StrCat(
            "scene ", Quoted(scene.name), ": frames[", i, "] (sample ", Quoted(f.sample_token),
            "): no ground_truth; detection evaluation needs it for every frame"));
      }
      if (!tokens.insert(f.sample_token).second) {
        return absl::InvalidArgumentError(absl::StrCat("scene ", Quoted(scene.name), ": frames[", i,
                                                       "].sample_token: ", Quoted(f.sample_token),
                                                       " also appears in another scene"));
      }
      DetectionSample s;
      s.token = f.sample_token;
      s.ego_translation = f.ego_pose.translation;
      s.bicycle_racks = f.ground_truth->bicycle_racks;
      for (const GroundTruthBox& g : f.ground_truth->boxes)
        s.gt.push_back(GroundTruthDetectionBox(g));
      samples.push_back(std::move(s));
    }
  }
  return samples;
}

absl::StatusOr<std::vector<DetectionSample>> JoinDetections(std::vector<DetectionSample> gt,
                                                            Submission submission,
                                                            const std::string& pred_file) {
  std::unordered_map<std::string, size_t> index;
  for (size_t i = 0; i < gt.size(); ++i) index[gt[i].token] = i;
  std::vector<bool> seen(gt.size(), false);
  std::vector<DetectionSample> joined;
  joined.reserve(gt.size());
  for (auto& [token, boxes] : submission.results) {
    auto it = index.find(token);
    if (it == index.end()) {
      return absl::InvalidArgumentError(absl::StrCat(pred_file, ": results[", Quoted(token),
                                                     "]: sample is not in the evaluated scenes"));
    }
    seen[it->second] = true;
    DetectionSample s = std::move(gt[it->second]);
    s.pred = std::move(boxes);
    joined.push_back(std::move(s));
  }
  if (joined.size() != gt.size()) {
    std::string examples;
    int listed = 0;
    for (size_t i = 0; i < gt.size() && listed < 3; ++i) {
      if (seen[i]) continue;
      absl::StrAppend(&examples, listed++ ? ", " : "", Quoted(gt[i].token));
    }
    return absl::InvalidArgumentError(absl::StrCat(
        pred_file, ": results: ", gt.size() - joined.size(),
        " samples of the scenes are missing (every sample must be present, even with no boxes), "
        "e.g. ",
        examples));
  }
  return joined;
}

}  // namespace mambabev
