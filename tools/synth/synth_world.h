// The world of one synthetic scene: a road (RoadPath), the ego's speed along its lane, and
// objects moving along lanes or standing still, all as functions of time, so every frame's
// ground truth is exact. GenerateWorld draws a world from a seed (docs/synthetic_scenes.md);
// tests build worlds by hand with AddObject.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "scene/geometry.h"
#include "tools/synth/mesh.h"
#include "tools/synth/road_path.h"

namespace mambabev {

// Objects are annotated (and drawn) while their centre lies in this square around the ego
// (ego frame |x|, |y| <= 51.2 m: BEVFormer's perception range).
inline constexpr double kAnnotatedHalfRangeM = 51.2;

struct SynthOptions {
  int frames = 40;  // keyframes in the scene, >= 1
  uint64_t seed = 0;
  int scene_index = 0;  // scene k of a run draws from DeriveSeed(seed, k)
  double hz = 2.0;      // keyframe rate (nuScenes: 2 Hz)
  int width = 1600;     // image size; the rig's intrinsics are scaled to it
  int height = 900;
  int objects = 40;  // about how many objects lie in the annotated square at a time
};

// The ego's speed along its lane: mean + amplitude * sin(omega * t + phase), t in seconds.
struct EgoSpeedProfile {
  double mean_mps = 8.0;
  double amplitude_mps = 0.0;
  double omega_radps = 0.0;
  double phase_rad = 0.0;

  double Speed(double t_s) const;
  double Acceleration(double t_s) const;
  double Distance(double t_s) const;  // arc length driven since t = 0
};

struct SynthObject {
  int class_index = 0;          // DetectionClassNames() order
  std::string instance_id;      // stable over the scene
  Vec3 size_wlh{};              // m
  double s0_m = 0.0;            // road arc length at t = 0
  double d_m = 0.0;             // lateral road coordinate (constant)
  double speed_mps = 0.0;       // signed speed along +s; 0 for static objects
  double yaw_offset_rad = 0.0;  // heading relative to the road's +s direction
  bool with_rider = false;      // motorcycles and bicycles
  double brightness = 1.0;      // albedo scale of the class colour
};

struct ObjectState {
  Vec3 center_global{};  // box centre (z = half the height: objects stand on the ground)
  double yaw_global = 0.0;
};

class SynthWorld {
 public:
  SynthWorld(RoadPath road, EgoSpeedProfile ego_speed);

  // Adds an object and builds its mesh.
  void AddObject(SynthObject object);

  const RoadPath& road() const { return road_; }
  const EgoSpeedProfile& ego_speed() const { return ego_speed_; }
  const std::vector<SynthObject>& objects() const { return objects_; }
  const Mesh& mesh(size_t i) const { return meshes_[i]; }
  double mesh_radius_m(size_t i) const { return radii_[i]; }

  // The ego drives d = 0 from s = 0 at t = 0; its origin is on the ground (global z = 0).
  double EgoS(double t_s) const { return ego_speed_.Distance(t_s); }
  Pose EgoPose(double t_s) const;  // ego -> global, a rotation about z only
  ObjectState ObjectAt(size_t i, double t_s) const;

 private:
  RoadPath road_;
  EgoSpeedProfile ego_speed_;
  std::vector<SynthObject> objects_;
  std::vector<Mesh> meshes_;
  std::vector<double> radii_;
};

// Draws the world of options.seed / options.scene_index. No two objects' footprints (and no
// object and the ego's) overlap at any frame time or future step (t + 0.5 s .. t + 3 s), and
// with options.objects >= 10 every class is annotated in at least one frame.
SynthWorld GenerateWorld(const SynthOptions& options);

}  // namespace mambabev
