# client/mcap: the MCAP writer (mcap.dev/spec, plain C++ over zlib's CRC32) and the recorder that
# writes a served scene into it in Foxglove's schemas. The tests read the files back with the
# independent reader @mcap/core (tests/mcap/read_mcap.mjs; Node.js and tools/node, which
# tools/setup.sh installs).
find_package(ZLIB REQUIRED)

add_library(mambabev_mcap STATIC mcap_writer.cpp scene_recorder.cpp)
target_include_directories(mambabev_mcap PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mambabev_mcap PUBLIC mambabev_proto PRIVATE mambabev_foxglove ZLIB::ZLIB)
target_compile_options(mambabev_mcap PRIVATE ${MAMBABEV_WARNINGS})

mambabev_add_unit_tests(mambabev_mcap ${CMAKE_CURRENT_SOURCE_DIR})
foreach(test mcap_writer_test scene_recorder_test)
  if(TARGET mambabev_mcap_${test})
    target_compile_definitions(mambabev_mcap_${test} PRIVATE
                               MAMBABEV_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  endif()
endforeach()
