// The "--key=value" arguments of a tool's subcommand (mambabev-scene synth / nuscenes,
// mambabev-eval detection / motion / planning), parsed one way for all of them.
//
// Threading: pure function.
#pragma once

#include <map>
#include <set>
#include <string>
#include <vector>

#include "absl/status/statusor.h"

namespace mambabev {

using SubcommandFlags = std::map<std::string, std::string>;

// args[0] is the subcommand's name, the rest its arguments. InvalidArgument, naming the
// argument, for one that is not "--key=value" ("expected --flag=value, got \"x\""), a key not
// in `allowed` ("unknown flag --k for synth"), a key given twice ("--k given twice") or a
// `required` key missing or empty ("--k is required").
absl::StatusOr<SubcommandFlags> ParseSubcommandFlags(const std::vector<std::string>& args,
                                                     const std::set<std::string>& allowed,
                                                     const std::vector<std::string>& required);

}  // namespace mambabev
