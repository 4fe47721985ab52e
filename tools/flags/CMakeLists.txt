# tools/flags: the flags more than one tool command takes (tool_flags.h), defined once.
find_package(absl REQUIRED)
add_library(mambabev_tool_flags STATIC tool_flags.cpp)
target_include_directories(mambabev_tool_flags PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mambabev_tool_flags PUBLIC absl::flags)
target_compile_options(mambabev_tool_flags PRIVATE ${MAMBABEV_WARNINGS})
