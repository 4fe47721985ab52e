# scene/: the scene directory format (manifest types, validating reader, writer), its geometry and
# the nuScenes converter (nuscenes_tables.h, nuscenes_convert.h): the library the client, the
# trainer, the evaluator, the renderer and the scene CLI read scenes with. Depends on base/, the
# model's plain-C++ rig target (poses), nlohmann-json and Abseil (no LibTorch, no OpenCV); the
# server does not depend on it.
find_package(nlohmann_json 3.9 REQUIRED)
find_package(absl REQUIRED)

add_library(mambabev_scene STATIC
  box_util.cpp
  geometry.cpp
  json_cursor.cpp
  nuscenes_convert.cpp
  nuscenes_tables.cpp
  scene_io.cpp
)
target_include_directories(mambabev_scene PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mambabev_scene PUBLIC mambabev_base mambabev_rig nlohmann_json::nlohmann_json absl::status absl::statusor
                      absl::str_format absl::strings)
target_compile_options(mambabev_scene PRIVATE ${MAMBABEV_WARNINGS})

mambabev_add_unit_tests(mambabev_scene ${CMAKE_CURRENT_SOURCE_DIR})
if(TARGET mambabev_scene_scene_io_test)
  # The test reads the example manifest from docs/scene_format.md.
  target_compile_definitions(mambabev_scene_scene_io_test PRIVATE
                             MAMBABEV_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()

# A small nuScenes release written by tests (nuscenes_fixture.h); OpenCV writes its JPEGs.
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs)
add_library(mambabev_nuscenes_fixture STATIC nuscenes_fixture.cpp)
target_link_libraries(mambabev_nuscenes_fixture PUBLIC mambabev_scene
                      PRIVATE opencv_core opencv_imgcodecs)
target_include_directories(mambabev_nuscenes_fixture PRIVATE ${OpenCV_INCLUDE_DIRS})
target_compile_options(mambabev_nuscenes_fixture PRIVATE ${MAMBABEV_WARNINGS})
foreach(t nuscenes_tables_test nuscenes_convert_test)
  if(TARGET mambabev_scene_${t})
    target_link_libraries(mambabev_scene_${t} PRIVATE mambabev_nuscenes_fixture)
  endif()
endforeach()
