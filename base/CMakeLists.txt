# base/: the vocabulary below every other library, standard library only, so the LibTorch-only
# model build (MAMBABEV_MODEL_ONLY) has it too: the quaternion -> rotation conversion, the
# nuScenes attribute rule, the seeded random stream. status_macros.h is header-only; its users
# link absl::status and absl::statusor themselves (model/ never includes it).
add_library(mambabev_base STATIC
  attributes.cpp
  rng.cpp
  rotation.cpp
)
target_include_directories(mambabev_base PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_options(mambabev_base PRIVATE ${MAMBABEV_WARNINGS})

mambabev_add_unit_tests(mambabev_base ${CMAKE_CURRENT_SOURCE_DIR})
