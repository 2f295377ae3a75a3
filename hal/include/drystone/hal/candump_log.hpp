#pragma once
/// @file candump_log.hpp
/// can-utils `candump -L` log format, for recording and replay:
///   (1436509052.249713) can0 123#DEADBEEF
/// Standard ids have 3 hex digits, extended ids 8; `R` after '#' marks a remote frame; up to 8
/// data bytes as hex pairs. CAN FD lines (`##`) are rejected (classic CAN only).

#include <cstdint>
#include <deque>
#include <istream>
#include <memory>
#include <ostream>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "drystone/hal/can_bus.hpp"
#include "drystone/hal/time.hpp"

namespace drystone::hal {

/// Thrown for a malformed log; what() reads "SOURCE:LINE: problem".
class CandumpParseError : public std::runtime_error {
 public:
  CandumpParseError(const std::string& source, int line, const std::string& problem);
  int line() const { return line_; }

 private:
  int line_{0};
};

struct CandumpRecord {
  Time timestamp{0};  ///< as written in the log (ns since the Unix epoch for real logs)
  std::string interface_name;
  CanFrame frame;  ///< frame.timestamp == timestamp
};

/// Parses one line. Returns false and sets `error` if the line is malformed.
bool parse_candump_line(std::string_view line, CandumpRecord& record, std::string& error);
/// Formats one record (no newline).
std::string format_candump_line(const CandumpRecord& record);

/// Reads a whole log; throws CandumpParseError naming source and line on the first bad line.
/// Empty lines are skipped.
std::vector<CandumpRecord> read_candump_log(std::istream& in, const std::string& source_name);
std::vector<CandumpRecord> read_candump_file(const std::string& path);

/// A CanBus that writes every sent frame as a log line (recording). receive() is WouldBlock.
/// Timestamps: the frame's timestamp if non-zero, else the injected clock's now().
class CandumpLogWriter final : public CanBus {
 public:
  CandumpLogWriter(std::ostream& out, std::string interface_name, const Clock& clock);
  [[nodiscard]] IoStatus send(const CanFrame& frame) override;
  [[nodiscard]] IoStatus receive(CanFrame& frame) override;
  std::string last_error() const override { return last_error_; }
  std::string name() const override { return "candump-writer:" + interface_; }

 private:
  std::ostream& out_;
  std::string interface_;
  const Clock& clock_;
  std::string last_error_;
};

/// A CanBus that replays log records in order through receive(); send() is accepted and dropped.
/// With a clock, a record is released once clock.now() - start >= record time - first record time
/// (start = the clock's time at construction); without one, records come as fast as they are read.
class CandumpReplayBus final : public CanBus {
 public:
  explicit CandumpReplayBus(std::vector<CandumpRecord> records, const Clock* clock = nullptr);
  [[nodiscard]] IoStatus send(const CanFrame& frame) override;
  [[nodiscard]] IoStatus receive(CanFrame& frame) override;
  std::string last_error() const override { return {}; }
  std::string name() const override { return "candump-replay"; }
  bool finished() const { return next_ >= records_.size(); }

 private:
  std::vector<CandumpRecord> records_;
  const Clock* clock_{nullptr};
  Time clock_start_{0};
  std::size_t next_{0};
};

/// Wraps a bus and records every frame it sends and receives to `writer` (tee).
class RecordingBus final : public CanBus {
 public:
  RecordingBus(CanBus& inner, CandumpLogWriter& writer) : inner_(inner), writer_(writer) {}
  [[nodiscard]] IoStatus send(const CanFrame& frame) override;
  [[nodiscard]] IoStatus receive(CanFrame& frame) override;
  std::string last_error() const override { return inner_.last_error(); }
  std::string name() const override { return "recording:" + inner_.name(); }
  int native_handle() const override { return inner_.native_handle(); }

 private:
  CanBus& inner_;
  CandumpLogWriter& writer_;
};

}  // namespace drystone::hal
