# mambabev-bench-serving: the gRPC server over the network against the bare network loop, side
# by side (needs the whole stack, so it is built only without MAMBABEV_MODEL_ONLY).
# OpenCV encodes the JPEG cameras of --camera_size.
find_package(absl REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs)
add_executable(mambabev-bench-serving serving_bench.cpp)
target_link_libraries(mambabev-bench-serving PRIVATE mambabev_grpc mambabev_client
                      mambabev_command_line absl::flags absl::synchronization absl::str_format
                      opencv_core opencv_imgcodecs)
target_include_directories(mambabev-bench-serving PRIVATE ${OpenCV_INCLUDE_DIRS})
target_compile_options(mambabev-bench-serving PRIVATE ${MAMBABEV_WARNINGS})
