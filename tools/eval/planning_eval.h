// Planning metrics with the ST-P3 conventions VAD uses: L2 and box collision rate at 1 s, 2 s,
// 3 s (the first 2, 4, 6 steps of 0.5 s).
//
// Only samples whose ground-truth ego future has all 6 steps valid are evaluated (VAD's
// fut_valid_flag); metrics are means over those samples.
//   L2 at k steps: mean over t < k of |plan_t - gt_t| (not the end-point error).
//   Collision: the other agents' ground-truth future boxes (every class except barrier and
//   traffic_cone, at their valid steps, heading from future.yaw_ego or else the current yaw)
//   are rasterised per step on a grid_cells x grid_cells grid of cell_m cells centred on the
//   ego (x, y in [-50, 50) m for the defaults); a cell is occupied when its centre lies in a
//   box. The ego box (ego_length_m along x, ego_width_m along y, axis-aligned as in ST-P3,
//   centred ego_center_ahead_m ahead of the waypoint) collides at step t when a cell whose
//   centre lies in it is occupied at t. A step counts as a collision when the plan collides and
//   the ground-truth ego path does not; the rate at k steps is the mean over t < k of that
//   indicator (steps where the ground truth collides count as 0, as in VAD's obj_box_col).
// Pure functions, thread-compatible.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "scene/json_cursor.h"
#include "scene/scene.h"
#include "tools/eval/e2e_predictions.h"

namespace mambabev {

inline constexpr int kPlanningHorizons = 3;  // 1 s, 2 s, 3 s

struct PlanningConfig {
  int grid_cells = 200;
  double cell_m = 0.5;
  double ego_width_m = 1.85;
  double ego_length_m = 4.084;
  double ego_center_ahead_m = 0.5;
};

struct PlanningSample {
  std::vector<GroundTruthBox> agents;          // ground truth of the frame
  std::optional<FutureTrajectory> ego_future;  // ground truth
  Trajectory plan{};                           // predicted waypoints, ego frame
};

struct PlanningMetrics {
  std::array<double, kPlanningHorizons> l2_m{};            // NaN when nothing was evaluated
  std::array<double, kPlanningHorizons> collision_rate{};  // fraction of steps, 0..1
  int64_t num_evaluated = 0;
  int64_t num_skipped = 0;  // no or partial ground-truth ego future
};

// Per-step occupancy of the other agents for one sample.
class OccupancyGrid {
 public:
  OccupancyGrid(const std::vector<GroundTruthBox>& agents, const PlanningConfig& config);
  bool Occupied(int step, int ix, int iy) const;
  // Whether the ego box placed at `waypoint` overlaps an occupied cell at `step`.
  bool EgoCollides(int step, const Vec2& waypoint) const;

 private:
  void FillBox(int step, const Vec2& center, double yaw, double width, double length);
  double CellCenter(int index) const;
  // Range of cell indices whose centres may lie in [lo, hi] (clipped to the grid).
  std::pair<int, int> CellRange(double lo, double hi) const;

  PlanningConfig config_;
  std::vector<std::vector<bool>> occupied_;  // [step][ix * grid_cells + iy]
};

PlanningMetrics EvaluatePlanning(const std::vector<PlanningSample>& samples,
                                 const PlanningConfig& config = {});

// {"l2_m": {"1s", "2s", "3s"}, "collision_rate": {...}, "num_evaluated", "num_skipped", "config"}.
Json PlanningMetricsToJson(const PlanningMetrics& metrics, const PlanningConfig& config);
std::string FormatPlanningSummary(const PlanningMetrics& metrics);

}  // namespace mambabev
