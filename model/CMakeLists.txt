# model/: the MambaBEV network. Depends on LibTorch, base/, the header-only nlohmann-json (config
# files and safetensors headers, model/core/strict_json.h) and OpenSSL's libcrypto (SHA-256 of
# weights files, base/sha256.h); no gRPC, no OpenCV, so it builds alone on a GPU machine that has
# PyTorch's LibTorch (bench/gpu_run.sh finds the other two there). Each sub-folder is one
# component; sources are collected by glob and every *_test.cpp beside them is a unit test.

# nlohmann-json: its CMake package (Debian's nlohmann-json3-dev, conda's), or, where only the
# headers are there, -DMAMBABEV_NLOHMANN_INCLUDE_DIR=<dir holding nlohmann/json.hpp>.
set(MAMBABEV_NLOHMANN_INCLUDE_DIR "" CACHE PATH
    "Directory holding nlohmann/json.hpp, for a machine without nlohmann-json's CMake package")
if(MAMBABEV_NLOHMANN_INCLUDE_DIR)
  set(nlohmann_header ${MAMBABEV_NLOHMANN_INCLUDE_DIR}/nlohmann/json.hpp)
  if(NOT EXISTS ${nlohmann_header})
    message(FATAL_ERROR "MAMBABEV_NLOHMANN_INCLUDE_DIR: no ${nlohmann_header}")
  endif()
  # The version macros: in json.hpp (single header) or detail/abi_macros.hpp (3.11+, split).
  set(nlohmann_version_lines "")
  foreach(f ${nlohmann_header} ${MAMBABEV_NLOHMANN_INCLUDE_DIR}/nlohmann/detail/abi_macros.hpp)
    if(EXISTS ${f})
      file(STRINGS ${f} lines REGEX "#define NLOHMANN_JSON_VERSION_(MAJOR|MINOR) +[0-9]+")
      list(APPEND nlohmann_version_lines ${lines})
    endif()
  endforeach()
  string(REGEX REPLACE ".*MAJOR +([0-9]+).*" "\\1" nlohmann_major "${nlohmann_version_lines}")
  string(REGEX REPLACE ".*MINOR +([0-9]+).*" "\\1" nlohmann_minor "${nlohmann_version_lines}")
  if("${nlohmann_major}.${nlohmann_minor}" VERSION_LESS 3.9)
    message(FATAL_ERROR "${nlohmann_header} is nlohmann-json ${nlohmann_major}.${nlohmann_minor}; "
                        "model/ needs 3.9 or newer")
  endif()
  add_library(nlohmann_json::nlohmann_json INTERFACE IMPORTED)
  set_target_properties(nlohmann_json::nlohmann_json PROPERTIES
                        INTERFACE_INCLUDE_DIRECTORIES ${MAMBABEV_NLOHMANN_INCLUDE_DIR})
else()
  find_package(nlohmann_json 3.9 REQUIRED)
endif()
find_package(OpenSSL REQUIRED)

# The camera rig and ego poses (model/core/camera_rig.h, ego_motion.h) are plain C++: their own
# target, so the scene library and the synthetic renderer link them without LibTorch.
set(rig_sources ${CMAKE_CURRENT_SOURCE_DIR}/core/camera_rig.cpp
                ${CMAKE_CURRENT_SOURCE_DIR}/core/ego_motion.cpp)
add_library(mambabev_rig STATIC ${rig_sources})
target_include_directories(mambabev_rig PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mambabev_rig PUBLIC mambabev_base)
target_compile_options(mambabev_rig PRIVATE ${MAMBABEV_WARNINGS})

file(GLOB_RECURSE model_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER model_sources EXCLUDE REGEX "_test\\.cpp$")
list(REMOVE_ITEM model_sources ${rig_sources})

add_library(mambabev_model STATIC ${model_sources})
target_include_directories(mambabev_model PUBLIC ${PROJECT_SOURCE_DIR})
# nlohmann is in config_json.h's interface; OpenSSL only in weights.cpp, PUBLIC for the tests
# that include base/sha256.h themselves.
target_link_libraries(mambabev_model PUBLIC mambabev_rig ${TORCH_LIBRARIES}
                                            nlohmann_json::nlohmann_json OpenSSL::Crypto)
if(OpenMP_CXX_FOUND)
  target_link_libraries(mambabev_model PUBLIC OpenMP::OpenMP_CXX)
endif()
target_compile_options(mambabev_model PRIVATE ${MAMBABEV_WARNINGS})
target_precompile_headers(mambabev_model PRIVATE <torch/torch.h>)

foreach(dir core mamba2 backbone attention encoder head .)
  mambabev_add_unit_tests(mambabev_model ${CMAKE_CURRENT_SOURCE_DIR}/${dir})
endforeach()
