# client/scene: scene directories (scene) as wire frames and results as nuScenes submission
# files, for mambabev-client stream and mambabev-loadgen. Adds the scene library and
# nlohmann-json to the client library; no OpenCV (pictures are client/render).
find_package(nlohmann_json 3.9 REQUIRED)

add_library(mambabev_client_scene STATIC
  e2e_predictions_writer.cpp
  scene_frames.cpp
  submission.cpp
)
target_link_libraries(mambabev_client_scene PUBLIC mambabev_client mambabev_scene
                      nlohmann_json::nlohmann_json absl::status absl::statusor absl::strings)
target_compile_options(mambabev_client_scene PRIVATE ${MAMBABEV_WARNINGS})

mambabev_add_unit_tests(mambabev_client_scene ${CMAKE_CURRENT_SOURCE_DIR})
# The tests read their own files back through the evaluator's readers.
foreach(t submission_test e2e_predictions_writer_test)
  if(TARGET mambabev_client_scene_${t})
    target_link_libraries(mambabev_client_scene_${t} PRIVATE mambabev_eval)
  endif()
endforeach()
