#include "drystone/hal/cannelloni_bus.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>

namespace drystone::hal {

namespace {

constexpr std::uint32_t kEffFlag = 0x80000000U;
constexpr std::uint32_t kRtrFlag = 0x40000000U;
constexpr std::uint32_t kErrFlag = 0x20000000U;
constexpr std::uint8_t kFdLengthFlag = 0x80;
constexpr std::size_t kMaxDatagram = 65536;

std::string errno_text(int error) {
  return std::string(std::strerror(error)) + " (errno " + std::to_string(error) + ")";
}

}  // namespace

void encode_cannelloni_datagram(std::uint8_t seq_no, std::span<const CanFrame> frames,
                                std::vector<std::uint8_t>& datagram) {
  const std::size_t count = std::min(frames.size(), kCannelloniMaxFramesPerDatagram);
  datagram.push_back(kCannelloniVersion);
  datagram.push_back(kCannelloniOpData);
  datagram.push_back(seq_no);
  datagram.push_back(static_cast<std::uint8_t>(count >> 8));
  datagram.push_back(static_cast<std::uint8_t>(count));
  for (std::size_t i = 0; i < count; ++i) {
    const CanFrame& f = frames[i];
    std::uint32_t can_id = f.id & (f.extended ? kCanExtendedIdMask : kCanStandardIdMask);
    if (f.extended) can_id |= kEffFlag;
    if (f.remote) can_id |= kRtrFlag;
    for (int shift = 24; shift >= 0; shift -= 8)
      datagram.push_back(static_cast<std::uint8_t>(can_id >> shift));
    const std::uint8_t len = std::min<std::uint8_t>(f.length, kCanMaxDataLength);
    datagram.push_back(len);
    if (!f.remote) datagram.insert(datagram.end(), f.data.begin(), f.data.begin() + len);
  }
}

CannelloniDecodeResult decode_cannelloni_datagram(std::span<const std::uint8_t> d,
                                                  std::vector<CanFrame>& frames) {
  CannelloniDecodeResult result;
  auto fail = [&](std::size_t offset, const std::string& why) {
    result.ok = false;
    result.error = "malformed cannelloni datagram (" + std::to_string(d.size()) +
                   " bytes) at byte " + std::to_string(offset) + ": " + why;
    return result;
  };
  if (d.size() < kCannelloniHeaderSize) return fail(0, "shorter than the 5-byte header");
  if (d[0] != kCannelloniVersion)
    return fail(0, "version " + std::to_string(d[0]) + ", expected 2");
  if (d[1] != kCannelloniOpData)
    return fail(1, "op_code " + std::to_string(d[1]) + " is not DATA (0)");
  result.seq_no = d[2];
  const std::size_t count = (std::size_t{d[3]} << 8) | d[4];
  std::vector<CanFrame> decoded;
  decoded.reserve(count);
  std::size_t pos = kCannelloniHeaderSize;
  for (std::size_t i = 0; i < count; ++i) {
    // Every length check happens before the read it guards.
    if (d.size() - pos < 5) return fail(pos, "frame " + std::to_string(i) + " header truncated");
    const std::uint32_t can_id = (std::uint32_t{d[pos]} << 24) | (std::uint32_t{d[pos + 1]} << 16) |
                                 (std::uint32_t{d[pos + 2]} << 8) | d[pos + 3];
    const std::uint8_t len = d[pos + 4];
    if ((len & kFdLengthFlag) != 0) return fail(pos + 4, "CAN FD frame (classic CAN only)");
    if (len > kCanMaxDataLength) return fail(pos + 4, "length " + std::to_string(len) + " > 8");
    if ((can_id & kErrFlag) != 0) return fail(pos, "error frame");
    pos += 5;
    CanFrame f;
    f.extended = (can_id & kEffFlag) != 0;
    f.remote = (can_id & kRtrFlag) != 0;
    f.id = can_id & (f.extended ? kCanExtendedIdMask : kCanStandardIdMask);
    if (!f.extended && (can_id & kCanExtendedIdMask) > kCanStandardIdMask) {
      return fail(pos - 5, "standard id with bits above 11");
    }
    f.length = len;
    if (!f.remote) {
      if (d.size() - pos < len) return fail(pos, "frame " + std::to_string(i) + " data truncated");
      std::memcpy(f.data.data(), d.data() + pos, len);
      pos += len;
    }
    decoded.push_back(f);
  }
  if (pos != d.size())
    return fail(pos, std::to_string(d.size() - pos) + " trailing bytes after " +
                         std::to_string(count) + " frames");
  frames.insert(frames.end(), decoded.begin(), decoded.end());
  result.ok = true;
  return result;
}

CannelloniBus::CannelloniBus(const std::string& remote_host, std::uint16_t remote_port,
                             std::uint16_t local_port)
    : remote_host_(remote_host), remote_port_(remote_port), rx_buffer_(kMaxDatagram) {
  const std::string what = "cannelloni:" + remote_host + ":" + std::to_string(remote_port) + ":" +
                           std::to_string(local_port);
  addrinfo hints{};
  hints.ai_family = AF_INET;
  hints.ai_socktype = SOCK_DGRAM;
  addrinfo* found = nullptr;
  const int gai = getaddrinfo(remote_host.c_str(), nullptr, &hints, &found);
  if (gai != 0 || found == nullptr) {
    throw CanBusError(what + ": cannot resolve host '" + remote_host + "': " + gai_strerror(gai));
  }
  sockaddr_in remote{};
  std::memcpy(&remote, found->ai_addr, sizeof remote);
  freeaddrinfo(found);
  remote.sin_port = htons(remote_port);
  remote_address_.resize(sizeof remote);
  std::memcpy(remote_address_.data(), &remote, sizeof remote);

  fd_ = ::socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (fd_ < 0)
    throw CanBusError(what + ": socket(AF_INET, SOCK_DGRAM) failed: " + errno_text(errno));
  sockaddr_in local{};
  local.sin_family = AF_INET;
  local.sin_port = htons(local_port);
  // A loopback peer means a local test or simulator: never listen on other interfaces then.
  const bool loopback = (ntohl(remote.sin_addr.s_addr) >> 24) == 127;
  local.sin_addr.s_addr = htonl(loopback ? INADDR_LOOPBACK : INADDR_ANY);
  if (::bind(fd_, reinterpret_cast<const sockaddr*>(&local), sizeof local) != 0) {
    const int error = errno;
    ::close(fd_);
    fd_ = -1;
    throw CanBusError(what + ": bind to local port " + std::to_string(local_port) +
                      " failed: " + errno_text(error));
  }
  socklen_t len = sizeof local;
  ::getsockname(fd_, reinterpret_cast<sockaddr*>(&local), &len);
  local_port_ = ntohs(local.sin_port);
}

CannelloniBus::~CannelloniBus() {
  if (fd_ >= 0) ::close(fd_);
}

std::string CannelloniBus::name() const {
  return "cannelloni:" + remote_host_ + ":" + std::to_string(remote_port_) + ":" +
         std::to_string(local_port_);
}

IoStatus CannelloniBus::send(const CanFrame& frame) {
  if (!frame.well_formed()) {
    last_error_ = name() + ": malformed frame " + to_string(frame);
    return IoStatus::Error;
  }
  tx_buffer_.clear();
  encode_cannelloni_datagram(seq_no_, std::span<const CanFrame>(&frame, 1), tx_buffer_);
  const ssize_t sent = ::sendto(fd_, tx_buffer_.data(), tx_buffer_.size(), 0,
                                reinterpret_cast<const sockaddr*>(remote_address_.data()),
                                static_cast<socklen_t>(remote_address_.size()));
  if (sent < 0) {
    const int error = errno;
    if (error == EAGAIN || error == EWOULDBLOCK || error == ENOBUFS) return IoStatus::WouldBlock;
    // Nobody listening on a loopback peer yet is not a transport failure: the frame is lost,
    // exactly as on a bus without receivers.
    if (error == ECONNREFUSED) {
      ++seq_no_;
      return IoStatus::Ok;
    }
    last_error_ = name() + ": sendto failed: " + errno_text(error);
    return IoStatus::Error;
  }
  ++seq_no_;
  return IoStatus::Ok;
}

IoStatus CannelloniBus::receive(CanFrame& frame) {
  while (pending_.empty()) {
    const ssize_t n = ::recv(fd_, rx_buffer_.data(), rx_buffer_.size(), 0);
    if (n < 0) {
      const int error = errno;
      if (error == EAGAIN || error == EWOULDBLOCK) return IoStatus::WouldBlock;
      if (error == ECONNREFUSED || error == EINTR) continue;
      last_error_ = name() + ": recv failed: " + errno_text(error);
      return IoStatus::Error;
    }
    std::vector<CanFrame> frames;
    const auto result = decode_cannelloni_datagram(
        std::span<const std::uint8_t>(rx_buffer_.data(), static_cast<std::size_t>(n)), frames);
    if (!result.ok) {
      ++malformed_datagrams_;
      last_error_ = name() + ": " + result.error;
      continue;
    }
    const Time stamp =
        std::chrono::duration_cast<Time>(std::chrono::steady_clock::now().time_since_epoch());
    for (auto& f : frames) {
      f.timestamp = stamp;
      pending_.push_back(f);
    }
  }
  frame = pending_.front();
  pending_.pop_front();
  return IoStatus::Ok;
}

}  // namespace drystone::hal
