// Result<T>: a value or an Error, the way core reports failure (no exceptions
// cross the core API for expected failures such as a window that is too short).
#pragma once

#include <string>
#include <string_view>
#include <utility>
#include <variant>

#include "core/error_code.h"

namespace servodrift::core {

// A failure with a stable machine-readable code (core/error_code.h:
// ErrorCode::kWindowTooShort, on the wire "window_too_short") and a human
// message.
struct Error {
  ErrorCode code;
  std::string message;

  // The code's wire string (ErrorCodeName), NUL-terminated.
  std::string_view name() const { return ErrorCodeName(code); }
};

template <typename T>
class Result {
 public:
  Result(T value) : v_(std::move(value)) {}      // NOLINT: implicit by design
  Result(Error error) : v_(std::move(error)) {}  // NOLINT: implicit by design

  bool ok() const { return std::holds_alternative<T>(v_); }
  explicit operator bool() const { return ok(); }

  // Precondition: ok().
  const T& value() const& { return std::get<T>(v_); }
  T& value() & { return std::get<T>(v_); }
  T&& value() && { return std::get<T>(std::move(v_)); }
  const T& operator*() const& { return value(); }
  const T* operator->() const { return &value(); }

  // Precondition: !ok().
  const Error& error() const { return std::get<Error>(v_); }

 private:
  std::variant<T, Error> v_;
};

}  // namespace servodrift::core
