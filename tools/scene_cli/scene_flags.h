// The Abseil flags that more than one subcommand of mambabev-scene takes
// (command_line.h), each defined once for the binary: --out (every subcommand's
// output directory) and --scenes (synth: how many scenes; nuscenes: which
// scenes, by name), a string each subcommand reads its own way.
#pragma once

#include <string>

#include "absl/flags/declare.h"

ABSL_DECLARE_FLAG(std::string, out);
ABSL_DECLARE_FLAG(std::string, scenes);
