# client/mcap: the MCAP writer (mcap.dev/spec) that recordings of served scenes go to. Plain C++
# over zlib (CRC32). Its test reads the file back with the independent reader @mcap/core
# (tests/mcap/read_mcap.mjs; Node.js and tools/node, which tools/setup.sh installs).
find_package(ZLIB REQUIRED)

add_library(mambabev_mcap STATIC mcap_writer.cpp)
target_include_directories(mambabev_mcap PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mambabev_mcap PRIVATE ZLIB::ZLIB)
target_compile_options(mambabev_mcap PRIVATE ${MAMBABEV_WARNINGS})

mambabev_add_unit_tests(mambabev_mcap ${CMAKE_CURRENT_SOURCE_DIR})
if(TARGET mambabev_mcap_mcap_writer_test)
  target_compile_definitions(mambabev_mcap_mcap_writer_test PRIVATE
                             MAMBABEV_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
