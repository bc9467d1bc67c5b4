// SPDX-License-Identifier: MIT
// Status: the error type of every skinffd library call that can fail.
//
// Libraries never print and never exit; they return a Status whose message
// names what is wrong (and the file, where there is one). Only the command
// line turns it into text and an exit code. The success path allocates
// nothing, so Status is cheap to return from per-frame Validate() calls.
#pragma once

#include <string>
#include <utility>

namespace skinffd {

class [[nodiscard]] Status {
 public:
  Status() = default;  // success
  static Status Ok() { return Status(); }
  static Status Error(std::string message) {
    Status s;
    s.ok_ = false;
    s.message_ = std::move(message);
    return s;
  }

  bool ok() const { return ok_; }
  explicit operator bool() const { return ok_; }
  const std::string& message() const { return message_; }

  // Prefixes the message with context ("file.gltf: "), keeping success as is.
  Status WithContext(const std::string& context) && {
    if (!ok_) message_ = context + ": " + message_;
    return std::move(*this);
  }

 private:
  bool ok_ = true;
  std::string message_;
};

}  // namespace skinffd

// Propagates a failed Status to the caller.
#define SKINFFD_RETURN_IF_ERROR(expr)           \
  do {                                          \
    ::skinffd::Status skinffd_status_ = (expr); \
    if (!skinffd_status_.ok()) return skinffd_status_; \
  } while (0)
