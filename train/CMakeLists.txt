# train/: mambabev-train, the MambaBEV trainer (docs/training.md). Reuses the server's frame
# validation and preprocessing (mambabev_server_core), the scene reader (mambabev_scene), the
# exact assignment solver and the detection metrics (mambabev_eval) and the portable Rng
# (mambabev_base).
find_package(absl REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)

add_library(mambabev_train STATIC
  checkpoint.cpp
  cpu_autocast.cpp
  detection_loss.cpp
  detection_scoring.cpp
  detection_targets.cpp
  end_to_end_loss.cpp
  heldout_evaluation.cpp
  hungarian_matcher.cpp
  lr_schedule.cpp
  scene_dataset.cpp
  train_cli.cpp
  trainer.cpp
  training_log.cpp
  training_optimizer.cpp
)
target_include_directories(mambabev_train PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mambabev_train
  PUBLIC mambabev_model mambabev_server_core mambabev_scene mambabev_eval mambabev_base
         absl::status absl::statusor absl::strings absl::str_format
  PRIVATE mambabev_command_line mambabev_tool_flags opencv_core opencv_imgproc opencv_imgcodecs)
target_include_directories(mambabev_train PRIVATE ${OpenCV_INCLUDE_DIRS})
target_compile_options(mambabev_train PRIVATE ${MAMBABEV_WARNINGS})
target_precompile_headers(mambabev_train PRIVATE <torch/torch.h>)

add_executable(mambabev-train train_main.cpp)
target_link_libraries(mambabev-train PRIVATE mambabev_train)
target_compile_options(mambabev-train PRIVATE ${MAMBABEV_WARNINGS})

mambabev_add_unit_tests(mambabev_train ${CMAKE_CURRENT_SOURCE_DIR})
# Tests that generate synthetic scenes with the mambabev-scene binary.
foreach(test mambabev_train_trainer_test mambabev_train_detection_scoring_test)
  if(TARGET ${test})
    add_dependencies(${test} mambabev-scene)
    target_compile_definitions(${test} PRIVATE MAMBABEV_SCENE_BINARY="$<TARGET_FILE:mambabev-scene>")
  endif()
endforeach()
# The trainer test in two CTest entries of one binary (gtest filters): the three cases that train
# for 20 or 40 steps, and the rest. OMP_WAIT_POLICY=PASSIVE: these tensors are small, so a step is
# thousands of short OpenMP regions; with libgomp's default spin-waiting, on a loaded machine a
# thread spins at every barrier for a partner that is not scheduled, which made the whole binary
# 4-12x slower (213 s instead of 47 s at load 4-5 on 2 cores; OverfitsOneFrame 25-57 s instead of
# 5 s). Passive threads sleep instead; the two threads, and the parallel code paths, stay.
if(TARGET mambabev_train_trainer_test)
  set(learning_cases "TrainerTest.OverfitsOneFrame:TrainerTest.EndToEndHeadsLowerTheirLossesOnOneFrame:TrainerTest.BFloat16AutocastTracksFloat32AndStillLearns")
  set_tests_properties(mambabev_train_trainer_test PROPERTIES TIMEOUT 600 ENVIRONMENT
                       "OMP_NUM_THREADS=2;OMP_WAIT_POLICY=PASSIVE;GTEST_FILTER=-${learning_cases}")
  add_test(NAME mambabev_train_trainer_learning_test
           COMMAND mambabev_train_trainer_test --gtest_filter=${learning_cases})
  set_tests_properties(mambabev_train_trainer_learning_test PROPERTIES TIMEOUT 600 ENVIRONMENT
                       "OMP_NUM_THREADS=2;OMP_WAIT_POLICY=PASSIVE")
endif()
