# base/: the vocabulary below every other library, standard library only, so the LibTorch-only
# model build (MAMBABEV_MODEL_ONLY) has it too: the quaternion -> rotation conversion, the
# nuScenes attribute rule, the seeded random stream. Two headers are header-only wrappers whose
# users link the library themselves: status_macros.h (absl::status, absl::statusor; model/ never
# includes it) and sha256.h (OpenSSL::Crypto).
add_library(mambabev_base STATIC
  attributes.cpp
  rng.cpp
  rotation.cpp
)
target_include_directories(mambabev_base PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_options(mambabev_base PRIVATE ${MAMBABEV_WARNINGS})

# mambabev_command_line: the command-line rules of every binary over Abseil flags
# (command_line.h). Not in the LibTorch-only build, which may have no Abseil (bench/main.cpp).
if(NOT MAMBABEV_MODEL_ONLY)
  find_package(absl REQUIRED)
  add_library(mambabev_command_line STATIC command_line.cpp)
  target_include_directories(mambabev_command_line PUBLIC ${PROJECT_SOURCE_DIR})
  target_link_libraries(mambabev_command_line PUBLIC absl::flags absl::flags_reflection
                        absl::status absl::statusor absl::strings)
  target_compile_options(mambabev_command_line PRIVATE ${MAMBABEV_WARNINGS})
endif()

mambabev_add_unit_tests(mambabev_base ${CMAKE_CURRENT_SOURCE_DIR})
if(TARGET mambabev_base_command_line_test)
  if(TARGET mambabev_command_line)
    target_link_libraries(mambabev_base_command_line_test PRIVATE mambabev_command_line)
  else()
    set_target_properties(mambabev_base_command_line_test PROPERTIES EXCLUDE_FROM_ALL TRUE)
    set_tests_properties(mambabev_base_command_line_test PROPERTIES DISABLED TRUE)
  endif()
endif()
