# tests/: tests that cross the network or a process boundary: a real gRPC server on 127.0.0.1 (an
# ephemeral port) in-process with the real core, and the mambabev-server binary as a subprocess.
function(mambabev_add_e2e_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE mambabev_grpc mambabev_client GTest::gtest GTest::gtest_main)
  target_compile_options(${name} PRIVATE ${MAMBABEV_WARNINGS})
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  add_test(NAME ${name} COMMAND ${name})
  set_tests_properties(${name} PROPERTIES ENVIRONMENT "OMP_NUM_THREADS=2" TIMEOUT 120)
endfunction()

# The service over the core with FakeModel: streams, errors, watchers, sessions, overload, shutdown.
mambabev_add_e2e_test(mambabev_e2e_grpc_service_test grpc_service_test.cpp)
# Storms: refused and accepted frames on many streams, cancels, watchers, shutdown under load
# (also built under ASan + UBSan and TSan by tests/sanitize).
mambabev_add_e2e_test(mambabev_e2e_grpc_storm_test grpc_storm_test.cpp)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
target_link_libraries(mambabev_e2e_grpc_storm_test PRIVATE opencv_core opencv_imgproc opencv_imgcodecs)
target_include_directories(mambabev_e2e_grpc_storm_test PRIVATE ${OpenCV_INCLUDE_DIRS})
# TLS, mutual TLS, bearer tokens, tenant scoping and the stream limit (certificates by openssl).
mambabev_add_e2e_test(mambabev_e2e_security_test security_test.cpp)
# The three above run the core on FakeModel (server/core/testing/).
foreach(test mambabev_e2e_grpc_service_test mambabev_e2e_grpc_storm_test mambabev_e2e_security_test)
  target_link_libraries(${test} PRIVATE mambabev_server_testing)
endforeach()
# The real small-preset network end to end through gRPC.
mambabev_add_e2e_test(mambabev_e2e_small_model_test small_model_test.cpp)
# build/bin/mambabev-server as a subprocess: health, Detect, SIGTERM (also under load).
mambabev_add_e2e_test(mambabev_e2e_server_binary_test server_binary_test.cpp)
# A real Prometheus server scraping the binary; the project's alert rules loaded.
mambabev_add_e2e_test(mambabev_e2e_prometheus_scrape_test prometheus_scrape_test.cpp)
# The binary's log: the start-up summary, JSON lines, refused flags, nothing secret.
mambabev_add_e2e_test(mambabev_e2e_server_log_test server_log_test.cpp)
foreach(test mambabev_e2e_server_binary_test mambabev_e2e_prometheus_scrape_test
             mambabev_e2e_server_log_test)
  add_dependencies(${test} mambabev-server)
  target_compile_definitions(${test} PRIVATE
                             MAMBABEV_SERVER_BINARY="$<TARGET_FILE:mambabev-server>"
                             MAMBABEV_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endforeach()
# Three binary replicas behind HAProxy (Debian's haproxy) running deploy/haproxy/haproxy.cfg.
mambabev_add_e2e_test(mambabev_e2e_replica_set_test replica_set_test.cpp)
add_dependencies(mambabev_e2e_replica_set_test mambabev-server)
target_compile_definitions(mambabev_e2e_replica_set_test PRIVATE
                           MAMBABEV_SERVER_BINARY="$<TARGET_FILE:mambabev-server>"
                           MAMBABEV_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# 70-80 s on 2 shared cores: three replica sets, a kill and a rolling restart.
set_tests_properties(mambabev_e2e_replica_set_test PROPERTIES TIMEOUT 180)
# The session state tier on a real redis-server (Debian's redis-server): a rolling restart and a
# kill -9 through HAProxy, and Redis killed under a stream.
mambabev_add_e2e_test(mambabev_e2e_state_tier_test state_tier_test.cpp)
add_dependencies(mambabev_e2e_state_tier_test mambabev-server)
target_compile_definitions(mambabev_e2e_state_tier_test PRIVATE
                           MAMBABEV_SERVER_BINARY="$<TARGET_FILE:mambabev-server>"
                           MAMBABEV_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
set_tests_properties(mambabev_e2e_state_tier_test PROPERTIES TIMEOUT 240)
# The Python client (client/python/) against the server binary: stubs generated from proto/ at run
# time with Debian's grpc_tools. Exit status 77 (skipped) without the Python gRPC packages.
add_test(NAME mambabev_e2e_python_client
         COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/client/python/test_python_client.py)
set_tests_properties(mambabev_e2e_python_client PROPERTIES
  ENVIRONMENT "MAMBABEV_SERVER_BINARY=$<TARGET_FILE:mambabev-server>;MAMBABEV_PROTO_DIR=${PROJECT_SOURCE_DIR}/proto;OMP_NUM_THREADS=2"
  SKIP_RETURN_CODE 77 TIMEOUT 120)
# mambabev-client stream and mambabev-loadgen against the server binary, on a synthetic scene.
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs videoio)
mambabev_add_e2e_test(mambabev_e2e_scene_clients_test scene_clients_test.cpp)
add_dependencies(mambabev_e2e_scene_clients_test mambabev-server mambabev-client mambabev-loadgen)
target_link_libraries(mambabev_e2e_scene_clients_test PRIVATE mambabev_synth mambabev_scene
                      mambabev_eval opencv_imgcodecs opencv_videoio)
target_include_directories(mambabev_e2e_scene_clients_test PRIVATE ${OpenCV_INCLUDE_DIRS})
target_compile_definitions(mambabev_e2e_scene_clients_test PRIVATE
                           MAMBABEV_SERVER_BINARY="$<TARGET_FILE:mambabev-server>"
                           MAMBABEV_CLIENT_BINARY="$<TARGET_FILE:mambabev-client>"
                           MAMBABEV_LOADGEN_BINARY="$<TARGET_FILE:mambabev-loadgen>"
                           MAMBABEV_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# The server binary with the built-in model under loadgen's overload: its peak resident memory
# stays under the bound it exports.
mambabev_add_e2e_test(mambabev_e2e_memory_bound_test memory_bound_test.cpp)
add_dependencies(mambabev_e2e_memory_bound_test mambabev-server mambabev-loadgen)
target_compile_definitions(mambabev_e2e_memory_bound_test PRIVATE
                           MAMBABEV_SERVER_BINARY="$<TARGET_FILE:mambabev-server>"
                           MAMBABEV_LOADGEN_BINARY="$<TARGET_FILE:mambabev-loadgen>")
# The built-in trained model through the server binary and the client binary, scored.
mambabev_add_e2e_test(mambabev_e2e_default_model_test default_model_test.cpp)
add_dependencies(mambabev_e2e_default_model_test mambabev-server mambabev-client)
target_link_libraries(mambabev_e2e_default_model_test PRIVATE mambabev_synth mambabev_scene
                      mambabev_eval mambabev_server_core)
target_compile_definitions(mambabev_e2e_default_model_test PRIVATE
                           MAMBABEV_SERVER_BINARY="$<TARGET_FILE:mambabev-server>"
                           MAMBABEV_CLIENT_BINARY="$<TARGET_FILE:mambabev-client>")
# The server core, the gRPC service and its storm tests under AddressSanitizer +
# UndefinedBehaviorSanitizer (clang, a nested build that links this build's model library), then
# the wire-frame fuzzer for 45 s from real frames; and the same tests under ThreadSanitizer, the
# eight-stream storm three more times. Serial: each builds with every core.
add_test(NAME mambabev_sanitize_address
         COMMAND ${PROJECT_SOURCE_DIR}/tools/sanitize.sh address ${CMAKE_BINARY_DIR} 45)
add_test(NAME mambabev_sanitize_thread
         COMMAND ${PROJECT_SOURCE_DIR}/tools/sanitize.sh thread ${CMAKE_BINARY_DIR} 3)
set_tests_properties(mambabev_sanitize_address mambabev_sanitize_thread PROPERTIES
                     TIMEOUT 1800 RUN_SERIAL TRUE)
# The live viewer (server/viewer) through the Foxglove protocol's client library and through its
# page in Debian's chromium, against the server binary on a synthetic scene: Node.js tests over
# tools/node's packages (tools/setup.sh installs both). MAMBABEV_VIEWER_SCREENSHOT=FILE makes the
# page test save its screenshot (docs/viewer.png).
find_program(MAMBABEV_NODE node)
if(MAMBABEV_NODE)
  set(viewer_test_env
      "MAMBABEV_SERVER_BINARY=$<TARGET_FILE:mambabev-server>"
      "MAMBABEV_CLIENT_BINARY=$<TARGET_FILE:mambabev-client>"
      "MAMBABEV_SCENE_BINARY=$<TARGET_FILE:mambabev-scene>"
      "OMP_NUM_THREADS=2")
  add_test(NAME mambabev_e2e_viewer_protocol_test
           COMMAND ${MAMBABEV_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/viewer/viewer_protocol_test.mjs)
  add_test(NAME mambabev_e2e_viewer_page_test
           COMMAND ${MAMBABEV_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/viewer/viewer_page_test.mjs)
  set_tests_properties(mambabev_e2e_viewer_protocol_test mambabev_e2e_viewer_page_test PROPERTIES
                       ENVIRONMENT "${viewer_test_env}" TIMEOUT 180)
endif()
