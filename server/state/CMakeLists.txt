# server/state: the session state tier's Redis backend (hiredis, found by pkg-config). Only the
# server binary and the tests link it; the core sees the SessionStateBackend interface.
find_package(absl REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(HIREDIS REQUIRED IMPORTED_TARGET hiredis)

add_library(mambabev_state STATIC redis_state_backend.cpp)
target_include_directories(mambabev_state PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mambabev_state
  PUBLIC mambabev_server_core absl::status absl::statusor absl::strings absl::time
  PRIVATE PkgConfig::HIREDIS)
target_compile_options(mambabev_state PRIVATE ${MAMBABEV_WARNINGS})

mambabev_add_unit_tests(mambabev_state ${CMAKE_CURRENT_SOURCE_DIR})
