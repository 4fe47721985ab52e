// mambabev-synth-bench: time of the synthetic scene generator per frame, on one core.
//   mambabev-synth-bench [--frames=8] [--width=1600 --height=900] [--objects=40] [--seed=1]
// The flags are `mambabev-scene synth`'s own (tools/synth/synth_cli.cpp); the bench's defaults
// differ only in --frames (8) and --seed (1).
// Prints, per stage, the mean thread CPU time and wall time per frame: world generation (once),
// RenderFrame (ground truth, lidar counts and 6 camera images) and JPEG encoding (6 images,
// quality 90).
#include <time.h>

#include <chrono>
#include <cstdio>
#include <iostream>
#include <optional>
#include <string>
#include <vector>

#include "absl/flags/declare.h"
#include "absl/flags/flag.h"
#include "base/command_line.h"
#include "tools/synth/synth_scene.h"

ABSL_DECLARE_FLAG(int, frames);
ABSL_DECLARE_FLAG(uint64_t, seed);
ABSL_DECLARE_FLAG(int, width);
ABSL_DECLARE_FLAG(int, height);
ABSL_DECLARE_FLAG(int, objects);

namespace {

double ThreadCpuSeconds() {
  timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

double WallSeconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

struct Timer {
  double cpu0 = ThreadCpuSeconds(), wall0 = WallSeconds();
  double cpu() const { return ThreadCpuSeconds() - cpu0; }
  double wall() const { return WallSeconds() - wall0; }
};


}  // namespace

int main(int argc, char** argv) {
  const mambabev::CommandSpec spec{
      "mambabev-synth-bench",
      "  mambabev-synth-bench [--frames=8] [--width=1600 --height=900] [--objects=40] [--seed=1]\n"
      "Time per frame of the synthetic scene generator on one core, as a table.\n"
      "Without --frames / --seed it renders 8 frames of seed 1.\n",
      {"frames", "seed", "width", "height", "objects"},
      {}};
  mambabev::ParsedCommandLine parsed;
  if (const std::optional<int> exit_code = mambabev::HandleCommandLine(
          spec, mambabev::Arguments(argc, argv), std::cout, std::cerr, &parsed)) {
    return *exit_code;
  }
  mambabev::SynthOptions options;
  options.frames = parsed.given.count("frames") ? absl::GetFlag(FLAGS_frames) : 8;
  options.width = absl::GetFlag(FLAGS_width);
  options.height = absl::GetFlag(FLAGS_height);
  options.objects = absl::GetFlag(FLAGS_objects);
  options.seed = parsed.given.count("seed") ? absl::GetFlag(FLAGS_seed) : 1;
  const absl::Status valid = mambabev::ValidateSynthOptions(options);
  if (!valid.ok()) {
    std::fprintf(stderr, "%s\n", std::string(valid.message()).c_str());
    return 2;
  }
  Timer gen;
  const mambabev::SynthWorld world = mambabev::GenerateWorld(options);
  const double gen_cpu = gen.cpu(), gen_wall = gen.wall();
  double render_cpu = 0, render_wall = 0, jpeg_cpu = 0, jpeg_wall = 0;
  size_t boxes = 0, jpeg_bytes = 0;
  mambabev::RenderedFrame frame;
  for (int k = 0; k < options.frames; ++k) {
    Timer render;
    mambabev::RenderFrame(world, options, k, &frame);
    render_cpu += render.cpu();
    render_wall += render.wall();
    boxes += frame.frame.ground_truth->boxes.size();
    Timer jpeg;
    for (const mambabev::RenderTarget& image : frame.images) jpeg_bytes += mambabev::EncodeJpeg(image).size();
    jpeg_cpu += jpeg.cpu();
    jpeg_wall += jpeg.wall();
  }
  const double n = options.frames;
  std::printf(
      "synthetic frames: %d x 6 cameras of %dx%d, %zu objects on the route, %.1f boxes/frame\n",
      options.frames, options.width, options.height, world.objects().size(), boxes / n);
  std::printf("%-28s %10s %10s\n", "stage", "cpu_ms", "wall_ms");
  std::printf("%-28s %10.1f %10.1f\n", "generate world (once)", 1e3 * gen_cpu, 1e3 * gen_wall);
  std::printf("%-28s %10.1f %10.1f\n", "render frame (6 cameras)", 1e3 * render_cpu / n,
              1e3 * render_wall / n);
  std::printf("%-28s %10.1f %10.1f\n", "jpeg q90 (6 images)", 1e3 * jpeg_cpu / n,
              1e3 * jpeg_wall / n);
  std::printf("jpeg bytes per frame: %.0f\n", jpeg_bytes / n);
  return 0;
}
