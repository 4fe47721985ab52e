// The Abseil flags that more than one tool command takes, each defined once: the tools'
// libraries (mambabev-scene's subcommands, mambabev-eval, mambabev-train) link into one test
// process, where a flag name may be registered only once (base/command_line.h).
//   --out     the command's output directory
//   --scenes  a string each command reads its own way: synth, how many scenes; nuscenes, which
//             scenes by name; mambabev-eval and mambabev-train, scene directories
#pragma once

#include <string>

#include "absl/flags/declare.h"

ABSL_DECLARE_FLAG(std::string, out);
ABSL_DECLARE_FLAG(std::string, scenes);
