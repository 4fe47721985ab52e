// mambabev-train: trains MambaBEV on scene directories (docs/training.md).
#include <unistd.h>

#include <iostream>
#include <string>
#include <vector>

#include "model/core/allocator.h"
#include "train/train_cli.h"

int main(int argc, char** argv) {
  mambabev::KeepLargeAllocationsInHeap();  // before any thread starts
  const std::vector<std::string> args(argv + 1, argv + argc);
  return mambabev::RunTrainCli(args, std::cout, std::cerr, isatty(STDOUT_FILENO) != 0);
}
