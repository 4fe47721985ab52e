# server/core: the server's core without gRPC/protobuf: frame validation, image preprocessing,
# session state, the batcher and inference worker, model loading, the server's log. Depends on
# mambabev_model (LibTorch, nlohmann-json), Abseil, libjpeg (JPEG decoding), OpenCV (PNG decoding,
# resizing) and spdlog (the log's thread-safe stderr sink and time stamps; log.h).
find_package(absl REQUIRED)
find_package(spdlog REQUIRED)
find_package(JPEG REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(ZLIB REQUIRED)

file(GLOB server_core_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER server_core_sources EXCLUDE REGEX "_test\\.cpp$")

add_library(mambabev_server_core STATIC ${server_core_sources})
target_include_directories(mambabev_server_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mambabev_server_core
  PUBLIC mambabev_model absl::status absl::statusor absl::strings absl::synchronization absl::time
  PRIVATE mambabev_base JPEG::JPEG opencv_core opencv_imgproc opencv_imgcodecs spdlog::spdlog
          ZLIB::ZLIB)
target_include_directories(mambabev_server_core PRIVATE ${OpenCV_INCLUDE_DIRS})
target_compile_options(mambabev_server_core PRIVATE ${MAMBABEV_WARNINGS})
target_precompile_headers(mambabev_server_core PRIVATE <torch/torch.h>)
# The built-in trained model (model/default/README.md): what the server loads when no model flag
# is given. The container image copies the directory to the same path.
set(MAMBABEV_DEFAULT_MODEL_DIR "${PROJECT_SOURCE_DIR}/model/default" CACHE PATH
    "directory of the built-in trained model (config.json, model.safetensors)")
# Only model_loader.cpp sees the path, outside the precompiled header (which the unit tests reuse
# and which a definition would invalidate for them).
set_source_files_properties(model_loader.cpp PROPERTIES
  COMPILE_DEFINITIONS "MAMBABEV_DEFAULT_MODEL_DIR=\"${MAMBABEV_DEFAULT_MODEL_DIR}\""
  SKIP_PRECOMPILE_HEADERS ON)

add_subdirectory(testing)

mambabev_add_unit_tests(mambabev_server_core ${CMAKE_CURRENT_SOURCE_DIR})
# Every unit test may use the test doubles (testing/).
file(GLOB server_core_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
foreach(src ${server_core_tests})
  get_filename_component(stem ${src} NAME_WE)
  target_link_libraries(mambabev_server_core_${stem} PRIVATE mambabev_server_testing)
endforeach()
# Tests encode images themselves.
foreach(t preprocessor_test frame_validator_test jpeg_decoder_test)
  if(TARGET mambabev_server_core_${t})
    target_link_libraries(mambabev_server_core_${t} PRIVATE JPEG::JPEG opencv_core opencv_imgproc
                          opencv_imgcodecs absl::strings)
    target_include_directories(mambabev_server_core_${t} PRIVATE ${OpenCV_INCLUDE_DIRS})
  endif()
endforeach()
