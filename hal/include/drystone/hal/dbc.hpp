#pragma once
/// @file dbc.hpp
/// A DBC (Vector CANdb++) database and the generic signal codec it drives.
///
/// Supported statements: VERSION, NS_, BS_, BU_, BO_, SG_ (plain signals, no multiplexing),
/// CM_ (network, BO_, SG_, BU_), BA_DEF_, BA_DEF_DEF_, BA_ (network, BO_, SG_, BU_), VAL_,
/// VAL_TABLE_. Statements the codec cannot honour (multiplexed or float signals, SIG_VALTYPE_)
/// are rejected, never silently mis-decoded. Unknown keywords are rejected too.
///
/// Bit numbering follows the DBC convention: bit b of byte k is bit k*8+b. An Intel (@1) signal's
/// start bit is its least significant bit; a Motorola (@0) signal's start bit is its most
/// significant bit (the "sawtooth" numbering of Vector tools, python-canmatrix and cantools).
///
/// Errors: a missing or malformed file throws DbcError naming the file, the line and the problem.
/// Thread-safety: a Dbc is immutable after parsing; concurrent const use is safe.

#include <cstddef>
#include <cstdint>
#include <map>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace drystone::hal {

/// Thrown for a missing or malformed DBC file. what() reads "FILE:LINE: problem".
class DbcError : public std::runtime_error {
 public:
  DbcError(std::string file, int line, const std::string& problem);
  const std::string& file() const { return file_; }
  int line() const { return line_; }

 private:
  std::string file_;
  int line_{0};
};

enum class ByteOrder { kIntel, kMotorola };

/// Result of encoding one physical value into a frame.
enum class CodecStatus {
  kOk,
  kNotFinite,    ///< NaN or infinity
  kOutOfRange,   ///< outside the signal's [minimum, maximum]
  kRawOverflow,  ///< the scaled raw value does not fit the signal's bit length
};

std::string_view to_string(CodecStatus status);

/// One signal of a message, with its scaling and its encoder/decoder.
struct SignalDef {
  std::string name;
  unsigned start_bit{0};
  unsigned length{0};  ///< bits, 1..64
  ByteOrder byte_order{ByteOrder::kIntel};
  bool is_signed{false};
  double factor{1.0};
  double offset{0.0};
  double minimum{0.0};  ///< physical; minimum == maximum == 0 means "no range given"
  double maximum{0.0};
  std::string unit;
  std::vector<std::string> receivers;
  std::string comment;
  std::map<std::int64_t, std::string> value_descriptions;
  std::map<std::string, std::string> attributes;
  int source_line{0};  ///< line of the SG_ statement, for diagnostics

  bool has_range() const { return !(minimum == 0.0 && maximum == 0.0); }
  /// True if physical is within [minimum, maximum] (always true without a range).
  bool in_range(double physical) const;

  /// Raw bits of the signal, sign-extended if signed. data must hold 8 bytes.
  std::int64_t decode_raw(std::span<const std::uint8_t, 8> data) const;
  /// raw * factor + offset.
  double decode(std::span<const std::uint8_t, 8> data) const;
  /// Writes raw bits (truncated to length) into data, leaving other bits untouched.
  void encode_raw(std::int64_t raw, std::span<std::uint8_t, 8> data) const;
  /// Scales, rounds to nearest, range-checks and writes. On failure data is unchanged.
  [[nodiscard]] CodecStatus encode(double physical, std::span<std::uint8_t, 8> data) const;

  /// Smallest / largest raw values the bit length can hold.
  std::int64_t raw_min() const;
  std::int64_t raw_max() const;
};

struct MessageDef {
  std::uint32_t id{0};  ///< 11-bit or 29-bit identifier, without the DBC's extended flag
  bool extended{false};
  std::string name;
  unsigned dlc{0};  ///< bytes, 0..8 (classic CAN)
  std::string sender;
  std::vector<SignalDef> signals;
  std::string comment;
  std::map<std::string, std::string> attributes;
  /// GenMsgCycleTime in ms (attribute value or its default); 0 = event-triggered.
  int cycle_time_ms{0};
  int source_line{0};  ///< line of the BO_ statement, for diagnostics

  /// Null if the message has no such signal.
  const SignalDef* find_signal(std::string_view signal_name) const;
  /// Throws std::out_of_range naming message and signal if missing (a configuration error).
  const SignalDef& signal(std::string_view signal_name) const;
};

/// A parsed DBC file.
class Dbc {
 public:
  /// Parses a file; throws DbcError (file missing, unreadable or malformed).
  static Dbc from_file(const std::string& path);
  /// Parses text; source_name appears in error messages in place of a file name.
  static Dbc from_string(std::string_view text, std::string source_name = "<string>");

  const std::vector<MessageDef>& messages() const { return messages_; }
  const std::vector<std::string>& nodes() const { return nodes_; }
  const std::string& version() const { return version_; }
  const std::string& source_name() const { return source_name_; }
  const std::string& comment() const { return comment_; }
  /// Network-level attribute values (BA_ without object), with BA_DEF_DEF_ defaults applied.
  const std::map<std::string, std::string>& attributes() const { return attributes_; }
  /// Network attribute as an integer; throws DbcError if absent or not an integer.
  std::int64_t integer_attribute(const std::string& attribute_name) const;

  /// Null if no message has this id.
  const MessageDef* find(std::uint32_t id, bool extended = false) const;
  const MessageDef* find(std::string_view message_name) const;
  /// Throws DbcError naming the source and the message if missing.
  const MessageDef& message(std::string_view message_name) const;

 private:
  friend class DbcParser;
  std::string source_name_;
  std::string version_;
  std::string comment_;
  std::vector<std::string> nodes_;
  std::vector<MessageDef> messages_;
  std::map<std::string, std::string> attributes_;
  std::map<std::uint64_t, std::size_t> index_by_key_;  // (extended << 32 | id) -> messages_ index
};

/// Path of the project's heap.dbc in the source tree (compiled in; override via configuration).
std::string default_heap_dbc_path();

}  // namespace drystone::hal
