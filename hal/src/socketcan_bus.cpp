#include "drystone/hal/socketcan_bus.hpp"

#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace drystone::hal {

namespace {
std::string errno_text(int error) {
  return std::string(std::strerror(error)) + " (errno " + std::to_string(error) + ")";
}
}  // namespace

SocketCanBus::SocketCanBus(const std::string& interface_name) : interface_(interface_name) {
  const std::string what = "socketcan:" + interface_name;
  if (interface_name.empty() || interface_name.size() >= IFNAMSIZ) {
    throw CanBusError(what + ": interface name must be 1.." + std::to_string(IFNAMSIZ - 1) +
                      " characters");
  }
  fd_ = ::socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
  if (fd_ < 0) {
    const int error = errno;
    std::string hint;
    if (error == EAFNOSUPPORT)
      hint = " - this kernel has no CAN support; use a cannelloni: or inproc: transport";
    throw CanBusError(what + ": socket(AF_CAN, SOCK_RAW, CAN_RAW) failed: " + errno_text(error) +
                      hint);
  }
  auto fail = [&](const std::string& call) {
    const int error = errno;
    ::close(fd_);
    fd_ = -1;
    throw CanBusError(what + ": " + call + " failed: " + errno_text(error));
  };
  ifreq ifr{};
  std::strncpy(ifr.ifr_name, interface_name.c_str(), IFNAMSIZ - 1);
  if (::ioctl(fd_, SIOCGIFINDEX, &ifr) < 0)
    fail("ioctl(SIOCGIFINDEX) for interface '" + interface_name + "'");
  const int on = 1;
  if (::setsockopt(fd_, SOL_SOCKET, SO_TIMESTAMP, &on, sizeof on) < 0)
    fail("setsockopt(SO_TIMESTAMP)");
  sockaddr_can addr{};
  addr.can_family = AF_CAN;
  addr.can_ifindex = ifr.ifr_ifindex;
  if (::bind(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) < 0) fail("bind");
}

SocketCanBus::~SocketCanBus() {
  if (fd_ >= 0) ::close(fd_);
}

IoStatus SocketCanBus::send(const CanFrame& frame) {
  if (!frame.well_formed()) {
    last_error_ = name() + ": malformed frame " + to_string(frame);
    return IoStatus::Error;
  }
  can_frame raw{};
  raw.can_id = frame.id | (frame.extended ? CAN_EFF_FLAG : 0U) | (frame.remote ? CAN_RTR_FLAG : 0U);
  raw.can_dlc = frame.length;
  std::memcpy(raw.data, frame.data.data(), frame.length);
  const ssize_t n = ::write(fd_, &raw, sizeof raw);
  if (n == static_cast<ssize_t>(sizeof raw)) return IoStatus::Ok;
  const int error = errno;
  if (n < 0 && (error == EAGAIN || error == EWOULDBLOCK || error == ENOBUFS))
    return IoStatus::WouldBlock;
  last_error_ = name() + ": write failed: " + (n < 0 ? errno_text(error) : "short write");
  return IoStatus::Error;
}

IoStatus SocketCanBus::receive(CanFrame& frame) {
  can_frame raw{};
  iovec iov{&raw, sizeof raw};
  alignas(cmsghdr) char control[CMSG_SPACE(sizeof(timeval))];
  msghdr msg{};
  msg.msg_iov = &iov;
  msg.msg_iovlen = 1;
  msg.msg_control = control;
  msg.msg_controllen = sizeof control;
  const ssize_t n = ::recvmsg(fd_, &msg, 0);
  if (n < 0) {
    const int error = errno;
    if (error == EAGAIN || error == EWOULDBLOCK || error == EINTR) return IoStatus::WouldBlock;
    last_error_ = name() + ": recvmsg failed: " + errno_text(error);
    return IoStatus::Error;
  }
  if (n != static_cast<ssize_t>(sizeof raw) || raw.can_dlc > kCanMaxDataLength) {
    last_error_ = name() + ": unexpected frame size " + std::to_string(n);
    return IoStatus::Error;
  }
  frame = CanFrame{};
  frame.extended = (raw.can_id & CAN_EFF_FLAG) != 0;
  frame.remote = (raw.can_id & CAN_RTR_FLAG) != 0;
  frame.id = raw.can_id & (frame.extended ? CAN_EFF_MASK : CAN_SFF_MASK);
  frame.length = raw.can_dlc;
  std::memcpy(frame.data.data(), raw.data, raw.can_dlc);
  for (cmsghdr* c = CMSG_FIRSTHDR(&msg); c != nullptr; c = CMSG_NXTHDR(&msg, c)) {
    if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SO_TIMESTAMP) {
      timeval tv{};
      std::memcpy(&tv, CMSG_DATA(c), sizeof tv);
      frame.timestamp = std::chrono::seconds(tv.tv_sec) + std::chrono::microseconds(tv.tv_usec);
    }
  }
  return IoStatus::Ok;
}

}  // namespace drystone::hal
