// mambabev-scene: scene directories from nuScenes releases and synthetic worlds (scene_cli.cpp).
#include <iostream>
#include <string>
#include <vector>

#include "tools/scene_cli/scene_cli.h"

int main(int argc, char** argv) {
  const std::vector<std::string> args(argv + 1, argv + argc);
  return mambabev::RunSceneCli(args, std::cout, std::cerr);
}
