# mambabev-bench-preprocess: JSON lines: full, reduced (ours and OpenCV's) and entropy-only
# decodes of 1600x900 JPEGs, per image, and the preprocessing of a six-camera frame (needs the
# server core, so it is built only without MAMBABEV_MODEL_ONLY).
find_package(absl REQUIRED)
find_package(JPEG REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
add_executable(mambabev-bench-preprocess preprocess_bench.cpp)
target_link_libraries(mambabev-bench-preprocess PRIVATE mambabev_server_core JPEG::JPEG opencv_core
                      opencv_imgproc opencv_imgcodecs mambabev_command_line absl::flags
                      absl::strings)
target_include_directories(mambabev-bench-preprocess PRIVATE ${OpenCV_INCLUDE_DIRS})
target_compile_options(mambabev-bench-preprocess PRIVATE ${MAMBABEV_WARNINGS})
