#include "tools/flags/tool_flags.h"

#include "absl/flags/flag.h"

ABSL_FLAG(std::string, out, "",
          "the output directory (mambabev-scene synth without --scenes: the scene directory "
          "itself; mambabev-train: the run's directory)");
ABSL_FLAG(std::string, scenes, "",
          "synth: how many scenes to write, 1..1000, as OUT/synth-SEED-000 ..; nuscenes: the "
          "scenes to convert, comma-separated names (default: every scene of the release); "
          "mambabev-eval, mambabev-train: scene directories or directories holding them, "
          "comma-separated");
