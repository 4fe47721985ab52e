# model/: the MambaBEV network. Depends on LibTorch and base/ only (no gRPC, no OpenCV, no JSON library), so it
# builds alone on a GPU machine. Each sub-folder is one component; sources are collected by glob and
# every *_test.cpp beside them is a unit test.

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
target_link_libraries(mambabev_model PUBLIC mambabev_rig ${TORCH_LIBRARIES})
if(OpenMP_CXX_FOUND)
  target_link_libraries(mambabev_model PUBLIC OpenMP::OpenMP_CXX)
endif()
target_compile_options(mambabev_model PRIVATE ${MAMBABEV_WARNINGS})
target_precompile_headers(mambabev_model PRIVATE <torch/torch.h>)

foreach(dir core mamba2 backbone attention encoder head .)
  mambabev_add_unit_tests(mambabev_model ${CMAKE_CURRENT_SOURCE_DIR}/${dir})
endforeach()
