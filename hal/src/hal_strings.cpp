// to_string() of the small HAL vocabulary types, kept together so the headers stay declarations.
#include <cstdio>

#include "drystone/hal/arm.hpp"
#include "drystone/hal/can_frame.hpp"
#include "drystone/hal/grapple.hpp"

namespace drystone::hal {

std::string to_string(const CanFrame& frame) {
  char buffer[64];
  int n = std::snprintf(buffer, sizeof buffer, frame.extended ? "%08X#" : "%03X#", frame.id);
  std::string text(buffer, static_cast<std::size_t>(n));
  if (frame.remote) return text + "R";
  for (std::size_t i = 0; i < frame.length && i < kCanMaxDataLength; ++i) {
    std::snprintf(buffer, sizeof buffer, "%02X", frame.data[i]);
    text += buffer;
  }
  return text;
}

std::string_view to_string(CommandStatus status) {
  switch (status) {
    case CommandStatus::kAccepted:
      return "accepted";
    case CommandStatus::kNotActive:
      return "not active";
    case CommandStatus::kNotFinite:
      return "not finite";
    case CommandStatus::kPositionLimit:
      return "position limit";
    case CommandStatus::kVelocityLimit:
      return "velocity limit";
    case CommandStatus::kRateLimit:
      return "rate limit";
    case CommandStatus::kValueLimit:
      return "value limit";
    case CommandStatus::kCommunicationLost:
      return "communication lost";
    case CommandStatus::kTransportError:
      return "transport error";
  }
  return "?";
}

std::string_view to_string(GrappleMode mode) {
  switch (mode) {
    case GrappleMode::kHold:
      return "hold";
    case GrappleMode::kOpen:
      return "open";
    case GrappleMode::kClose:
      return "close";
  }
  return "?";
}

}  // namespace drystone::hal
