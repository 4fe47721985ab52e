cmake_minimum_required(VERSION 3.18)
project(mambabev LANGUAGES CXX)

# The model library and its benchmark need LibTorch, the nlohmann-json header and OpenSSL's
# libcrypto (base/ is in the tree); everything else (gRPC, OpenCV, prometheus-cpp, Abseil,
# tools) is built when MAMBABEV_MODEL_ONLY is OFF. A GPU box with PyTorch's LibTorch configures
# with -DMAMBABEV_MODEL_ONLY=ON -DCMAKE_PREFIX_PATH=<torch cmake dir> (bench/gpu_run.sh finds
# the other two).
option(MAMBABEV_MODEL_ONLY "Build only base/, model/ and bench/ (LibTorch, nlohmann-json, OpenSSL)" OFF)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
# C++17; a newer LibTorch whose headers need more takes -DCMAKE_CXX_STANDARD=20.
if(NOT CMAKE_CXX_STANDARD)
  set(CMAKE_CXX_STANDARD 17)
endif()
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

set(MAMBABEV_WARNINGS -Wall -Wextra -Wno-unused-parameter)

find_package(Torch REQUIRED)
find_package(OpenMP)

enable_testing()
# Tests are part of every full build: a missing GoogleTest fails the configure. The LibTorch-only
# build of a GPU box (bench/gpu_run.sh) builds the model's tests only where GoogleTest exists.
if(MAMBABEV_MODEL_ONLY)
  find_package(GTest QUIET)
else()
  find_package(GTest REQUIRED)
endif()

# mambabev_add_unit_tests(<library> <dir>): every <dir>/*_test.cpp becomes one CTest executable
# named <library>_<file stem>, linked against <library> and GoogleTest.
function(mambabev_add_unit_tests lib dir)
  if(NOT GTest_FOUND)
    return()
  endif()
  file(GLOB test_sources CONFIGURE_DEPENDS ${dir}/*_test.cpp)
  foreach(src ${test_sources})
    get_filename_component(stem ${src} NAME_WE)
    set(exe ${lib}_${stem})
    add_executable(${exe} ${src})
    target_link_libraries(${exe} PRIVATE ${lib} GTest::gtest GTest::gtest_main)
    target_compile_options(${exe} PRIVATE ${MAMBABEV_WARNINGS})
    set_target_properties(${exe} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
    get_target_property(lib_pch ${lib} PRECOMPILE_HEADERS)
    if(lib_pch)
      target_precompile_headers(${exe} REUSE_FROM ${lib})
    endif()
    add_test(NAME ${exe} COMMAND ${exe})
    set_tests_properties(${exe} PROPERTIES ENVIRONMENT "OMP_NUM_THREADS=2")
  endforeach()
endfunction()

add_subdirectory(base)
add_subdirectory(model)
add_subdirectory(bench)

if(NOT MAMBABEV_MODEL_ONLY)
  foreach(dir scene proto foxglove server client tools tests deploy)
    if(EXISTS ${PROJECT_SOURCE_DIR}/${dir}/CMakeLists.txt)
      add_subdirectory(${dir})
    endif()
  endforeach()
  add_subdirectory(train)
endif()
