// Status plumbing for every library above base/ (this Debian's Abseil has no RETURN_IF_ERROR /
// ASSIGN_OR_RETURN). Header-only; a user links absl::status and absl::statusor.
#pragma once

#include <utility>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

// Returns from the calling function if `expr` (an absl::Status) is not OK.
#define MAMBABEV_RETURN_IF_ERROR(expr)          \
  do {                                          \
    const ::absl::Status mambabev_st = (expr);  \
    if (!mambabev_st.ok()) {                    \
      return mambabev_st;                       \
    }                                           \
  } while (false)

#define MAMBABEV_CONCAT_INNER(a, b) a##b
#define MAMBABEV_CONCAT(a, b) MAMBABEV_CONCAT_INNER(a, b)

// `lhs` = value of `rexpr` (an absl::StatusOr<T>), or returns its status from the calling function.
#define MAMBABEV_ASSIGN_OR_RETURN(lhs, rexpr) \
  MAMBABEV_ASSIGN_OR_RETURN_IMPL(MAMBABEV_CONCAT(mambabev_so_, __LINE__), lhs, rexpr)

#define MAMBABEV_ASSIGN_OR_RETURN_IMPL(so, lhs, rexpr) \
  auto so = (rexpr);                                   \
  if (!so.ok()) {                                      \
    return so.status();                                \
  }                                                    \
  lhs = std::move(so).value()
