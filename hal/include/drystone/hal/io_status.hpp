#pragma once
/// @file io_status.hpp
/// The typed result of every non-blocking HAL I/O call.

#include <string_view>

namespace drystone::hal {

/// Ok: done. WouldBlock: nothing to read / cannot write now, try again later (EAGAIN, ENOBUFS).
/// Error: the call failed; the object's last_error() says why.
enum class IoStatus { Ok, WouldBlock, Error };

constexpr std::string_view to_string(IoStatus status) {
  switch (status) {
    case IoStatus::Ok:
      return "Ok";
    case IoStatus::WouldBlock:
      return "WouldBlock";
    case IoStatus::Error:
      return "Error";
  }
  return "?";
}

}  // namespace drystone::hal
