# tools/scene_cli: the mambabev-scene executable, a dispatcher over subcommands (nuscenes, synth).
find_package(absl REQUIRED)

add_library(mambabev_scene_cli STATIC nuscenes_cli.cpp scene_cli.cpp)
target_link_libraries(mambabev_scene_cli PUBLIC mambabev_scene mambabev_synth mambabev_tool_flags
                      mambabev_command_line)
target_include_directories(mambabev_scene_cli PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_options(mambabev_scene_cli PRIVATE ${MAMBABEV_WARNINGS})

add_executable(mambabev-scene scene_main.cpp)
target_link_libraries(mambabev-scene PRIVATE mambabev_scene_cli)
target_compile_options(mambabev-scene PRIVATE ${MAMBABEV_WARNINGS})

mambabev_add_unit_tests(mambabev_scene_cli ${CMAKE_CURRENT_SOURCE_DIR})
if(TARGET mambabev_scene_cli_scene_cli_test)
  add_dependencies(mambabev_scene_cli_scene_cli_test mambabev-scene)
  target_compile_definitions(mambabev_scene_cli_scene_cli_test PRIVATE
                             MAMBABEV_SCENE_BINARY="$<TARGET_FILE:mambabev-scene>")
endif()
if(TARGET mambabev_scene_cli_nuscenes_cli_test)
  # Converts the test release with the binary and evaluates the result with mambabev-eval.
  add_dependencies(mambabev_scene_cli_nuscenes_cli_test mambabev-scene mambabev-eval)
  target_link_libraries(mambabev_scene_cli_nuscenes_cli_test PRIVATE mambabev_nuscenes_fixture)
  target_compile_definitions(mambabev_scene_cli_nuscenes_cli_test PRIVATE
                             MAMBABEV_SCENE_BINARY="$<TARGET_FILE:mambabev-scene>"
                             MAMBABEV_EVAL_BINARY="$<TARGET_FILE:mambabev-eval>")
endif()
