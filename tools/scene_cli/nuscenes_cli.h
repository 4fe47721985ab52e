// The `nuscenes` subcommand of mambabev-scene (docs/nuscenes.md):
//   mambabev-scene nuscenes --dataroot=DIR --version=v1.0-mini --out=DIR [--scenes=NAME,...]
// Converts the release's scenes (all, or the named ones) into OUT/<scene name>, one scene
// directory each. Every selected scene is converted in memory before the first is written, so an
// input error writes nothing. Prints one line per scene on `out`, errors on `err`.
// Exit codes: tools/scene_cli/exit_codes.h (2 for flag errors and bad input, 1 when an output
// cannot be written).
#pragma once

#include <ostream>
#include <string>
#include <vector>

namespace mambabev {

// `args` starts with the subcommand name ("nuscenes").
int RunNuScenesCommand(const std::vector<std::string>& args, std::ostream& out, std::ostream& err);

// The usage lines of the subcommand, for the dispatcher's help.
const char* NuScenesUsage();

}  // namespace mambabev
