#include "train/trainer.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <regex>
#include <set>
#include <sstream>

#include "train/heldout_evaluation.h"
#include "train/train_cli.h"

namespace mambabev {
namespace {

namespace fs = std::filesystem;

// Synthetic scenes at the small preset's camera size, made once for the whole suite.
class TrainerTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = fs::path(::testing::TempDir()) / ("mambabev_trainer_test_" + std::to_string(getpid()));
    fs::remove_all(root_);
    Synth("four", 4, 1);
    Synth("one", 1, 2);
  }
  static void TearDownTestSuite() { fs::remove_all(root_); }

  static void Synth(const std::string& name, int frames, int seed) {
    const std::string cmd = std::string(MAMBABEV_SCENE_BINARY) + " synth --out=" +
                            (root_ / name).string() + " --frames=" + std::to_string(frames) +
                            " --seed=" + std::to_string(seed) +
                            " --width=224 --height=126 --objects=20 > /dev/null";
    ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  }

  // The small preset (or `preset`) at a quarter of its image size, so that a step takes well
  // under a second.
  static TrainerOptions Options(const std::string& scene, const std::string& preset = "small") {
    TrainerOptions o;
    o.scene_paths = {(root_ / scene).string()};
    o.model = Preset(preset);
    o.model.image_height = 64;
    o.model.image_width = 128;
    o.model.content_height = 63;
    o.model.content_width = 112;
    o.steps = 20;
    o.schedule.warmup_iters = 0;
    o.seed = 7;
    return o;
  }

  static std::unique_ptr<Trainer> Make(const TrainerOptions& options) {
    absl::StatusOr<std::unique_ptr<Trainer>> t = Trainer::Create(options);
    EXPECT_TRUE(t.ok()) << t.status();
    return t.ok() ? *std::move(t) : nullptr;
  }

  static std::vector<StepReport> Reports(Trainer& trainer, int steps) {
    std::vector<StepReport> reports;
    for (int i = 0; i < steps; ++i) {
      absl::StatusOr<StepReport> r = trainer.Step();
      EXPECT_TRUE(r.ok()) << r.status();
      if (!r.ok()) break;
      reports.push_back(*std::move(r));
    }
    return reports;
  }

  static std::vector<double> Losses(Trainer& trainer, int steps) {
    std::vector<double> losses;
    for (const StepReport& r : Reports(trainer, steps)) losses.push_back(r.loss);
    return losses;
  }

  // Runs mambabev-train on scene "one" with `flag` added and expects the usage exit code and
  // `message` in what it wrote to its error stream.
  static void ExpectUsageError(const std::string& flag, const std::string& message) {
    std::ostringstream ignored, usage;
    EXPECT_EQ(RunTrainCli({"--scenes=" + (root_ / "one").string(),
                           "--out=" + (root_ / "refused_run").string(), flag},
                          ignored, usage, /*terminal=*/false),
              kTrainExitBadInput)
        << flag;
    EXPECT_NE(usage.str().find(message), std::string::npos) << flag << ": " << usage.str();
  }

  // A copy of scene `name` (manifest and images) under the name `copy`.
  static std::string EditedCopy(const std::string& name, const std::string& copy) {
    const fs::path dst = root_ / copy;
    fs::remove_all(dst);
    fs::copy(root_ / name, dst, fs::copy_options::recursive);
    return dst.string();
  }

  static fs::path root_;
};

fs::path TrainerTest::root_;

// 40 steps on one frame, then that frame scored as a held-out scene. On this machine the loss
// falls 10.56 -> 3.40 and the score rises from mAP 0, NDS 0.007 (the initial weights) to mAP
// 0.26, NDS 0.19; ten steps still score mAP 0. A trainer that does not step its optimiser, or
// whose loss does not fall, stays near the initial weights' score.
TEST_F(TrainerTest, OverfitsOneFrame) {
  TrainerOptions o = Options("one");
  o.queue_length = 1;
  o.optimizer.lr = 3e-3;
  o.steps = 40;
  std::unique_ptr<Trainer> trainer = Make(o);
  ASSERT_NE(trainer, nullptr);
  const std::vector<double> losses = Losses(*trainer, 40);
  ASSERT_EQ(losses.size(), 40u);
  EXPECT_LT(losses.back(), 0.5 * losses.front()) << "first " << losses.front() << " last " << losses.back();
  absl::StatusOr<std::unique_ptr<HeldOutEvaluator>> evaluator =
      HeldOutEvaluator::Open({(root_ / "one").string()}, o.model);
  ASSERT_TRUE(evaluator.ok()) << evaluator.status();
  const absl::StatusOr<HeldOutResult> result =
      (*evaluator)->Evaluate(trainer->model(), trainer->iteration());
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_GT(result->score.mean_ap, 0.05);
  EXPECT_GT(result->score.nd_score, 0.05);
}

// Mean of `field` over the first and the last `n` reports.
std::pair<double, double> FirstAndLast(const std::vector<StepReport>& r, double StepReport::*field,
                                       size_t n) {
  double first = 0.0, last = 0.0;
  for (size_t i = 0; i < n; ++i) {
    first += r[i].*field / static_cast<double>(n);
    last += r[r.size() - 1 - i].*field / static_cast<double>(n);
  }
  return {first, last};
}

TEST_F(TrainerTest, EndToEndHeadsLowerTheirLossesOnOneFrame) {
  TrainerOptions o = Options("one", "small-e2e");
  o.queue_length = 1;
  o.optimizer.lr = 3e-3;
  std::unique_ptr<Trainer> trainer = Make(o);
  ASSERT_NE(trainer, nullptr);
  const std::vector<StepReport> r = Reports(*trainer, 20);
  ASSERT_EQ(r.size(), 20u);
  EXPECT_TRUE(r[0].end_to_end);
  EXPECT_GT(r[0].loss_motion, 0.0);
  EXPECT_GT(r[0].loss_mode, 0.0);
  EXPECT_GT(r[0].loss_plan, 0.0);
  EXPECT_GT(r[0].loss, r[0].loss_motion + r[0].loss_mode + r[0].loss_plan);
  // On this machine: motion 1.40 -> 1.15, mode 0.26 -> 0.08, plan 0.97 -> 0.44.
  const auto [motion_first, motion_last] = FirstAndLast(r, &StepReport::loss_motion, 3);
  EXPECT_LT(motion_last, 0.9 * motion_first);
  const auto [mode_first, mode_last] = FirstAndLast(r, &StepReport::loss_mode, 3);
  EXPECT_LT(mode_last, 0.5 * mode_first);
  const auto [plan_first, plan_last] = FirstAndLast(r, &StepReport::loss_plan, 3);
  EXPECT_LT(plan_last, 0.6 * plan_first);
}

TEST_F(TrainerTest, DetectionPresetsHaveNoEndToEndParts) {
  TrainerOptions o = Options("one");
  o.queue_length = 1;
  const std::vector<StepReport> r = Reports(*Make(o), 1);
  ASSERT_EQ(r.size(), 1u);
  EXPECT_FALSE(r[0].end_to_end);
  EXPECT_EQ(r[0].loss_motion + r[0].loss_mode + r[0].loss_plan, 0.0);
}

// bfloat16 autocast: the first loss is float32's within bfloat16's rounding, training still
// lowers the loss (gradients reach the float32 weights through the casts), and the temporal
// queue's history frames and the end-to-end heads run under it.
TEST_F(TrainerTest, BFloat16AutocastTracksFloat32AndStillLearns) {
  TrainerOptions o = Options("one");
  o.queue_length = 1;
  o.optimizer.lr = 1e-3;
  const std::vector<double> f32 = Losses(*Make(o), 1);
  o.autocast = torch::kBFloat16;
  const std::vector<double> bf16 = Losses(*Make(o), 20);
  ASSERT_EQ(f32.size(), 1u);
  ASSERT_EQ(bf16.size(), 20u);
  EXPECT_NE(bf16.front(), f32.front());  // it did compute in bfloat16
  EXPECT_NEAR(bf16.front(), f32.front(), 0.03 * f32.front());
  EXPECT_LT(bf16.back(), 0.75 * bf16.front()) << "first " << bf16.front() << " last " << bf16.back();

  TrainerOptions queued = Options("four", "small-e2e");
  queued.autocast = torch::kBFloat16;
  const std::vector<StepReport> r = Reports(*Make(queued), 2);
  ASSERT_EQ(r.size(), 2u);
  EXPECT_GT(r[0].history_frames + r[1].history_frames, 0);  // two distinct frames: one is not first
  for (const StepReport& step : r) {
    EXPECT_FALSE(step.skipped);
    EXPECT_TRUE(std::isfinite(step.loss));
    EXPECT_GT(step.loss_motion, 0.0);
    EXPECT_GT(step.loss_plan, 0.0);
  }
}

TEST_F(TrainerTest, CommandLineRefusesAnAutocastTypeItCannotRun) {
  ExpectUsageError("--autocast=float16", "--autocast must be float32 or bfloat16; was \"float16\"");
}

TEST_F(TrainerTest, EndToEndHeadsNeedTheSceneFutureSteps) {
  TrainerOptions o = Options("one", "small-e2e");
  o.model.future_steps = 4;
  const auto t = Trainer::Create(o);
  ASSERT_EQ(t.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(t.status().message().find("future_steps 4"), std::string::npos) << t.status();
}

TEST_F(TrainerTest, SameSeedGivesIdenticalLossesAndAnotherSeedDoesNot) {
  const TrainerOptions o = Options("four");
  const std::vector<double> a = Losses(*Make(o), 3);
  const std::vector<double> b = Losses(*Make(o), 3);
  ASSERT_EQ(a.size(), 3u);
  EXPECT_EQ(a, b);
  TrainerOptions other = o;
  other.seed = 8;
  EXPECT_NE(Losses(*Make(other), 3), a);
}

TEST_F(TrainerTest, ResumedRunRepeatsTheUninterruptedRun) {
  // queue 3: history frames, dropout, BatchNorm stats; the end-to-end heads and their losses.
  const TrainerOptions o = Options("four", "small-e2e");
  const std::vector<double> whole = Losses(*Make(o), 4);
  ASSERT_EQ(whole.size(), 4u);

  const std::string dir = (root_ / "checkpoint").string();
  {
    std::unique_ptr<Trainer> first = Make(o);
    const std::vector<double> head = Losses(*first, 2);
    EXPECT_EQ(head, std::vector<double>(whole.begin(), whole.begin() + 2));
    ASSERT_TRUE(first->SaveCheckpoint(dir).ok());
  }
  std::unique_ptr<Trainer> resumed = Make(o);
  ASSERT_TRUE(resumed->Resume(dir).ok());
  EXPECT_EQ(resumed->iteration(), 2);
  const std::vector<double> tail = Losses(*resumed, 2);
  ASSERT_EQ(tail.size(), 2u);
  EXPECT_NEAR(tail[0], whole[2], 1e-6);
  EXPECT_NEAR(tail[1], whole[3], 1e-6);
  EXPECT_EQ(tail, std::vector<double>(whole.begin() + 2, whole.end()));  // bitwise on one machine

  TrainerOptions other = o;
  other.seed = 9;
  const absl::Status mismatch = Make(other)->Resume(dir);
  EXPECT_EQ(mismatch.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(mismatch.message().find("--seed=7"), std::string::npos) << mismatch;

  TrainerOptions latest = o;
  latest.queue_choice = QueueChoice::kLatest;
  const absl::Status queue_mismatch = Make(latest)->Resume(dir);
  EXPECT_EQ(queue_mismatch.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(queue_mismatch.message().find("--queue_frames=drop_one; this run has "
                                          "--queue_frames=latest"),
            std::string::npos)
      << queue_mismatch;
}

TEST_F(TrainerTest, QueueOfTheLatestFramesHasAStreamsGapsAndDropOneLeavesOneOut) {
  const TrainerOptions o = Options("four");
  absl::StatusOr<std::unique_ptr<SceneDataset>> data = SceneDataset::Open(o.scene_paths, o.model);
  ASSERT_TRUE(data.ok()) << data.status();
  const std::vector<SampleRef>& samples = (*data)->samples();
  const auto last = std::find_if(samples.begin(), samples.end(),
                                 [](const SampleRef& s) { return s.frame == 3; });
  ASSERT_NE(last, samples.end());
  Rng rng(1);
  EXPECT_EQ((*data)->QueueFrames(*last, 3, QueueChoice::kLatest, rng),
            (std::vector<size_t>{1, 2, 3}));
  EXPECT_EQ((*data)->QueueFrames(*last, 9, QueueChoice::kLatest, rng),
            (std::vector<size_t>{0, 1, 2, 3}));  // the scene's start bounds it
  std::set<std::vector<size_t>> seen;
  for (int i = 0; i < 50; ++i) seen.insert((*data)->QueueFrames(*last, 3, QueueChoice::kDropOne, rng));
  EXPECT_EQ(seen, (std::set<std::vector<size_t>>{{0, 1, 3}, {0, 2, 3}, {1, 2, 3}}));
}

// The network without temporal fusion never reads the previous map, so the trainer runs no
// history frame for it; the queue still decides the sample's previous frame (CAN vector, ego
// motion), which with `latest` is the frame before whatever the queue length.
TEST_F(TrainerTest, WithoutTemporalFusionNoHistoryFrameRunsAndTheQueueLengthChangesNoLoss) {
  TrainerOptions o = Options("four");
  o.model.temporal_fusion = false;
  o.queue_choice = QueueChoice::kLatest;
  o.queue_length = 2;
  const std::vector<StepReport> two = Reports(*Make(o), 3);
  o.queue_length = 4;
  const std::vector<StepReport> four = Reports(*Make(o), 3);
  ASSERT_EQ(two.size(), 3u);
  ASSERT_EQ(four.size(), 3u);
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(two[i].history_frames, 0);
    EXPECT_EQ(four[i].history_frames, 0);
    EXPECT_EQ(two[i].samples, four[i].samples);
    EXPECT_EQ(two[i].loss, four[i].loss) << "step " << i;
  }
  o.model.temporal_fusion = true;
  const std::vector<StepReport> fused = Reports(*Make(o), 3);
  ASSERT_EQ(fused.size(), 3u);
  EXPECT_GT(fused[0].history_frames + fused[1].history_frames + fused[2].history_frames, 0);
}

TEST_F(TrainerTest, CommandLineRefusesAnUnknownQueueChoice) {
  ExpectUsageError("--queue_frames=newest",
                   "--queue_frames must be drop_one or latest; was \"newest\"");
}

TEST_F(TrainerTest, HeldOutEvaluationIsRepeatableAndChangesNoTrainingStep) {
  const TrainerOptions o = Options("four");
  const std::vector<double> whole = Losses(*Make(o), 4);
  ASSERT_EQ(whole.size(), 4u);

  absl::StatusOr<std::unique_ptr<HeldOutEvaluator>> evaluator =
      HeldOutEvaluator::Open({(root_ / "one").string(), (root_ / "four").string()}, o.model);
  ASSERT_TRUE(evaluator.ok()) << evaluator.status();
  std::unique_ptr<Trainer> trainer = Make(o);
  std::vector<double> losses = Losses(*trainer, 2);
  absl::StatusOr<HeldOutResult> a = (*evaluator)->Evaluate(trainer->model(), trainer->iteration());
  absl::StatusOr<HeldOutResult> b = (*evaluator)->Evaluate(trainer->model(), trainer->iteration());
  ASSERT_TRUE(a.ok()) << a.status();
  ASSERT_TRUE(b.ok()) << b.status();
  EXPECT_EQ(a->step, 2);
  EXPECT_EQ(a->score.frames, 5);
  EXPECT_GT(a->score.gt_boxes, 0);
  EXPECT_EQ(a->score.nd_score, b->score.nd_score);
  EXPECT_EQ(a->score.tp_errors, b->score.tp_errors);
  for (double loss : Losses(*trainer, 2)) losses.push_back(loss);
  EXPECT_EQ(losses, whole);  // bitwise: no weight, BatchNorm statistic or random draw changed
}

TEST_F(TrainerTest, CommandLineEvaluatesEveryNStepsAndAtTheEnd) {
  const fs::path out = root_ / "cli_run";
  std::ostringstream stdout_text, stderr_text;
  const int code = RunTrainCli({"--scenes=" + (root_ / "one").string(), "--out=" + out.string(),
                                "--steps=3", "--warmup_iters=0", "--queue_length=1",
                                "--eval_scenes=" + (root_ / "four").string(), "--eval_every=2",
                                "--backbone_lr_mult=1"},
                               stdout_text, stderr_text, /*terminal=*/false);
  ASSERT_EQ(code, kTrainExitOk) << stderr_text.str();
  std::ifstream csv(out / "eval.csv");
  std::vector<std::string> steps;
  for (std::string line; std::getline(csv, line);) steps.push_back(line.substr(0, line.find(',')));
  EXPECT_EQ(steps, (std::vector<std::string>{"step", "0", "2", "3"}));
  EXPECT_TRUE(std::regex_search(stdout_text.str(),
                                std::regex("eval step 3: mAP [0-9.]+ NDS [0-9.]+ \\(mATE [0-9.]+ "
                                           "mASE [0-9.]+ mAOE [0-9.]+ mAVE [0-9.]+ mAAE [0-9.]+\\), "
                                           "4 frames")))
      << stdout_text.str();

  std::ostringstream ignored, usage;
  EXPECT_EQ(RunTrainCli({"--scenes=" + (root_ / "one").string(), "--out=" + out.string(),
                         "--eval_every=2"},
                        ignored, usage, false),
            kTrainExitBadInput);
  EXPECT_NE(usage.str().find("--eval_every needs --eval_scenes"), std::string::npos) << usage.str();
}

TEST_F(TrainerTest, InterruptCheckpointsTheStepTakenAndResumeFinishesTheRun) {
  const fs::path out = root_ / "interrupted_run";
  const std::vector<std::string> flags = {"--scenes=" + (root_ / "one").string(),
                                          "--out=" + out.string(), "--steps=3",
                                          "--warmup_iters=0", "--queue_length=1",
                                          "--checkpoint_every=0"};
  const std::atomic<bool> stop{true};  // as if SIGINT arrived during the first step
  std::ostringstream first_out, first_err;
  ASSERT_EQ(RunTrainCli(flags, first_out, first_err, /*terminal=*/false, &stop),
            kTrainExitInterrupted)
      << first_err.str();
  const fs::path checkpoint = out / "checkpoints/step-00000001";
  EXPECT_TRUE(fs::exists(checkpoint));
  EXPECT_FALSE(fs::exists(out / "checkpoints/step-00000003"));
  EXPECT_TRUE(fs::exists(out / "loss_curve.png"));
  EXPECT_NE(first_err.str().find("interrupted after step 1 of 3; checkpoint " + checkpoint.string() +
                                 "; continue with the same flags and --resume=" +
                                 checkpoint.string()),
            std::string::npos)
      << first_err.str();

  std::vector<std::string> resume = flags;
  resume.push_back("--resume=" + checkpoint.string());
  std::ostringstream second_out, second_err;
  ASSERT_EQ(RunTrainCli(resume, second_out, second_err, false), kTrainExitOk) << second_err.str();
  EXPECT_TRUE(fs::exists(out / "checkpoints/step-00000003"));
  std::ifstream csv(out / "losses.csv");
  int rows = 0;
  for (std::string line; std::getline(csv, line);) ++rows;
  EXPECT_EQ(rows, 1 + 3);  // the header, step 1 from the first run, steps 2 and 3 resumed
}

TEST_F(TrainerTest, MissingImageStopsWithTheFileName) {
  const std::string dir = EditedCopy("four", "missing_image");
  const fs::path image = fs::path(dir) / "images/000002/CAM_BACK.jpg";
  ASSERT_TRUE(fs::remove(image));
  TrainerOptions o = Options("four");
  o.scene_paths = {dir};
  const auto t = Trainer::Create(o);
  ASSERT_EQ(t.status().code(), absl::StatusCode::kNotFound);
  EXPECT_NE(t.status().message().find("000002/CAM_BACK.jpg"), std::string::npos) << t.status();
}

TEST_F(TrainerTest, UndecodableImageStopsNamingTheFrame) {
  const std::string dir = EditedCopy("one", "bad_image");
  std::ofstream(fs::path(dir) / "images/000000/CAM_FRONT.jpg", std::ios::trunc) << "\xFF\xD8\xFFnot a jpeg";
  TrainerOptions o = Options("one");
  o.scene_paths = {dir};
  std::unique_ptr<Trainer> trainer = Make(o);
  ASSERT_NE(trainer, nullptr);
  const absl::StatusOr<StepReport> r = trainer->Step();
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("bad_image frame 0"), std::string::npos) << r.status();
  EXPECT_NE(r.status().message().find("cameras[0]"), std::string::npos) << r.status();
}

TEST_F(TrainerTest, FramesWithoutUsableBoxesAreCountedAndNoSamplesStops) {
  const std::string dir = EditedCopy("one", "no_points");
  // Every box without lidar and radar points: the frame has no box left to train on.
  const fs::path manifest = fs::path(dir) / "scene.json";
  std::ifstream in(manifest);
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  in.close();
  text = std::regex_replace(text, std::regex("\"num_(lidar|radar)_pts\": *[0-9]+"),
                            "\"num_$1_pts\": 0");
  std::ofstream(manifest, std::ios::trunc) << text;
  TrainerOptions o = Options("one");
  o.scene_paths = {dir};
  const auto t = Trainer::Create(o);
  ASSERT_EQ(t.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(t.status().message().find("no training samples"), std::string::npos) << t.status();
  EXPECT_NE(t.status().message().find("1 frames without boxes in range"), std::string::npos)
      << t.status();
}

TEST_F(TrainerTest, NonFiniteLossSkipsTheUpdateThenStops) {
  TrainerOptions o = Options("one");
  o.queue_length = 1;
  o.max_skipped_steps = 1;
  std::unique_ptr<Trainer> trainer = Make(o);
  ASSERT_NE(trainer, nullptr);
  {
    torch::NoGradGuard no_grad;
    trainer->model()->named_parameters()["pts_bbox_head.cls_branches.1.6.bias"].fill_(
        std::numeric_limits<float>::quiet_NaN());
  }
  const absl::StatusOr<StepReport> first = trainer->Step();
  ASSERT_TRUE(first.ok()) << first.status();
  EXPECT_TRUE(first->skipped);
  EXPECT_FALSE(std::isfinite(first->loss));
  EXPECT_EQ(trainer->skipped_steps(), 1);
  const absl::StatusOr<StepReport> second = trainer->Step();
  ASSERT_EQ(second.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(second.status().message().find("non-finite"), std::string::npos) << second.status();
  EXPECT_NE(second.status().message().find("one frame 0"), std::string::npos) << second.status();
}

}  // namespace
}  // namespace mambabev
