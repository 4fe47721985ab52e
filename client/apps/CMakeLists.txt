# client/apps: the scene-streaming command of mambabev-client and mambabev-loadgen, as a library
# (the tests drive both through it) over client/scene and client/render.
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs videoio)

add_library(mambabev_client_apps STATIC
  connection_flags.cpp
  loadgen.cpp
  stream_command.cpp
)
target_link_libraries(mambabev_client_apps PUBLIC mambabev_client_scene mambabev_client_render
                      absl::flags PRIVATE mambabev_mcap opencv_videoio absl::str_format)
target_compile_options(mambabev_client_apps PRIVATE ${MAMBABEV_WARNINGS})

add_executable(mambabev-loadgen loadgen_main.cpp)
target_link_libraries(mambabev-loadgen PRIVATE mambabev_client_apps mambabev_command_line)
target_compile_options(mambabev-loadgen PRIVATE ${MAMBABEV_WARNINGS})

mambabev_add_unit_tests(mambabev_client_apps ${CMAKE_CURRENT_SOURCE_DIR})
