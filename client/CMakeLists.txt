# client/: the C++ client library (channel, retries, scene streams, synthetic frames), which
# depends on the generated API (mambabev_proto) and Abseil only, and the mambabev-client command
# line. Sub-folders add the scene format (scene/), OpenCV pictures (render/) and the stream and
# load-generation commands (apps/) in libraries of their own.
find_package(absl REQUIRED)
find_package(gRPC CONFIG REQUIRED)

add_library(mambabev_client STATIC
  mambabev_client.cpp
  scene_sender.cpp
  scene_stream.cpp
  synthetic_frame.cpp
)
target_include_directories(mambabev_client PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mambabev_client PUBLIC mambabev_proto gRPC::grpc++ absl::status
                      absl::statusor absl::strings absl::synchronization)
target_compile_options(mambabev_client PRIVATE ${MAMBABEV_WARNINGS})

add_executable(mambabev-client client_main.cpp)
target_link_libraries(mambabev-client PRIVATE mambabev_client mambabev_client_apps
                      mambabev_command_line)
target_compile_options(mambabev-client PRIVATE ${MAMBABEV_WARNINGS})

mambabev_add_unit_tests(mambabev_client ${CMAKE_CURRENT_SOURCE_DIR})

add_subdirectory(scene)
add_subdirectory(render)
add_subdirectory(apps)
add_subdirectory(mcap)
