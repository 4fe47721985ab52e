# tools/synth: deterministic synthetic multi-camera driving scenes (docs/synthetic_scenes.md),
# the `synth` subcommand of mambabev-scene. Depends on the scene library, Abseil and OpenCV
# (JPEG writing) and the model's plain-C++ rig target (mambabev_rig); not on LibTorch.
find_package(absl REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs)

add_library(mambabev_synth STATIC
  lidar_counts.cpp
  object_catalog.cpp
  rasterizer.cpp
  renderer.cpp
  rig.cpp
  road_path.cpp
  synth_cli.cpp
  synth_scene.cpp
  synth_world.cpp
)
target_link_libraries(mambabev_synth PUBLIC mambabev_scene absl::status absl::statusor
                      absl::strings PRIVATE mambabev_command_line mambabev_tool_flags mambabev_rig
                      opencv_core opencv_imgcodecs)
target_include_directories(mambabev_synth PRIVATE ${OpenCV_INCLUDE_DIRS})
target_compile_options(mambabev_synth PRIVATE ${MAMBABEV_WARNINGS})

mambabev_add_unit_tests(mambabev_synth ${CMAKE_CURRENT_SOURCE_DIR})
foreach(t synth_scene_test renderer_test)
  if(TARGET mambabev_synth_${t})
    target_link_libraries(mambabev_synth_${t} PRIVATE opencv_core opencv_imgcodecs)
    target_include_directories(mambabev_synth_${t} PRIVATE ${OpenCV_INCLUDE_DIRS})
  endif()
endforeach()

# Per-frame timing of generation, rendering and JPEG encoding (docs/synthetic_scenes.md).
add_executable(mambabev-synth-bench synth_bench.cpp)
target_link_libraries(mambabev-synth-bench PRIVATE mambabev_synth mambabev_command_line absl::flags)
target_compile_options(mambabev-synth-bench PRIVATE ${MAMBABEV_WARNINGS})
