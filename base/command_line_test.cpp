#include "base/command_line.h"

#include <gtest/gtest.h>

#include <sstream>

#include "absl/flags/flag.h"

ABSL_FLAG(std::string, out, "", "output directory");
ABSL_FLAG(uint64_t, seed, 7, "random seed");
ABSL_FLAG(double, hz, 2.0, "frame rate");
ABSL_FLAG(bool, video, false, "also write a video");
ABSL_FLAG(int, frames, 0, "frames (another subcommand's)");

namespace mambabev {
namespace {

const CommandSpec& Synth() {
  static const CommandSpec* const kSpec =
      new CommandSpec{"tool synth",
                      "  tool synth --out=DIR --seed=S [--hz=2] [--video]\n",
                      {"out", "seed", "hz", "video"},
                      {"out", "seed"}};
  return *kSpec;
}

absl::Status ParseStatus(const std::vector<std::string>& args) {
  return ParseCommandLine(Synth(), args).status();
}

TEST(CommandLineTest, ParsesIntoTheFlagsAndResetsThemFirst) {
  absl::StatusOr<ParsedCommandLine> parsed =
      ParseCommandLine(Synth(), {"--out=a=b", "--seed=3", "--video"});
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  EXPECT_EQ(absl::GetFlag(FLAGS_out), "a=b");
  EXPECT_EQ(absl::GetFlag(FLAGS_seed), 3u);
  EXPECT_TRUE(absl::GetFlag(FLAGS_video));
  EXPECT_EQ(parsed->given, (std::set<std::string>{"out", "seed", "video"}));
  EXPECT_FALSE(parsed->help);

  parsed = ParseCommandLine(Synth(), {"--out=c", "--seed=4", "--video=false", "--hz=0.5"});
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  EXPECT_FALSE(absl::GetFlag(FLAGS_video));
  EXPECT_EQ(absl::GetFlag(FLAGS_hz), 0.5);
  parsed = ParseCommandLine(Synth(), {"--out=c", "--seed=4"});
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  EXPECT_EQ(absl::GetFlag(FLAGS_hz), 2.0);  // the previous parse's value is gone
}

TEST(CommandLineTest, NamesTheBadArgument) {
  EXPECT_EQ(ParseStatus({"--out=x", "seed=1"}).message(), "expected --flag=value, got \"seed=1\"");
  EXPECT_EQ(ParseStatus({"--out=x", "--seed"}).message(), "expected --flag=value, got \"--seed\"");
  EXPECT_EQ(ParseStatus({"--out=x", "--frames=2"}).message(), "unknown flag --frames");
  EXPECT_EQ(ParseStatus({"--out=x", "--colour=red"}).message(), "unknown flag --colour");
  EXPECT_EQ(ParseStatus({"--out=x", "--out=y", "--seed=1"}).message(), "--out given twice");
  EXPECT_EQ(ParseStatus({"--out=x", "--seed="}).message(), "--seed is required");
  EXPECT_EQ(ParseStatus({"--seed=1"}).message(), "--out is required");
  EXPECT_EQ(ParseStatus({"--seed=1"}).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ParseStatus({"--out=x", "--seed=-3"}).message(),
            "--seed: expected an unsigned 64-bit integer, got \"-3\"");
  EXPECT_EQ(ParseStatus({"--out=x", "--seed=1", "--hz=fast"}).message(),
            "--hz: expected a number, got \"fast\"");
  EXPECT_EQ(ParseStatus({"--out=x", "--seed=1", "--video=maybe"}).message(),
            "--video: expected true or false, got \"maybe\"");
}

TEST(CommandLineTest, AUsageErrorCarriesTheArgumentItNames) {
  EXPECT_EQ(RefusedArgument(ParseStatus({"--out=x", "seed=1"})), "seed=1");
  EXPECT_EQ(RefusedArgument(ParseStatus({"--out=x", "--colour=red"})), "colour");
  EXPECT_EQ(RefusedArgument(ParseStatus({"--out=x", "--out=y", "--seed=1"})), "out");
  EXPECT_EQ(RefusedArgument(ParseStatus({"--out=x", "--seed="})), "seed");
  EXPECT_EQ(RefusedArgument(ParseStatus({"--seed=1"})), "out");
  EXPECT_EQ(RefusedArgument(ParseStatus({"--out=x", "--seed=1", "--hz=fast"})), "hz");
  EXPECT_EQ(RefusedArgument(InvalidFlagValue("hz", "a rate", "x")), "hz");
  const absl::Status both = UsageError("out", "--out excludes --video");
  EXPECT_EQ(both.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(both.message(), "--out excludes --video");
  EXPECT_EQ(RefusedArgument(both), "out");
  EXPECT_EQ(RefusedArgument(absl::InvalidArgumentError("--out is bad")), "");
  EXPECT_EQ(RefusedArgument(absl::OkStatus()), "");
}

TEST(CommandLineTest, PositionalArgumentsUpToTheCommandsCount) {
  CommandSpec spec = Synth();
  spec.required.clear();
  spec.max_positional = 1;
  absl::StatusOr<ParsedCommandLine> parsed = ParseCommandLine(spec, {"info", "--out=x"});
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  EXPECT_EQ(parsed->positional, std::vector<std::string>{"info"});
  EXPECT_EQ(ParseCommandLine(spec, {"info", "more"}).status().message(),
            "expected --flag=value, got \"more\"");
}

TEST(CommandLineTest, HelpListsTheFlagsAndErrorsTheUsage) {
  std::ostringstream out, err;
  ParsedCommandLine parsed;
  EXPECT_EQ(HandleCommandLine(Synth(), {"--bogus", "--help"}, out, err, &parsed), 0);
  EXPECT_EQ(out.str(),
            "usage:\n"
            "  tool synth --out=DIR --seed=S [--hz=2] [--video]\n"
            "flags:\n"
            "  --out: output directory (required)\n"
            "  --seed: random seed (required)\n"
            "  --hz: frame rate (default 2)\n"
            "  --video: also write a video (default false)\n");
  EXPECT_EQ(err.str(), "");
  EXPECT_EQ(HandleCommandLine(Synth(), {"--seed=1"}, out, err, &parsed), kExitUsageError);
  EXPECT_EQ(err.str(),
            "tool synth: --out is required\n"
            "usage:\n"
            "  tool synth --out=DIR --seed=S [--hz=2] [--video]\n"
            "(tool synth --help lists the flags)\n");
  EXPECT_FALSE(HandleCommandLine(Synth(), {"--out=x", "--seed=1"}, out, err, &parsed).has_value());
}

TEST(CommandLineTest, FlagsDefinedInListsExactlyOneFilesFlags) {
  EXPECT_EQ(FlagsDefinedIn(__FILE__),
            (std::vector<std::string>{"frames", "hz", "out", "seed", "video"}));
  EXPECT_TRUE(FlagsDefinedIn("no/such/file.cpp").empty());
}

}  // namespace
}  // namespace mambabev
