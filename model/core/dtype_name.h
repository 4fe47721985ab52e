// The names of the network precisions as the command lines take them
// (mambabev-bench --dtype, mambabev-train --autocast) and the records print
// them: float32, float16, bfloat16.
//
// Threading: pure functions.
#pragma once

#include <c10/core/ScalarType.h>

#include <optional>
#include <string_view>

namespace mambabev {

// "float32" -> kFloat, "float16" -> kHalf, "bfloat16" -> kBFloat16; nullopt for
// any other name.
std::optional<c10::ScalarType> DtypeFromName(std::string_view name);

// The name DtypeFromName reads for kFloat, kHalf and kBFloat16; c10's own name
// for another type.
const char* DtypeName(c10::ScalarType dtype);

// "float32, float16 or bfloat16": the names, for messages.
const char* DtypeNames();

}  // namespace mambabev
