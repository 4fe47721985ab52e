#include "tools/scene_cli/scene_cli.h"

#include "base/command_line.h"
#include "tools/scene_cli/exit_codes.h"
#include "tools/scene_cli/nuscenes_cli.h"
#include "tools/synth/synth_cli.h"

namespace mambabev {

namespace {

static_assert(kSceneExitBadInput == kExitUsageError);

struct Subcommand {
  const char* name;
  const char* (*usage)();
  int (*run)(const std::vector<std::string>& args, std::ostream& out, std::ostream& err);
};

// One row per subcommand; args passed to `run` start with the subcommand's name.
constexpr Subcommand kSubcommands[] = {
    {"nuscenes", &NuScenesUsage, &RunNuScenesCommand},
    {"synth", &SynthUsage, &RunSynthCommand},
};

void PrintUsage(std::ostream& os) {
  os << "usage: mambabev-scene <subcommand> --flag=value ...\n";
  for (const Subcommand& s : kSubcommands) os << s.usage();
  os << "mambabev-scene <subcommand> --help lists the subcommand's flags.\n";
  os << "Exit codes: 0 ok, 1 an output could not be written, 2 usage error or invalid input.\n";
}

}  // namespace

int RunSceneCli(const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  if (args.empty()) {
    PrintUsage(err);
    return kSceneExitBadInput;
  }
  if (args[0] == "help" || args[0] == "--help" || args[0] == "-h") {
    PrintUsage(out);
    return kSceneExitOk;
  }
  for (const Subcommand& s : kSubcommands) {
    if (args[0] == s.name) return s.run(args, out, err);
  }
  err << "mambabev-scene: unknown subcommand \"" << args[0] << "\"\n";
  PrintUsage(err);
  return kSceneExitBadInput;
}

}  // namespace mambabev
