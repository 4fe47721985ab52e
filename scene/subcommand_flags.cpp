#include "scene/subcommand_flags.h"

#include "absl/strings/str_cat.h"

namespace mambabev {

absl::StatusOr<SubcommandFlags> ParseSubcommandFlags(const std::vector<std::string>& args,
                                                     const std::set<std::string>& allowed,
                                                     const std::vector<std::string>& required) {
  SubcommandFlags flags;
  const std::string command = args.empty() ? "" : args[0];
  for (size_t i = 1; i < args.size(); ++i) {
    const std::string& a = args[i];
    const size_t eq = a.find('=');
    if (a.rfind("--", 0) != 0 || eq == std::string::npos) {
      return absl::InvalidArgumentError(absl::StrCat("expected --flag=value, got \"", a, "\""));
    }
    const std::string key = a.substr(2, eq - 2);
    if (!allowed.count(key)) {
      return absl::InvalidArgumentError(absl::StrCat("unknown flag --", key, " for ", command));
    }
    if (!flags.emplace(key, a.substr(eq + 1)).second) {
      return absl::InvalidArgumentError(absl::StrCat("--", key, " given twice"));
    }
  }
  for (const std::string& key : required) {
    const auto it = flags.find(key);
    if (it == flags.end() || it->second.empty()) {
      return absl::InvalidArgumentError(absl::StrCat("--", key, " is required"));
    }
  }
  return flags;
}

}  // namespace mambabev
