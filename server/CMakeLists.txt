# server/: the serving process. core/ (sessions, batching, the inference worker, preprocessing) has
# no gRPC; grpc/ is the API edge (service, reactors, wire conversion); main.cpp is the binary.
add_subdirectory(core)
add_subdirectory(grpc)
add_subdirectory(metrics)
add_subdirectory(state)
add_subdirectory(viewer)

find_package(absl REQUIRED)
add_executable(mambabev-server main.cpp)
target_link_libraries(mambabev-server PRIVATE mambabev_grpc mambabev_metrics mambabev_state mambabev_viewer
                      mambabev_command_line
                      absl::flags)
target_compile_options(mambabev-server PRIVATE ${MAMBABEV_WARNINGS})
