#pragma once
/// @file can_uri.hpp
/// One URI selects the CAN transport:
///   socketcan:IFACE                              e.g. socketcan:can0
///   cannelloni:HOST:REMOTE_PORT:LOCAL_PORT       e.g. cannelloni:127.0.0.1:20000:20001
///   inproc:NAME                                  needs an InprocNetwork in CanBusOptions
///   candump:PATH                                 replay a candump -L log (read-only)

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>

#include "drystone/hal/can_bus.hpp"
#include "drystone/hal/inproc_bus.hpp"

namespace drystone::hal {

struct CanBusOptions {
  InprocNetwork* inproc_network{nullptr};  ///< required for inproc: URIs
};

/// The parts of cannelloni:HOST:REMOTE_PORT:LOCAL_PORT (ports 0..65535; what 0 means is the
/// caller's: open_can_bus refuses a remote port 0, a local port 0 is an ephemeral one).
struct CannelloniUri {
  std::string host;
  std::uint16_t remote_port{0};
  std::uint16_t local_port{0};
};
/// Throws std::invalid_argument naming the URI if it is not a well-formed cannelloni: URI.
CannelloniUri parse_cannelloni_uri(std::string_view uri);

/// Opens the transport. Throws std::invalid_argument naming the URI if it is malformed or its
/// scheme unknown, CanBusError if the transport cannot be opened (e.g. no AF_CAN).
std::unique_ptr<CanBus> open_can_bus(std::string_view uri, const CanBusOptions& options = {});

}  // namespace drystone::hal
