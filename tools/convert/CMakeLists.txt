# tools/convert: BEVFormer checkpoint -> MambaBEV safetensors (Python; Debian's python3-torch).
# MAMBABEV_TORCH_PYTHON is the interpreter that has torch and numpy.
set(MAMBABEV_TORCH_PYTHON /usr/bin/python3 CACHE FILEPATH "Python interpreter with torch and numpy")

add_test(NAME convert_bevformer_test
         COMMAND ${MAMBABEV_TORCH_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/convert_bevformer_test.py)
set_tests_properties(convert_bevformer_test PROPERTIES TIMEOUT 300 ENVIRONMENT "OMP_NUM_THREADS=1")

# The converter end to end into the C++ model (a fixture script writes a BEVFormer-style
# checkpoint from a model's shared parts).
add_executable(convert_into_model_test convert_into_model_test.cpp)
target_link_libraries(convert_into_model_test PRIVATE mambabev_model GTest::gtest GTest::gtest_main)
target_compile_options(convert_into_model_test PRIVATE ${MAMBABEV_WARNINGS})
target_compile_definitions(convert_into_model_test PRIVATE
  MAMBABEV_TORCH_PYTHON="${MAMBABEV_TORCH_PYTHON}"
  MAMBABEV_CONVERT_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
target_precompile_headers(convert_into_model_test REUSE_FROM mambabev_model)
set_target_properties(convert_into_model_test PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
add_test(NAME convert_into_model_test COMMAND convert_into_model_test)
set_tests_properties(convert_into_model_test PROPERTIES TIMEOUT 600 ENVIRONMENT "OMP_NUM_THREADS=1")
