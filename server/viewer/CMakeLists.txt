# server/viewer: the live viewer (FoxgloveViewer: the Foxglove WebSocket protocol over
# Boost.Beast, header-only from Debian's libboost-dev) and its page, web/index.html, embedded
# into the library at build time (no file to install; an edit to the page takes a rebuild).
find_package(Boost REQUIRED)
find_package(prometheus-cpp CONFIG REQUIRED)
find_package(Threads REQUIRED)

set(viewer_page ${CMAKE_CURRENT_SOURCE_DIR}/web/index.html)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${viewer_page})
file(READ ${viewer_page} VIEWER_PAGE)
# viewer_page.cpp.in holds the page as a raw string literal ending at )viewer_page".
string(FIND "${VIEWER_PAGE}" ")viewer_page\"" page_delimiter)
if(NOT page_delimiter EQUAL -1)
  message(FATAL_ERROR "${viewer_page} must not contain )viewer_page\" (the embedding's delimiter)")
endif()
configure_file(viewer_page.cpp.in ${CMAKE_CURRENT_BINARY_DIR}/viewer_page.cpp @ONLY)

add_library(mambabev_viewer STATIC foxglove_viewer.cpp ${CMAKE_CURRENT_BINARY_DIR}/viewer_page.cpp)
target_include_directories(mambabev_viewer PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mambabev_viewer
  PUBLIC mambabev_server_core prometheus-cpp::core
  PRIVATE mambabev_grpc mambabev_foxglove Boost::headers Threads::Threads)
target_compile_options(mambabev_viewer PRIVATE ${MAMBABEV_WARNINGS})

mambabev_add_unit_tests(mambabev_viewer ${CMAKE_CURRENT_SOURCE_DIR})
# The test's clients are Beast's too.
if(TARGET mambabev_viewer_foxglove_viewer_test)
  target_link_libraries(mambabev_viewer_foxglove_viewer_test PRIVATE Boost::headers)
endif()
