# server/metrics: Prometheus metrics (a ServerObserver over prometheus-cpp) and the HTTP server
# of their /metrics endpoint (GNU libmicrohttpd, found by pkg-config). Only the server binary and
# the tests link it; the core and the gRPC edge report to the ServerObserver interface.
find_package(absl REQUIRED)
find_package(prometheus-cpp CONFIG REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(MICROHTTPD REQUIRED IMPORTED_TARGET libmicrohttpd)

add_library(mambabev_metrics STATIC metrics_http_server.cpp prometheus_metrics.cpp)
target_include_directories(mambabev_metrics PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mambabev_metrics
  PUBLIC mambabev_server_core prometheus-cpp::core absl::strings absl::time
  PRIVATE PkgConfig::MICROHTTPD)
target_compile_options(mambabev_metrics PRIVATE ${MAMBABEV_WARNINGS})

mambabev_add_unit_tests(mambabev_metrics ${CMAKE_CURRENT_SOURCE_DIR})
