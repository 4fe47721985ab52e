#include "base/command_line.h"

#include <algorithm>
#include <cstdint>

#include "absl/flags/commandlineflag.h"
#include "absl/flags/reflection.h"
#include "absl/strings/cord.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"

namespace mambabev {
namespace {

bool Contains(const std::vector<std::string>& names, absl::string_view name) {
  return std::find(names.begin(), names.end(), name) != names.end();
}

// The flag's handle; every name of a CommandSpec names a defined flag (a
// programming error otherwise, reported as Internal).
absl::StatusOr<absl::CommandLineFlag*> FindFlag(absl::string_view name) {
  absl::CommandLineFlag* flag = absl::FindCommandLineFlag(name);
  if (flag == nullptr) return absl::InternalError(absl::StrCat("no flag --", name, " is defined"));
  return flag;
}

// What a value of the flag's type looks like, for the error of one that does
// not parse.
const char* ExpectedValue(const absl::CommandLineFlag& flag) {
  if (flag.IsOfType<bool>()) return "true or false";
  if (flag.IsOfType<uint64_t>() || flag.IsOfType<uint32_t>()) return "an unsigned 64-bit integer";
  if (flag.IsOfType<int>() || flag.IsOfType<int64_t>()) return "an integer";
  if (flag.IsOfType<double>() || flag.IsOfType<float>()) return "a number";
  return "a valid value";
}

// The payload of a usage error that holds the argument it names.
constexpr char kRefusedArgumentUrl[] = "type.mambabev/command_line.refused_argument";

absl::Status Malformed(absl::string_view arg) {
  return UsageError(arg, absl::StrCat("expected --flag=value, got \"", arg, "\""));
}

}  // namespace

absl::Status UsageError(absl::string_view argument, absl::string_view message) {
  absl::Status status = absl::InvalidArgumentError(message);
  status.SetPayload(kRefusedArgumentUrl, absl::Cord(argument));
  return status;
}

std::string RefusedArgument(const absl::Status& status) {
  const auto argument = status.GetPayload(kRefusedArgumentUrl);  // absl::optional<absl::Cord>
  return argument.has_value() ? std::string(*argument) : std::string();
}

absl::Status InvalidFlagValue(absl::string_view flag, absl::string_view expected,
                              absl::string_view text) {
  return UsageError(flag, absl::StrCat("--", flag, ": expected ", expected, ", got \"", text, "\""));
}

absl::StatusOr<ParsedCommandLine> ParseCommandLine(const CommandSpec& spec,
                                                   const std::vector<std::string>& args) {
  ParsedCommandLine parsed;
  for (const std::string& arg : args) {
    if (arg == "--help" || arg == "-h") {
      parsed.help = true;
      return parsed;
    }
  }
  for (const std::string& name : spec.flags) {
    absl::StatusOr<absl::CommandLineFlag*> flag = FindFlag(name);
    if (!flag.ok()) return flag.status();
    std::string error;
    if (!(*flag)->ParseFrom((*flag)->DefaultValue(), &error)) {
      return absl::InternalError(absl::StrCat("--", name, ": default: ", error));
    }
  }
  for (const std::string& arg : args) {
    if (!absl::StartsWith(arg, "--")) {
      if (static_cast<int>(parsed.positional.size()) == spec.max_positional) return Malformed(arg);
      parsed.positional.push_back(arg);
      continue;
    }
    const size_t eq = arg.find('=');
    const std::string name = arg.substr(2, eq == std::string::npos ? std::string::npos : eq - 2);
    if (!Contains(spec.flags, name)) {
      return UsageError(name, absl::StrCat("unknown flag --", name));
    }
    absl::StatusOr<absl::CommandLineFlag*> flag = FindFlag(name);
    if (!flag.ok()) return flag.status();
    if (eq == std::string::npos && !(*flag)->IsOfType<bool>()) return Malformed(arg);
    if (!parsed.given.insert(name).second) {
      return UsageError(name, absl::StrCat("--", name, " given twice"));
    }
    const std::string value = eq == std::string::npos ? "true" : arg.substr(eq + 1);
    if (value.empty() && Contains(spec.required, name)) {
      return UsageError(name, absl::StrCat("--", name, " is required"));
    }
    std::string error;
    if (!(*flag)->ParseFrom(value, &error)) {
      return InvalidFlagValue(name, ExpectedValue(**flag), value);
    }
  }
  for (const std::string& name : spec.required) {
    absl::StatusOr<absl::CommandLineFlag*> flag = FindFlag(name);
    if (!flag.ok()) return flag.status();
    if (!parsed.given.count(name) || (*flag)->CurrentValue().empty()) {
      return UsageError(name, absl::StrCat("--", name, " is required"));
    }
  }
  return parsed;
}

std::string CommandHelp(const CommandSpec& spec) {
  std::string help = absl::StrCat("usage:\n", spec.usage, "flags:\n");
  for (const std::string& name : spec.flags) {
    const absl::CommandLineFlag* flag = absl::FindCommandLineFlag(name);
    if (flag == nullptr) continue;  // ParseCommandLine reports it
    const std::string def = flag->DefaultValue();
    absl::StrAppend(&help, "  --", name, ": ", flag->Help(),
                    Contains(spec.required, name) ? " (required)"
                    : def.empty()                 ? ""
                                                  : absl::StrCat(" (default ", def, ")"),
                    "\n");
  }
  return help;
}

void PrintUsageError(const CommandSpec& spec, const absl::Status& status, std::ostream& err) {
  err << spec.name << ": " << status.message() << "\nusage:\n"
      << spec.usage << "(" << spec.name << " --help lists the flags)\n";
}

std::optional<int> HandleCommandLine(const CommandSpec& spec, const std::vector<std::string>& args,
                                     std::ostream& out, std::ostream& err,
                                     ParsedCommandLine* parsed) {
  absl::StatusOr<ParsedCommandLine> result = ParseCommandLine(spec, args);
  if (!result.ok()) {
    PrintUsageError(spec, result.status(), err);
    return kExitUsageError;
  }
  *parsed = *std::move(result);
  if (parsed->help) {
    out << CommandHelp(spec);
    return 0;
  }
  return std::nullopt;
}

std::vector<std::string> Arguments(int argc, char** argv, int first) {
  return first < argc ? std::vector<std::string>(argv + first, argv + argc)
                      : std::vector<std::string>();
}

std::vector<std::string> FlagsDefinedIn(absl::string_view file) {
  // Abseil records a flag's file without its leading slashes (its default normalize_filename).
  const size_t start = file.find_first_not_of("/\\");
  file.remove_prefix(start == absl::string_view::npos ? file.size() : start);
  std::vector<std::string> names;
  for (const auto& [name, flag] : absl::GetAllFlags()) {
    if (flag->Filename() == file) names.emplace_back(name);
  }
  std::sort(names.begin(), names.end());
  return names;
}

}  // namespace mambabev
