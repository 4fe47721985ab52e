#include "scene/subcommand_flags.h"

#include <gtest/gtest.h>

namespace mambabev {
namespace {

absl::Status ParseStatus(const std::vector<std::string>& args) {
  return ParseSubcommandFlags(args, {"out", "seed", "hz"}, {"out", "seed"}).status();
}

TEST(SubcommandFlagsTest, ParsesKeyValuePairs) {
  absl::StatusOr<SubcommandFlags> flags =
      ParseSubcommandFlags({"synth", "--out=a=b", "--seed=3"}, {"out", "seed", "hz"}, {"out"});
  ASSERT_TRUE(flags.ok()) << flags.status();
  EXPECT_EQ(*flags, (SubcommandFlags{{"out", "a=b"}, {"seed", "3"}}));
}

TEST(SubcommandFlagsTest, NamesTheBadArgument) {
  EXPECT_EQ(ParseStatus({"synth", "--out=x", "seed=1"}).message(),
            "expected --flag=value, got \"seed=1\"");
  EXPECT_EQ(ParseStatus({"synth", "--out=x", "--seed"}).message(),
            "expected --flag=value, got \"--seed\"");
  EXPECT_EQ(ParseStatus({"synth", "--out=x", "--frames=2"}).message(),
            "unknown flag --frames for synth");
  EXPECT_EQ(ParseStatus({"synth", "--out=x", "--out=y", "--seed=1"}).message(),
            "--out given twice");
  EXPECT_EQ(ParseStatus({"synth", "--out=x", "--seed="}).message(), "--seed is required");
  EXPECT_EQ(ParseStatus({"synth", "--seed=1"}).code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace mambabev
