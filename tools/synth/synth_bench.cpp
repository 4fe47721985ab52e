// mambabev-synth-bench: time of the synthetic scene generator per frame, on one core.
//   mambabev-synth-bench [--frames=8] [--width=1600 --height=900] [--objects=40] [--seed=1]
// Prints, per stage, the mean thread CPU time and wall time per frame: world generation (once),
// RenderFrame (ground truth, lidar counts and 6 camera images) and JPEG encoding (6 images,
// quality 90).
#include <time.h>

#include <chrono>
#include <cstdio>
#include <string>
#include <vector>

#include "absl/strings/numbers.h"
#include "tools/synth/synth_scene.h"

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
  mambabev::SynthOptions options;
  options.frames = 8;
  options.seed = 1;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const size_t eq = a.find('=');
    const std::string key = eq == std::string::npos ? a : a.substr(0, eq);
    const std::string value = eq == std::string::npos ? "" : a.substr(eq + 1);
    bool ok = false;
    if (key == "--frames") ok = absl::SimpleAtoi(value, &options.frames);
    if (key == "--width") ok = absl::SimpleAtoi(value, &options.width);
    if (key == "--height") ok = absl::SimpleAtoi(value, &options.height);
    if (key == "--objects") ok = absl::SimpleAtoi(value, &options.objects);
    if (key == "--seed") ok = absl::SimpleAtoi(value, &options.seed);
    if (!ok) {
      std::fprintf(stderr, "bad argument %s\n", a.c_str());
      return 2;
    }
  }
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
