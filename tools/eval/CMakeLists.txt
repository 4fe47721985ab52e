# tools/eval: mambabev-eval (nuScenes detection metrics, VAD motion and planning metrics).
# Depends on the scene library, Abseil and OpenCV (PR plots); not on LibTorch.
find_package(absl REQUIRED)
find_package(nlohmann_json 3.9 REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)

add_library(mambabev_eval STATIC
  detection_eval.cpp
  detection_input.cpp
  detection_report.cpp
  e2e_predictions.cpp
  eval_cli.cpp
  hungarian.cpp
  motion_eval.cpp
  planning_eval.cpp
  pr_plot.cpp
  velocity_floor.cpp
)
target_link_libraries(mambabev_eval PUBLIC mambabev_scene absl::str_format absl::strings
                      PRIVATE mambabev_command_line mambabev_tool_flags opencv_core opencv_imgproc opencv_imgcodecs)
target_include_directories(mambabev_eval PRIVATE ${OpenCV_INCLUDE_DIRS})
target_compile_options(mambabev_eval PRIVATE ${MAMBABEV_WARNINGS})

add_executable(mambabev-eval eval_main.cpp)
target_link_libraries(mambabev-eval PRIVATE mambabev_eval)
target_compile_options(mambabev-eval PRIVATE ${MAMBABEV_WARNINGS})

mambabev_add_unit_tests(mambabev_eval ${CMAKE_CURRENT_SOURCE_DIR})
if(TARGET mambabev_eval_eval_cli_test)
  add_dependencies(mambabev_eval_eval_cli_test mambabev-eval)
  target_compile_definitions(mambabev_eval_eval_cli_test PRIVATE
                             MAMBABEV_EVAL_BINARY="$<TARGET_FILE:mambabev-eval>")
endif()

# Cross-check against an independent NumPy implementation of the devkit's algorithm (numpy.interp
# semantics, ties, filters). Debian's python3 with NumPy is a requirement of the full build
# (tools/setup.sh installs it): without it the configure fails instead of leaving the check out.
find_program(MAMBABEV_EVAL_PYTHON3 NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT MAMBABEV_EVAL_PYTHON3)
  find_program(MAMBABEV_EVAL_PYTHON3 NAMES python3)
endif()
if(MAMBABEV_EVAL_PYTHON3)
  execute_process(COMMAND ${MAMBABEV_EVAL_PYTHON3} -c "import numpy" RESULT_VARIABLE numpy_rc
                  OUTPUT_QUIET ERROR_QUIET)
endif()
if(NOT MAMBABEV_EVAL_PYTHON3 OR NOT numpy_rc EQUAL 0)
  message(FATAL_ERROR "the NumPy cross-check of mambabev-eval needs python3 with NumPy "
                      "(Debian: python3-numpy; tools/setup.sh installs it)")
endif()
add_test(NAME mambabev_eval_numpy_crosscheck
         COMMAND ${MAMBABEV_EVAL_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/crosscheck/numpy_crosscheck.py
                 $<TARGET_FILE:mambabev-eval> --samples=40 --seed=1)
