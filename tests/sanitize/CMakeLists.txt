# A second build, with clang and a sanitizer, of the server's own code (the core: validation,
# preprocessing, session store, batcher, worker; the gRPC layer: service, reactors, watch hub;
# the client library the tests drive it with) and of the tests that exercise it on many threads.
# The network and LibTorch are not instrumented: the model library comes prebuilt from the main
# build (MAMBABEV_MAIN_BUILD), the same C++ ABI; gRPC, protobuf and Abseil are Debian's.
#
# MAMBABEV_SANITIZER selects the variant:
#   address  AddressSanitizer + UndefinedBehaviorSanitizer: the core's tests, the gRPC service
#            and storm tests, and a libFuzzer target over wire-frame conversion, validation and
#            preprocessing (tests/fuzz).
#   thread   ThreadSanitizer: the same service and storm tests, and the core's concurrent tests.
#            Debian's Abseil is not instrumented, so absl_mutex_tsan.cpp reports its locks to TSan.
# tools/sanitize.sh configures, builds and runs both; CTest runs that script.
cmake_minimum_required(VERSION 3.22)
project(mambabev_sanitize CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT MAMBABEV_MAIN_BUILD)
  message(FATAL_ERROR "set MAMBABEV_MAIN_BUILD to the main build directory")
endif()
set(MAMBABEV_SANITIZER address CACHE STRING "address (ASan + UBSan) or thread (TSan)")
get_filename_component(root ${CMAKE_CURRENT_SOURCE_DIR}/../.. ABSOLUTE)

find_package(Torch REQUIRED)
find_package(OpenMP REQUIRED)
find_package(absl REQUIRED)
find_package(JPEG REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)
find_package(GTest REQUIRED)
find_package(spdlog REQUIRED)
find_package(ZLIB REQUIRED)
find_package(OpenSSL REQUIRED)

if(MAMBABEV_SANITIZER STREQUAL "address")
  set(sanitize -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
      # vptr checks need RTTI of every polymorphic type, LibTorch's included: it is not rebuilt.
      -fno-sanitize=vptr)
  # Coverage for the fuzzer's guidance (the runtime is linked into the fuzzer only).
  set(fuzz_coverage -fsanitize=fuzzer-no-link)
elseif(MAMBABEV_SANITIZER STREQUAL "thread")
  set(sanitize -fsanitize=thread -fno-omit-frame-pointer)
  set(fuzz_coverage)
else()
  message(FATAL_ERROR "MAMBABEV_SANITIZER must be address or thread; was ${MAMBABEV_SANITIZER}")
endif()

# The model and the plain-C++ libraries below it, as the main build made them.
add_library(base_prebuilt STATIC IMPORTED)
set_target_properties(base_prebuilt PROPERTIES
  IMPORTED_LOCATION ${MAMBABEV_MAIN_BUILD}/base/libmambabev_base.a)
add_library(rig_prebuilt STATIC IMPORTED)
set_target_properties(rig_prebuilt PROPERTIES
  IMPORTED_LOCATION ${MAMBABEV_MAIN_BUILD}/model/libmambabev_rig.a)
target_link_libraries(rig_prebuilt INTERFACE base_prebuilt)
add_library(model_prebuilt STATIC IMPORTED)
set_target_properties(model_prebuilt PROPERTIES
  IMPORTED_LOCATION ${MAMBABEV_MAIN_BUILD}/model/libmambabev_model.a)
target_link_libraries(model_prebuilt INTERFACE rig_prebuilt ${TORCH_LIBRARIES} OpenMP::OpenMP_CXX)

file(GLOB core_sources ${root}/server/core/*.cpp)
list(FILTER core_sources EXCLUDE REGEX "_test\\.cpp$")
add_library(core_sanitized STATIC ${core_sources})
# As server/core/CMakeLists.txt defines it for the one file that reads it.
set_source_files_properties(${root}/server/core/model_loader.cpp PROPERTIES
  COMPILE_DEFINITIONS "MAMBABEV_DEFAULT_MODEL_DIR=\"${root}/model/default\""
  SKIP_PRECOMPILE_HEADERS ON)
target_include_directories(core_sanitized PUBLIC ${root} ${OpenCV_INCLUDE_DIRS} ${TORCH_INCLUDE_DIRS})
target_compile_options(core_sanitized PUBLIC ${sanitize} ${fuzz_coverage} -pthread)
# LibTorch's headers dominate the compile time; the sources and tests that include them share one
# precompiled copy.
target_precompile_headers(core_sanitized PRIVATE <torch/torch.h>)
target_link_options(core_sanitized PUBLIC ${sanitize})
target_link_libraries(core_sanitized PUBLIC model_prebuilt absl::status absl::statusor
                      absl::strings absl::synchronization absl::time JPEG::JPEG opencv_core
                      opencv_imgproc opencv_imgcodecs spdlog::spdlog ZLIB::ZLIB OpenSSL::Crypto)
# Objects every test executable links whole: under TSan, the absl::Mutex definitions that
# interpose Debian's (exported from the executable, so libgrpc's mutexes use them too).
set(test_objects)
if(MAMBABEV_SANITIZER STREQUAL "thread")
  add_library(absl_mutex_tsan OBJECT ${CMAKE_CURRENT_SOURCE_DIR}/absl_mutex_tsan.cpp)
  target_compile_options(absl_mutex_tsan PRIVATE ${sanitize})
  target_link_libraries(absl_mutex_tsan PUBLIC absl::synchronization dl)
  set(test_objects $<TARGET_OBJECTS:absl_mutex_tsan>)
endif()

# The core's test doubles (server/core/testing/), for the tests below only.
add_library(core_testing_sanitized STATIC ${root}/server/core/testing/fake_model.cpp)
target_link_libraries(core_testing_sanitized PUBLIC core_sanitized)
target_precompile_headers(core_testing_sanitized REUSE_FROM core_sanitized)

foreach(test session_store_test batcher_test batcher_log_test frame_validator_test
             session_persistence_test)
  add_executable(${test} ${root}/server/core/${test}.cpp ${test_objects})
  target_link_libraries(${test} PRIVATE core_testing_sanitized GTest::gtest GTest::gtest_main dl)
  target_precompile_headers(${test} REUSE_FROM core_sanitized)
  set_target_properties(${test} PROPERTIES ENABLE_EXPORTS ON)
endforeach()

# The generated messages. Under TSan they stay uninstrumented, like the protobuf and gRPC code
# that parses and serialises them on gRPC's threads (whose hand-offs TSan cannot see).
set(gen ${MAMBABEV_MAIN_BUILD}/proto/gen)
add_library(proto_messages STATIC ${gen}/mambabev/v1/mambabev.pb.cc ${gen}/mambabev/v1/mambabev.grpc.pb.cc)
target_include_directories(proto_messages PUBLIC ${gen})
target_link_libraries(proto_messages PUBLIC protobuf::libprotobuf gRPC::grpc++)
if(MAMBABEV_SANITIZER STREQUAL "address")
  target_compile_options(proto_messages PRIVATE ${sanitize})
endif()

# Wire conversion, the gRPC service and the client library, as the server and tests compile them.
file(GLOB grpc_sources ${root}/server/grpc/*.cpp)
list(FILTER grpc_sources EXCLUDE REGEX "_test\\.cpp$")
add_library(grpc_sanitized STATIC ${grpc_sources} ${root}/client/mambabev_client.cpp
            ${root}/client/scene_sender.cpp ${root}/client/scene_stream.cpp
            ${root}/client/synthetic_frame.cpp)
target_link_libraries(grpc_sanitized PUBLIC core_sanitized proto_messages gRPC::grpc++
                      gRPC::grpc++_reflection)
target_precompile_headers(grpc_sanitized REUSE_FROM core_sanitized)

foreach(test grpc_service_test grpc_storm_test)
  add_executable(${test} ${root}/tests/${test}.cpp ${test_objects})
  target_link_libraries(${test} PRIVATE grpc_sanitized core_testing_sanitized GTest::gtest
                        GTest::gtest_main dl)
  target_precompile_headers(${test} REUSE_FROM core_sanitized)
  set_target_properties(${test} PROPERTIES ENABLE_EXPORTS ON)
endforeach()

# The client's stream window: a writer and a reader thread, and Send reading on its own behalf.
add_executable(scene_stream_test ${root}/client/scene_stream_test.cpp ${test_objects})
target_link_libraries(scene_stream_test PRIVATE grpc_sanitized GTest::gtest GTest::gtest_main dl)
set_target_properties(scene_stream_test PROPERTIES ENABLE_EXPORTS ON)

# SceneSender: a source thread, a writer per stream and the reader, across reopened streams.
add_executable(scene_sender_test ${root}/client/scene_sender_test.cpp ${test_objects})
target_link_libraries(scene_sender_test PRIVATE grpc_sanitized GTest::gtest GTest::gtest_main dl)
set_target_properties(scene_sender_test PROPERTIES ENABLE_EXPORTS ON)

if(MAMBABEV_SANITIZER STREQUAL "address")
  add_executable(frame_fuzzer ${root}/tests/fuzz/frame_fuzzer.cpp)
  target_compile_options(frame_fuzzer PRIVATE -fsanitize=fuzzer)
  target_link_options(frame_fuzzer PRIVATE -fsanitize=fuzzer)
  target_link_libraries(frame_fuzzer PRIVATE grpc_sanitized)

  add_executable(make_frame_seeds ${root}/tests/fuzz/make_frame_seeds.cpp)
  target_link_libraries(make_frame_seeds PRIVATE grpc_sanitized)
endif()

# The live viewer (server/viewer): its io thread against the threads that publish results and the
# test's client threads. It needs neither the core's sources nor the service: wire conversion and
# the token table come as sources (instrumented), Beast is header-only, prometheus-cpp is Debian's.
find_package(Boost REQUIRED)
find_package(prometheus-cpp CONFIG REQUIRED)
find_package(OpenSSL REQUIRED)
add_executable(foxglove_viewer_test ${root}/server/viewer/foxglove_viewer_test.cpp
               ${root}/server/viewer/foxglove_viewer.cpp
               ${MAMBABEV_MAIN_BUILD}/server/viewer/viewer_page.cpp
               ${root}/foxglove/scene_messages.cpp ${root}/server/grpc/convert.cpp
               ${root}/server/grpc/tenant_auth.cpp ${root}/server/grpc/transport_security.cpp
               ${test_objects})
target_include_directories(foxglove_viewer_test PRIVATE ${root} ${TORCH_INCLUDE_DIRS})
target_compile_options(foxglove_viewer_test PRIVATE ${sanitize} -pthread)
target_link_options(foxglove_viewer_test PRIVATE ${sanitize})
target_link_libraries(foxglove_viewer_test PRIVATE proto_messages prometheus-cpp::core
                      Boost::headers OpenSSL::Crypto absl::status absl::statusor absl::strings
                      absl::synchronization GTest::gtest GTest::gtest_main dl)
set_target_properties(foxglove_viewer_test PROPERTIES ENABLE_EXPORTS ON)
