#include "model/core/dtype_name.h"

namespace mambabev {

std::optional<c10::ScalarType> DtypeFromName(std::string_view name) {
  for (const c10::ScalarType dtype : {c10::kFloat, c10::kHalf, c10::kBFloat16}) {
    if (name == DtypeName(dtype)) return dtype;
  }
  return std::nullopt;
}

const char* DtypeName(c10::ScalarType dtype) {
  switch (dtype) {
    case c10::kFloat:
      return "float32";
    case c10::kHalf:
      return "float16";
    case c10::kBFloat16:
      return "bfloat16";
    default:
      return c10::toString(dtype);
  }
}

const char* DtypeNames() { return "float32, float16 or bfloat16"; }

}  // namespace mambabev
