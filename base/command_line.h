// The command-line rules of every mambabev binary and subcommand, over Abseil
// flags (ABSL_FLAG):
//   --name=value      a flag of the command; a bool flag also takes plain
//   --name (true)
//   --help, -h        the command's help (CommandHelp) on stdout, exit 0
//   anything else     a positional argument, refused beyond the command's count
// Refused, each with a message naming the argument: a flag the command does not
// take (also one that is defined for another subcommand of the same binary), a
// flag given twice (Abseil alone lets the last one win), a value that does not
// parse as the flag's type, a non-bool flag without "=value", and a required
// flag missing or given empty.
//
// Abseil flags are process-wide: ParseCommandLine first sets every flag of the
// command back to its default, so a process (a test) may parse several command
// lines one after another. It does not synchronise with readers of those flags
// on other threads.
#pragma once

#include <optional>
#include <ostream>
#include <set>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace mambabev {

// What one command (a binary, or one subcommand of a binary) accepts.
struct CommandSpec {
  std::string name;                   // as errors and the help name it: "mambabev-scene synth"
  std::string usage;                  // the usage lines (synopsis, then what it does), each
                                      // ending in '\n'
  std::vector<std::string> flags;     // the Abseil flags it takes, by name (without "--")
  std::vector<std::string> required;  // of `flags`, those it cannot run without
  int max_positional = 0;             // arguments that are not flags
};

struct ParsedCommandLine {
  bool help = false;            // --help or -h was given; nothing else was checked
  std::set<std::string> given;  // the flags given, by name
  std::vector<std::string> positional;
};

// Resets the flags of `spec` to their defaults, then parses `args` (without the
// program's name, nor a subcommand's name) into them. InvalidArgument naming
// the argument for anything the rules above refuse.
absl::StatusOr<ParsedCommandLine> ParseCommandLine(const CommandSpec& spec,
                                                   const std::vector<std::string>& args);

// The help: "usage:\n" + spec.usage, then "flags:\n" and one line per flag of
// `spec` with its Abseil help text and default (or "required").
std::string CommandHelp(const CommandSpec& spec);

// Writes "<spec.name>: <message>\nusage:\n<spec.usage>" (and where the flags
// are listed) on `err`: the shape of every usage error.
void PrintUsageError(const CommandSpec& spec, const absl::Status& status, std::ostream& err);

// The exit code of a usage error, in every binary.
inline constexpr int kExitUsageError = 2;

// ParseCommandLine with the outcome printed. For --help, writes CommandHelp on
// `out` and returns 0; for an error, writes PrintUsageError on `err` and
// returns kExitUsageError: the exit code either way. nullopt: the command runs,
// with the parse in *parsed.
std::optional<int> HandleCommandLine(const CommandSpec& spec, const std::vector<std::string>& args,
                                     std::ostream& out, std::ostream& err,
                                     ParsedCommandLine* parsed);

// The error of a value a flag cannot take: "--<flag>: expected <expected>, got
// \"<text>\"", naming `flag` (RefusedArgument).
absl::Status InvalidFlagValue(absl::string_view flag, absl::string_view expected,
                              absl::string_view text);

// A usage error (InvalidArgument, `message`) that names `argument`: a flag's name without "--",
// or an argument that is no flag as given.
absl::Status UsageError(absl::string_view argument, absl::string_view message);

// The argument a usage error names (ParseCommandLine's, InvalidFlagValue's, UsageError's): "seed"
// for "--seed given twice", "seed=1" for "expected --flag=value, got \"seed=1\"". Empty for any
// other status.
std::string RefusedArgument(const absl::Status& status);

// The names of the Abseil flags defined in source file `file` (pass __FILE__ from the file that
// defines a binary's flags), sorted: a spec's flag list that cannot drift from the ABSL_FLAGs.
std::vector<std::string> FlagsDefinedIn(absl::string_view file);

// argv[first..argc) as strings: the arguments after the program's name (first =
// 1).
std::vector<std::string> Arguments(int argc, char** argv, int first = 1);

}  // namespace mambabev
