# server/grpc: the gRPC edge of the server: wire conversion, the callback service and its
# reactors, watch fan-out, and MambaBevServer (gRPC server + core assembly, health, shutdown).
find_package(absl REQUIRED)
find_package(gRPC CONFIG REQUIRED)
find_package(OpenSSL REQUIRED)  # base/sha256.h: tenant_auth.cpp keeps bearer tokens as digests

add_library(mambabev_grpc STATIC
  convert.cpp
  mambabev_server.cpp
  mambabev_service.cpp
  stream_scene_reactor.cpp
  tenant_auth.cpp
  transport_security.cpp
  watch_hub.cpp
  watch_session_reactor.cpp
)
target_include_directories(mambabev_grpc PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mambabev_grpc
  PUBLIC mambabev_proto mambabev_server_core gRPC::grpc++ absl::status absl::statusor
         absl::strings absl::synchronization absl::time
  PRIVATE gRPC::grpc++_reflection OpenSSL::Crypto)
target_compile_options(mambabev_grpc PRIVATE ${MAMBABEV_WARNINGS})

mambabev_add_unit_tests(mambabev_grpc ${CMAKE_CURRENT_SOURCE_DIR})
