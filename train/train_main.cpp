// mambabev-train: trains MambaBEV on scene directories (docs/training.md).
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <iostream>
#include <string>
#include <vector>

#include "model/core/allocator.h"
#include "train/train_cli.h"

namespace {

std::atomic<bool> stop_requested{false};
static_assert(std::atomic<bool>::is_always_lock_free, "set from a signal handler");

// The first SIGINT or SIGTERM asks the run to checkpoint and stop (SA_RESETHAND: the next one
// kills the process at once).
void RequestStop(int) { stop_requested.store(true); }

void InstallStopHandlers() {
  struct sigaction action = {};
  action.sa_handler = RequestStop;
  action.sa_flags = SA_RESETHAND;
  sigemptyset(&action.sa_mask);
  sigaction(SIGINT, &action, nullptr);
  sigaction(SIGTERM, &action, nullptr);
}

}  // namespace

int main(int argc, char** argv) {
  mambabev::KeepLargeAllocationsInHeap();  // before any thread starts
  InstallStopHandlers();
  const std::vector<std::string> args(argv + 1, argv + argc);
  return mambabev::RunTrainCli(args, std::cout, std::cerr, isatty(STDOUT_FILENO) != 0,
                               &stop_requested);
}
