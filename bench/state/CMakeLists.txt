# mambabev-bench-state: JSON lines: what writing and restoring one session's state costs (snapshot
# encoding, Redis SET and GET on a real redis-server, decoding), per preset. Needs the server core
# and the Redis backend, so it is built only without MAMBABEV_MODEL_ONLY.
find_package(absl REQUIRED)
add_executable(mambabev-bench-state state_bench.cpp)
target_link_libraries(mambabev-bench-state PRIVATE mambabev_state mambabev_server_core
                      mambabev_command_line absl::flags absl::strings)
target_compile_options(mambabev-bench-state PRIVATE ${MAMBABEV_WARNINGS})
