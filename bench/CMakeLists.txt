# mambabev-bench: needs the model library only (LibTorch), so it builds on a bare GPU box.
file(GLOB bench_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(mambabev-bench ${bench_sources})
target_link_libraries(mambabev-bench PRIVATE mambabev_model)
target_compile_options(mambabev-bench PRIVATE ${MAMBABEV_WARNINGS})
target_precompile_headers(mambabev-bench REUSE_FROM mambabev_model)

if(NOT MAMBABEV_MODEL_ONLY)
  add_subdirectory(preprocess)
  add_subdirectory(serving)
  add_subdirectory(state)
  # The device and dtype flags, as a CPU-only machine answers them (not on a GPU box).
  add_test(NAME mambabev_bench_cli
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/bench_cli_test.sh $<TARGET_FILE:mambabev-bench>)
  set_tests_properties(mambabev_bench_cli PROPERTIES ENVIRONMENT "OMP_NUM_THREADS=2")
endif()
