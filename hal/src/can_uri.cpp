#include "drystone/hal/can_uri.hpp"

#include <charconv>
#include <stdexcept>

#include "drystone/hal/candump_log.hpp"
#include "drystone/hal/cannelloni_bus.hpp"
#include "drystone/hal/socketcan_bus.hpp"

namespace drystone::hal {

namespace {

[[noreturn]] void bad_uri(std::string_view uri, const std::string& why) {
  throw std::invalid_argument("CAN URI '" + std::string(uri) + "': " + why +
                              " (expected socketcan:IFACE, cannelloni:HOST:REMOTE_PORT:LOCAL_PORT, "
                              "inproc:NAME or candump:PATH)");
}

std::uint16_t port(std::string_view uri, std::string_view text, const char* which) {
  unsigned value = 0;
  const auto [ptr, ec] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (text.empty() || ec != std::errc{} || ptr != text.data() + text.size() || value > 65535) {
    bad_uri(uri, std::string(which) + " '" + std::string(text) + "' is not a port number 0..65535");
  }
  return static_cast<std::uint16_t>(value);
}

}  // namespace

CannelloniUri parse_cannelloni_uri(std::string_view uri) {
  constexpr std::string_view scheme = "cannelloni:";
  if (uri.substr(0, scheme.size()) != scheme) bad_uri(uri, "not a cannelloni: URI");
  const std::string_view rest = uri.substr(scheme.size());
  // HOST:REMOTE_PORT:LOCAL_PORT; the host is everything before the last two colons.
  const auto last = rest.rfind(':');
  if (last == std::string_view::npos || last == 0) bad_uri(uri, "missing REMOTE_PORT:LOCAL_PORT");
  const auto middle = rest.rfind(':', last - 1);
  if (middle == std::string_view::npos || middle == 0) bad_uri(uri, "missing HOST or a port");
  CannelloniUri c;
  c.host = std::string(rest.substr(0, middle));
  c.remote_port = port(uri, rest.substr(middle + 1, last - middle - 1), "REMOTE_PORT");
  c.local_port = port(uri, rest.substr(last + 1), "LOCAL_PORT");
  return c;
}

std::unique_ptr<CanBus> open_can_bus(std::string_view uri, const CanBusOptions& options) {
  const auto colon = uri.find(':');
  if (colon == std::string_view::npos) bad_uri(uri, "no scheme");
  const std::string_view scheme = uri.substr(0, colon);
  const std::string_view rest = uri.substr(colon + 1);
  if (rest.empty()) bad_uri(uri, "nothing after the scheme");
  if (scheme == "socketcan") {
    if (rest.find(':') != std::string_view::npos) bad_uri(uri, "interface name contains ':'");
    return std::make_unique<SocketCanBus>(std::string(rest));
  }
  if (scheme == "cannelloni") {
    const CannelloniUri c = parse_cannelloni_uri(uri);
    if (c.remote_port == 0) bad_uri(uri, "REMOTE_PORT must not be 0");
    return std::make_unique<CannelloniBus>(c.host, c.remote_port, c.local_port);
  }
  if (scheme == "inproc") {
    if (options.inproc_network == nullptr)
      bad_uri(uri, "inproc transport needs an InprocNetwork (CanBusOptions)");
    return options.inproc_network->open(std::string(rest));
  }
  if (scheme == "candump")
    return std::make_unique<CandumpReplayBus>(read_candump_file(std::string(rest)));
  bad_uri(uri, "unknown scheme '" + std::string(scheme) + "'");
}

}  // namespace drystone::hal
