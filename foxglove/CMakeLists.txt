# foxglove/: a served scene as Foxglove's JSON messages (SceneUpdate, FrameTransform,
# CompressedImage, CameraCalibration) and their JSON Schemas, over the wire API only. The MCAP
# recorder (client/mcap) and the server's live viewer (server/viewer) both build on it.
find_package(absl REQUIRED)

add_library(mambabev_foxglove STATIC scene_messages.cpp)
target_include_directories(mambabev_foxglove PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mambabev_foxglove PUBLIC mambabev_proto PRIVATE absl::strings)
target_compile_options(mambabev_foxglove PRIVATE ${MAMBABEV_WARNINGS})
