#include "drystone/hal/candump_log.hpp"

#include <cctype>
#include <cinttypes>
#include <cstdio>
#include <fstream>

namespace drystone::hal {

CandumpParseError::CandumpParseError(const std::string& source, int line,
                                     const std::string& problem)
    : std::runtime_error(source + ":" + std::to_string(line) + ": " + problem), line_(line) {}

namespace {

int hex_value(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

bool all_digits(std::string_view s) {
  if (s.empty()) return false;
  for (char c : s) {
    if (std::isdigit(static_cast<unsigned char>(c)) == 0) return false;
  }
  return true;
}

}  // namespace

bool parse_candump_line(std::string_view line, CandumpRecord& record, std::string& error) {
  while (!line.empty() && std::isspace(static_cast<unsigned char>(line.back())) != 0)
    line.remove_suffix(1);
  if (line.size() < 2 || line[0] != '(') {
    error = "expected '(' timestamp at the start of the line";
    return false;
  }
  const auto close = line.find(')');
  if (close == std::string_view::npos) {
    error = "timestamp has no closing ')'";
    return false;
  }
  const std::string_view stamp = line.substr(1, close - 1);
  const auto dot = stamp.find('.');
  const std::string_view seconds = stamp.substr(0, dot);
  const std::string_view fraction =
      dot == std::string_view::npos ? std::string_view{} : stamp.substr(dot + 1);
  if (dot == std::string_view::npos || !all_digits(seconds) || seconds.size() > 12 ||
      !all_digits(fraction) || fraction.size() > 9) {
    error = "malformed timestamp '" + std::string(stamp) + "' (expected SECONDS.FRACTION)";
    return false;
  }
  std::int64_t ns = 0;
  for (std::size_t i = 0; i < 9; ++i) ns = ns * 10 + (i < fraction.size() ? fraction[i] - '0' : 0);
  std::int64_t s = 0;
  for (char c : seconds) s = s * 10 + (c - '0');

  std::string_view rest = line.substr(close + 1);
  if (rest.empty() || rest[0] != ' ') {
    error = "expected a space after the timestamp";
    return false;
  }
  rest.remove_prefix(1);
  const auto space = rest.find(' ');
  if (space == std::string_view::npos || space == 0) {
    error = "expected 'INTERFACE ID#DATA' after the timestamp";
    return false;
  }
  const std::string_view iface = rest.substr(0, space);
  const std::string_view body = rest.substr(space + 1);
  const auto hash = body.find('#');
  if (hash == std::string_view::npos) {
    error = "frame '" + std::string(body) + "' has no '#'";
    return false;
  }
  const std::string_view id_text = body.substr(0, hash);
  std::string_view data_text = body.substr(hash + 1);
  if (id_text.size() != 3 && id_text.size() != 8) {
    error =
        "CAN id '" + std::string(id_text) + "' must have 3 (standard) or 8 (extended) hex digits";
    return false;
  }
  CanFrame frame;
  frame.extended = id_text.size() == 8;
  for (char c : id_text) {
    const int v = hex_value(c);
    if (v < 0) {
      error = "CAN id '" + std::string(id_text) + "' is not hexadecimal";
      return false;
    }
    frame.id = (frame.id << 4) | static_cast<std::uint32_t>(v);
  }
  if (frame.id > (frame.extended ? kCanExtendedIdMask : kCanStandardIdMask)) {
    error = "CAN id '" + std::string(id_text) + "' out of range";
    return false;
  }
  if (!data_text.empty() && data_text[0] == '#') {
    error = "CAN FD frames ('##') are not supported";
    return false;
  }
  if (!data_text.empty() && (data_text[0] == 'R' || data_text[0] == 'r')) {
    frame.remote = true;
    if (data_text.size() == 2 && data_text[1] >= '0' && data_text[1] <= '8') {
      frame.length = static_cast<std::uint8_t>(data_text[1] - '0');
    } else if (data_text.size() != 1) {
      error = "malformed remote frame '" + std::string(data_text) + "'";
      return false;
    }
  } else {
    if (data_text.size() % 2 != 0 || data_text.size() > 16) {
      error = "data '" + std::string(data_text) + "' must be 0..8 hex byte pairs";
      return false;
    }
    for (std::size_t i = 0; i < data_text.size(); i += 2) {
      const int hi = hex_value(data_text[i]);
      const int lo = hex_value(data_text[i + 1]);
      if (hi < 0 || lo < 0) {
        error = "data '" + std::string(data_text) + "' is not hexadecimal";
        return false;
      }
      frame.data[i / 2] = static_cast<std::uint8_t>((hi << 4) | lo);
    }
    frame.length = static_cast<std::uint8_t>(data_text.size() / 2);
  }
  record.timestamp = std::chrono::seconds(s) + std::chrono::nanoseconds(ns);
  record.interface_name = std::string(iface);
  frame.timestamp = record.timestamp;
  record.frame = frame;
  return true;
}

std::string format_candump_line(const CandumpRecord& record) {
  const std::int64_t ns = record.timestamp.count();
  const std::int64_t seconds = ns / 1'000'000'000;
  const std::int64_t micros = (ns % 1'000'000'000) / 1000;
  char stamp[48];
  std::snprintf(stamp, sizeof stamp, "(%010" PRId64 ".%06" PRId64 ") ", seconds, micros);
  return std::string(stamp) + record.interface_name + " " + to_string(record.frame);
}

std::vector<CandumpRecord> read_candump_log(std::istream& in, const std::string& source_name) {
  std::vector<CandumpRecord> records;
  std::string line;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    CandumpRecord record;
    std::string error;
    if (!parse_candump_line(line, record, error))
      throw CandumpParseError(source_name, number, error);
    records.push_back(std::move(record));
  }
  return records;
}

std::vector<CandumpRecord> read_candump_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw CandumpParseError(path, 0, "cannot open candump log");
  return read_candump_log(in, path);
}

CandumpLogWriter::CandumpLogWriter(std::ostream& out, std::string interface_name,
                                   const Clock& clock)
    : out_(out), interface_(std::move(interface_name)), clock_(clock) {}

IoStatus CandumpLogWriter::send(const CanFrame& frame) {
  if (!frame.well_formed()) {
    last_error_ = name() + ": malformed frame " + to_string(frame);
    return IoStatus::Error;
  }
  CandumpRecord record;
  record.timestamp = frame.timestamp != Time{0} ? frame.timestamp : clock_.now();
  record.interface_name = interface_;
  record.frame = frame;
  out_ << format_candump_line(record) << '\n';
  if (!out_) {
    last_error_ = name() + ": write to the log failed";
    return IoStatus::Error;
  }
  return IoStatus::Ok;
}

IoStatus CandumpLogWriter::receive(CanFrame&) {
  return IoStatus::WouldBlock;
}

CandumpReplayBus::CandumpReplayBus(std::vector<CandumpRecord> records, const Clock* clock)
    : records_(std::move(records)),
      clock_(clock),
      clock_start_(clock != nullptr ? clock->now() : Time{0}) {}

IoStatus CandumpReplayBus::send(const CanFrame&) {
  return IoStatus::Ok;
}

IoStatus CandumpReplayBus::receive(CanFrame& frame) {
  if (next_ >= records_.size()) return IoStatus::WouldBlock;
  const CandumpRecord& record = records_[next_];
  if (clock_ != nullptr &&
      clock_->now() - clock_start_ < record.timestamp - records_.front().timestamp) {
    return IoStatus::WouldBlock;
  }
  frame = record.frame;
  ++next_;
  return IoStatus::Ok;
}

IoStatus RecordingBus::send(const CanFrame& frame) {
  const IoStatus status = inner_.send(frame);
  if (status == IoStatus::Ok) (void)writer_.send(frame);
  return status;
}

IoStatus RecordingBus::receive(CanFrame& frame) {
  const IoStatus status = inner_.receive(frame);
  if (status == IoStatus::Ok) (void)writer_.send(frame);
  return status;
}

}  // namespace drystone::hal
