#pragma once
/// @file operator_channel.hpp
/// The operator channel: the controller raises alerts, the operator acknowledges them or requests
/// an operator reset (the only way out of a latched fault).

#include <cstdint>
#include <optional>
#include <string>

#include "drystone/hal/io_status.hpp"
#include "drystone/hal/time.hpp"

namespace drystone::hal {

enum class AlertSeverity { kInfo = 0, kWarn = 1, kPause = 2, kSafeStop = 3, kEStop = 4 };
enum class AckKind { kAcknowledge = 0, kReject = 1, kOperatorReset = 2 };

struct Alert {
  std::uint16_t id{0};  ///< unique per raised alert, echoed by the acknowledgement
  AlertSeverity severity{AlertSeverity::kInfo};
  std::uint16_t code{0};  ///< what happened (application-defined catalogue)
  std::string text;       ///< for logs and local displays; not carried over CAN
};

struct OperatorAck {
  std::uint16_t alert_id{0};
  AckKind kind{AckKind::kAcknowledge};
  Time stamp{0};
};

/// Implementations: HeapCanDriver (OPERATOR_ALERT / OPERATOR_ACK), MockOperatorChannel.
/// Not thread-safe.
class OperatorChannel {
 public:
  virtual ~OperatorChannel() = default;
  [[nodiscard]] virtual IoStatus raise_alert(const Alert& alert, Time now) = 0;
  /// Oldest unread acknowledgement, if any.
  virtual std::optional<OperatorAck> take_acknowledgement() = 0;
};

}  // namespace drystone::hal
