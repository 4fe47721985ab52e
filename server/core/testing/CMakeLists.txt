# server/core/testing: the server core's test doubles, for tests only (no product binary links
# them): FakeModel (a deterministic InferenceModel that records its batches), test_frames.h
# (small valid frames and the options that accept them) and log_capture.h (the log's lines in
# memory; both header-only).
find_package(spdlog REQUIRED)
add_library(mambabev_server_testing STATIC fake_model.cpp)
target_link_libraries(mambabev_server_testing PUBLIC mambabev_server_core spdlog::spdlog)
target_compile_options(mambabev_server_testing PRIVATE ${MAMBABEV_WARNINGS})
target_precompile_headers(mambabev_server_testing REUSE_FROM mambabev_server_core)
