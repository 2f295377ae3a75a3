#include "drystone/hal/dbc.hpp"

#include <algorithm>
#include <bit>
#include <cctype>
#include <charconv>
#include <cmath>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>

namespace drystone::hal {

DbcError::DbcError(std::string file, int line, const std::string& problem)
    : std::runtime_error(file + ":" + std::to_string(line) + ": " + problem),
      file_(std::move(file)),
      line_(line) {}

std::string_view to_string(CodecStatus status) {
  switch (status) {
    case CodecStatus::kOk:
      return "ok";
    case CodecStatus::kNotFinite:
      return "not finite";
    case CodecStatus::kOutOfRange:
      return "out of range";
    case CodecStatus::kRawOverflow:
      return "raw overflow";
  }
  return "unknown";
}

// ---- signal codec
// --------------------------------------------------------------------------------- A classic frame
// is at most 64 bits, so a whole-frame 64-bit load followed by one shift and mask replaces a
// bit-by-bit walk: Intel signals are contiguous in the little-endian load, Motorola signals in the
// big-endian load.
namespace {

std::uint64_t mask_of(unsigned length) {
  return length >= 64 ? ~std::uint64_t{0} : (std::uint64_t{1} << length) - 1;
}

std::uint64_t load_le(std::span<const std::uint8_t, 8> d) {
  std::uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | d[static_cast<std::size_t>(i)];
  return v;
}
std::uint64_t load_be(std::span<const std::uint8_t, 8> d) {
  std::uint64_t v = 0;
  for (std::size_t i = 0; i < 8; ++i) v = (v << 8) | d[i];
  return v;
}
void store_le(std::uint64_t v, std::span<std::uint8_t, 8> d) {
  for (std::size_t i = 0; i < 8; ++i) d[i] = static_cast<std::uint8_t>(v >> (8 * i));
}
void store_be(std::uint64_t v, std::span<std::uint8_t, 8> d) {
  for (std::size_t i = 0; i < 8; ++i) d[i] = static_cast<std::uint8_t>(v >> (8 * (7 - i)));
}

// Index of the Motorola start bit (MSB) when bits are counted from the MSB of byte 0.
unsigned motorola_msb_index(unsigned start_bit) {
  return (start_bit / 8) * 8 + (7 - start_bit % 8);
}

// Bit position of the signal's LSB inside the 64-bit load for its byte order.
unsigned load_shift(const SignalDef& s) {
  if (s.byte_order == ByteOrder::kIntel) return s.start_bit;
  return 64 - motorola_msb_index(s.start_bit) - s.length;
}

// Highest bit (exclusive, in DBC byte terms) the signal touches, to check it fits the DLC.
unsigned bits_needed(const SignalDef& s) {
  if (s.byte_order == ByteOrder::kIntel) return s.start_bit + s.length;
  return motorola_msb_index(s.start_bit) + s.length;
}

// Quantisation noise of raw*factor must not turn a boundary value into a range error.
double range_tolerance(const SignalDef& s) {
  return std::abs(s.factor) * 1e-3;
}

}  // namespace

bool SignalDef::in_range(double physical) const {
  if (!has_range()) return true;
  const double tol = range_tolerance(*this);
  return physical >= minimum - tol && physical <= maximum + tol;
}

std::int64_t SignalDef::raw_min() const {
  if (!is_signed) return 0;
  return length >= 64 ? std::numeric_limits<std::int64_t>::min()
                      : -(std::int64_t{1} << (length - 1));
}

std::int64_t SignalDef::raw_max() const {
  if (is_signed) {
    return length >= 64 ? std::numeric_limits<std::int64_t>::max()
                        : (std::int64_t{1} << (length - 1)) - 1;
  }
  return length >= 63 ? std::numeric_limits<std::int64_t>::max()
                      : static_cast<std::int64_t>(mask_of(length));
}

std::int64_t SignalDef::decode_raw(std::span<const std::uint8_t, 8> data) const {
  const std::uint64_t word = byte_order == ByteOrder::kIntel ? load_le(data) : load_be(data);
  const std::uint64_t mask = mask_of(length);
  std::uint64_t bits = (word >> load_shift(*this)) & mask;
  if (is_signed && length < 64 && ((bits >> (length - 1)) & 1U) != 0) bits |= ~mask;
  return static_cast<std::int64_t>(bits);
}

double SignalDef::decode(std::span<const std::uint8_t, 8> data) const {
  return static_cast<double>(decode_raw(data)) * factor + offset;
}

void SignalDef::encode_raw(std::int64_t raw, std::span<std::uint8_t, 8> data) const {
  const bool intel = byte_order == ByteOrder::kIntel;
  std::uint64_t word = intel ? load_le(data) : load_be(data);
  const unsigned shift = load_shift(*this);
  const std::uint64_t mask = mask_of(length);
  word = (word & ~(mask << shift)) | ((static_cast<std::uint64_t>(raw) & mask) << shift);
  intel ? store_le(word, data) : store_be(word, data);
}

CodecStatus SignalDef::encode(double physical, std::span<std::uint8_t, 8> data) const {
  if (!std::isfinite(physical)) return CodecStatus::kNotFinite;
  const double scaled = std::round((physical - offset) / factor);
  if (scaled < static_cast<double>(raw_min()) || scaled > static_cast<double>(raw_max())) {
    return CodecStatus::kRawOverflow;
  }
  const auto raw = static_cast<std::int64_t>(scaled);
  if (!in_range(static_cast<double>(raw) * factor + offset)) return CodecStatus::kOutOfRange;
  encode_raw(raw, data);
  return CodecStatus::kOk;
}

const SignalDef* MessageDef::find_signal(std::string_view signal_name) const {
  for (const auto& s : signals) {
    if (s.name == signal_name) return &s;
  }
  return nullptr;
}

const SignalDef& MessageDef::signal(std::string_view signal_name) const {
  if (const auto* s = find_signal(signal_name)) return *s;
  throw std::out_of_range("DBC message " + name + " has no signal " + std::string(signal_name));
}

// ---- parser
// ---------------------------------------------------------------------------------------
namespace {

enum class TokenKind { kIdent, kNumber, kString, kPunct, kEnd };

struct Token {
  TokenKind kind{TokenKind::kEnd};
  std::string text;
  int line{0};
  int column{0};  // 1-based column of the first character
};

std::vector<Token> tokenize(std::string_view text, const std::string& source) {
  std::vector<Token> tokens;
  int line = 1;
  int column = 1;
  std::size_t i = 0;
  auto advance = [&](std::size_t n) {
    for (std::size_t k = 0; k < n && i < text.size(); ++k, ++i) {
      if (text[i] == '\n') {
        ++line;
        column = 1;
      } else {
        ++column;
      }
    }
  };
  auto is_ident_char = [](char c) {
    return std::isalnum(static_cast<unsigned char>(c)) != 0 || c == '_';
  };
  while (i < text.size()) {
    const char c = text[i];
    if (std::isspace(static_cast<unsigned char>(c)) != 0) {
      advance(1);
      continue;
    }
    if (c == '/' && i + 1 < text.size() && text[i + 1] == '/') {  // comment line
      while (i < text.size() && text[i] != '\n') advance(1);
      continue;
    }
    Token tok;
    tok.line = line;
    tok.column = column;
    if (c == '"') {
      tok.kind = TokenKind::kString;
      advance(1);
      bool closed = false;
      while (i < text.size()) {
        if (text[i] == '\\' && i + 1 < text.size()) {
          tok.text += text[i + 1];
          advance(2);
          continue;
        }
        if (text[i] == '"') {
          closed = true;
          advance(1);
          break;
        }
        tok.text += text[i];
        advance(1);
      }
      if (!closed) throw DbcError(source, tok.line, "unterminated string");
    } else if (std::isdigit(static_cast<unsigned char>(c)) != 0 ||
               ((c == '-' || c == '+' || c == '.') && i + 1 < text.size() &&
                (std::isdigit(static_cast<unsigned char>(text[i + 1])) != 0 ||
                 text[i + 1] == '.'))) {
      tok.kind = TokenKind::kNumber;
      std::size_t j = i + 1;
      while (j < text.size()) {
        const char d = text[j];
        const bool exponent_sign =
            (d == '-' || d == '+') && (text[j - 1] == 'e' || text[j - 1] == 'E');
        if (std::isdigit(static_cast<unsigned char>(d)) != 0 || d == '.' || d == 'e' || d == 'E' ||
            exponent_sign) {
          ++j;
        } else {
          break;
        }
      }
      tok.text = std::string(text.substr(i, j - i));
      advance(j - i);
    } else if (is_ident_char(c)) {
      tok.kind = TokenKind::kIdent;
      std::size_t j = i;
      while (j < text.size() && is_ident_char(text[j])) ++j;
      tok.text = std::string(text.substr(i, j - i));
      advance(j - i);
    } else if (std::string_view(":;|@()[],+-").find(c) != std::string_view::npos) {
      tok.kind = TokenKind::kPunct;
      tok.text = std::string(1, c);
      advance(1);
    } else {
      throw DbcError(source, line, std::string("unexpected character '") + c + "'");
    }
    tokens.push_back(std::move(tok));
  }
  Token end;
  end.kind = TokenKind::kEnd;
  end.line = line;
  tokens.push_back(end);
  return tokens;
}

struct AttributeDefinition {
  std::string object_type;  // "", "BO_", "SG_", "BU_", "EV_"
  std::string value_type;   // INT, HEX, FLOAT, STRING, ENUM
  std::vector<std::string> enum_values;
  std::optional<std::string> default_value;
  int line{0};
};

}  // namespace

class DbcParser {
 public:
  DbcParser(std::string_view text, std::string source)
      : source_(std::move(source)), tokens_(tokenize(text, source_)) {}

  Dbc parse() {
    db_.source_name_ = source_;
    while (peek().kind != TokenKind::kEnd) statement();
    finish();
    return std::move(db_);
  }

 private:
  const Token& peek(std::size_t ahead = 0) const {
    return tokens_[std::min(pos_ + ahead, tokens_.size() - 1)];
  }
  const Token& next() {
    const Token& t = tokens_[pos_];
    if (pos_ + 1 < tokens_.size()) ++pos_;
    return t;
  }
  [[noreturn]] void fail(const Token& at, const std::string& problem) const {
    throw DbcError(source_, at.line, problem);
  }
  [[noreturn]] void fail(int line, const std::string& problem) const {
    throw DbcError(source_, line, problem);
  }
  static std::string describe(const Token& t) {
    if (t.kind == TokenKind::kEnd) return "end of file";
    if (t.kind == TokenKind::kString) return "string \"" + t.text + "\"";
    return "'" + t.text + "'";
  }
  void expect_punct(const char* p, const char* context) {
    const Token& t = next();
    if (t.kind != TokenKind::kPunct || t.text != p) {
      fail(t, std::string("expected '") + p + "' in " + context + ", found " + describe(t));
    }
  }
  std::string expect_ident(const char* what) {
    const Token& t = next();
    if (t.kind != TokenKind::kIdent)
      fail(t, std::string("expected ") + what + ", found " + describe(t));
    return t.text;
  }
  std::string expect_string(const char* what) {
    const Token& t = next();
    if (t.kind != TokenKind::kString)
      fail(t, std::string("expected ") + what + ", found " + describe(t));
    return t.text;
  }
  double expect_double(const char* what) {
    const Token& t = next();
    if (t.kind != TokenKind::kNumber)
      fail(t, std::string("expected ") + what + ", found " + describe(t));
    try {
      std::size_t used = 0;
      const double v = std::stod(t.text, &used);
      if (used != t.text.size()) throw std::invalid_argument(t.text);
      return v;
    } catch (const std::exception&) {
      fail(t, std::string("malformed number '") + t.text + "' for " + what);
    }
  }
  std::int64_t expect_integer(const char* what) {
    const Token& t = next();
    std::int64_t v = 0;
    const char* begin = t.text.data();
    if (!t.text.empty() && t.text[0] == '+') ++begin;
    const auto [ptr, ec] = std::from_chars(begin, t.text.data() + t.text.size(), v);
    if (t.kind != TokenKind::kNumber || ec != std::errc{} || ptr != t.text.data() + t.text.size()) {
      fail(t, std::string("expected integer ") + what + ", found " + describe(t));
    }
    return v;
  }
  void skip_to_semicolon(const Token& start) {
    while (true) {
      const Token& t = next();
      if (t.kind == TokenKind::kEnd)
        fail(start, "statement " + start.text + " has no terminating ';'");
      if (t.kind == TokenKind::kPunct && t.text == ";") return;
    }
  }

  void statement() {
    const Token& kw = next();
    if (kw.kind != TokenKind::kIdent) fail(kw, "expected a DBC keyword, found " + describe(kw));
    const std::string& k = kw.text;
    if (k == "VERSION") {
      db_.version_ = expect_string("version string");
    } else if (k == "NS_") {
      ns_block(kw);
    } else if (k == "BS_") {
      expect_punct(":", "BS_");
      while (peek().kind != TokenKind::kEnd && peek().line == kw.line) next();  // baud rate, unused
    } else if (k == "BU_") {
      expect_punct(":", "BU_");
      while (peek().kind == TokenKind::kIdent && peek().line == kw.line)
        db_.nodes_.push_back(next().text);
    } else if (k == "BO_") {
      message(kw);
    } else if (k == "SG_") {
      signal(kw);
    } else if (k == "CM_") {
      comment(kw);
    } else if (k == "BA_DEF_") {
      attribute_definition(kw);
    } else if (k == "BA_DEF_DEF_") {
      attribute_default(kw);
    } else if (k == "BA_") {
      attribute_value(kw);
    } else if (k == "VAL_") {
      value_descriptions(kw);
    } else if (k == "SIG_VALTYPE_") {
      fail(kw, "float signals (SIG_VALTYPE_) are not supported by the drystone codec");
    } else if (k == "VAL_TABLE_" || k == "BO_TX_BU_" || k == "EV_" || k == "ENVVAR_DATA_" ||
               k == "SIG_GROUP_" || k == "BA_DEF_REL_" || k == "BA_REL_" ||
               k == "BA_DEF_DEF_REL_" || k == "SGTYPE_" || k == "SIG_TYPE_REF_" ||
               k == "SG_MUL_VAL_") {
      if (k == "SG_MUL_VAL_") fail(kw, "extended multiplexing (SG_MUL_VAL_) is not supported");
      skip_to_semicolon(kw);  // carries nothing the codec needs
    } else {
      fail(kw, "unknown DBC keyword '" + k + "'");
    }
  }

  void ns_block(const Token& kw) {
    expect_punct(":", "NS_");
    // The new-symbols list is the indented lines after NS_; it ends at the first unindented token.
    while (peek().kind != TokenKind::kEnd && (peek().line == kw.line || peek().column > 1)) next();
  }

  void message(const Token& kw) {
    MessageDef m;
    m.source_line = kw.line;
    const std::int64_t raw_id = expect_integer("message id");
    if (raw_id < 0 || raw_id > 0xFFFFFFFFLL)
      fail(kw, "message id out of range: " + std::to_string(raw_id));
    m.extended = (raw_id & 0x80000000LL) != 0;
    m.id = static_cast<std::uint32_t>(raw_id & 0x1FFFFFFFLL);
    if (!m.extended && m.id > 0x7FF) {
      fail(kw, "standard message id " + std::to_string(m.id) + " exceeds 11 bits");
    }
    m.name = expect_ident("message name");
    expect_punct(":", "BO_");
    const std::int64_t dlc = expect_integer("message DLC");
    if (peek().kind == TokenKind::kIdent && peek().line == kw.line) m.sender = next().text;
    if (m.name == "VECTOR__INDEPENDENT_SIG_MSG") {  // Vector's pseudo message for orphan signals
      skip_orphan_signals_ = true;
      return;
    }
    skip_orphan_signals_ = false;
    if (dlc < 0 || dlc > 8)
      fail(kw, "message " + m.name + ": DLC " + std::to_string(dlc) + " is not 0..8 (classic CAN)");
    m.dlc = static_cast<unsigned>(dlc);
    db_.messages_.push_back(std::move(m));
    current_message_ = db_.messages_.size() - 1;
  }

  void signal(const Token& kw) {
    if (skip_orphan_signals_) {
      while (peek().kind != TokenKind::kEnd && peek().line == kw.line) next();
      return;
    }
    if (!current_message_) fail(kw, "SG_ outside of a BO_ message");
    SignalDef s;
    s.source_line = kw.line;
    s.name = expect_ident("signal name");
    if (peek().kind == TokenKind::kIdent) {
      fail(kw,
           "signal " + s.name + ": multiplexed signals ('" + peek().text + "') are not supported");
    }
    expect_punct(":", "SG_");
    const std::int64_t start = expect_integer("start bit");
    expect_punct("|", "SG_ bit layout");
    const std::int64_t length = expect_integer("bit length");
    expect_punct("@", "SG_ bit layout");
    const std::int64_t order = expect_integer("byte order (0 Motorola, 1 Intel)");
    const Token& sign = next();
    if (sign.kind != TokenKind::kPunct || (sign.text != "+" && sign.text != "-")) {
      fail(sign,
           "signal " + s.name + ": expected '+' or '-' for signedness, found " + describe(sign));
    }
    if (order != 0 && order != 1) fail(kw, "signal " + s.name + ": byte order must be 0 or 1");
    if (start < 0 || start > 63)
      fail(kw, "signal " + s.name + ": start bit " + std::to_string(start) + " is not 0..63");
    if (length < 1 || length > 64)
      fail(kw, "signal " + s.name + ": length " + std::to_string(length) + " is not 1..64");
    s.start_bit = static_cast<unsigned>(start);
    s.length = static_cast<unsigned>(length);
    s.byte_order = order == 1 ? ByteOrder::kIntel : ByteOrder::kMotorola;
    s.is_signed = sign.text == "-";
    expect_punct("(", "SG_ scaling");
    s.factor = expect_double("factor");
    expect_punct(",", "SG_ scaling");
    s.offset = expect_double("offset");
    expect_punct(")", "SG_ scaling");
    expect_punct("[", "SG_ range");
    s.minimum = expect_double("minimum");
    expect_punct("|", "SG_ range");
    s.maximum = expect_double("maximum");
    expect_punct("]", "SG_ range");
    s.unit = expect_string("unit");
    while (peek().kind != TokenKind::kEnd && peek().line == kw.line) {
      const Token& t = next();
      if (t.kind == TokenKind::kIdent)
        s.receivers.push_back(t.text);
      else if (t.kind != TokenKind::kPunct || t.text != ",")
        fail(t, "signal " + s.name + ": malformed receiver list at " + describe(t));
    }
    if (s.factor == 0.0) fail(kw, "signal " + s.name + ": factor must not be 0");
    if (s.minimum > s.maximum) fail(kw, "signal " + s.name + ": minimum > maximum");
    db_.messages_[*current_message_].signals.push_back(std::move(s));
  }

  MessageDef& message_by_id(const Token& at, std::int64_t raw_id) {
    const bool extended = (raw_id & 0x80000000LL) != 0;
    const auto id = static_cast<std::uint32_t>(raw_id & 0x1FFFFFFFLL);
    for (auto& m : db_.messages_) {
      if (m.id == id && m.extended == extended) return m;
    }
    fail(at, "reference to undefined message id " + std::to_string(raw_id));
  }
  SignalDef& signal_by_name(const Token& at, MessageDef& m, const std::string& name) {
    for (auto& s : m.signals) {
      if (s.name == name) return s;
    }
    fail(at, "reference to undefined signal " + name + " in message " + m.name);
  }

  void comment(const Token& kw) {
    if (peek().kind == TokenKind::kString) {
      db_.comment_ = next().text;
    } else {
      const std::string object = expect_ident("comment object (BO_, SG_, BU_, EV_) or string");
      if (object == "BO_") {
        const std::int64_t id = expect_integer("message id");
        message_by_id(kw, id).comment = expect_string("comment text");
      } else if (object == "SG_") {
        const std::int64_t id = expect_integer("message id");
        const std::string sig = expect_ident("signal name");
        signal_by_name(kw, message_by_id(kw, id), sig).comment = expect_string("comment text");
      } else if (object == "BU_" || object == "EV_") {
        expect_ident("node or variable name");
        expect_string("comment text");
      } else {
        fail(kw, "unknown comment object '" + object + "'");
      }
    }
    expect_punct(";", "CM_");
  }

  void attribute_definition(const Token& kw) {
    AttributeDefinition def;
    def.line = kw.line;
    if (peek().kind == TokenKind::kIdent) def.object_type = next().text;
    if (!def.object_type.empty() && def.object_type != "BO_" && def.object_type != "SG_" &&
        def.object_type != "BU_" && def.object_type != "EV_") {
      fail(kw, "unknown attribute object type '" + def.object_type + "'");
    }
    const std::string name = expect_string("attribute name");
    def.value_type = expect_ident("attribute type");
    if (def.value_type == "ENUM") {
      while (peek().kind == TokenKind::kString) {
        def.enum_values.push_back(next().text);
        if (peek().kind == TokenKind::kPunct && peek().text == ",") next();
      }
    } else if (def.value_type != "INT" && def.value_type != "HEX" && def.value_type != "FLOAT" &&
               def.value_type != "STRING") {
      fail(kw, "attribute " + name + ": unknown type '" + def.value_type + "'");
    }
    skip_to_semicolon(kw);  // INT/HEX/FLOAT bounds are informative only
    attribute_definitions_[name] = std::move(def);
  }

  std::string attribute_literal(const Token& kw, const std::string& name) {
    const Token& t = next();
    if (t.kind != TokenKind::kNumber && t.kind != TokenKind::kString) {
      fail(t, "attribute " + name + ": expected a value, found " + describe(t));
    }
    return t.text;
  }

  AttributeDefinition& definition(const Token& kw, const std::string& name) {
    auto it = attribute_definitions_.find(name);
    if (it == attribute_definitions_.end()) fail(kw, "attribute " + name + " used without BA_DEF_");
    return it->second;
  }

  void attribute_default(const Token& kw) {
    const std::string name = expect_string("attribute name");
    definition(kw, name).default_value = attribute_literal(kw, name);
    expect_punct(";", "BA_DEF_DEF_");
  }

  void attribute_value(const Token& kw) {
    const std::string name = expect_string("attribute name");
    const AttributeDefinition& def = definition(kw, name);
    std::map<std::string, std::string>* target = &db_.attributes_;
    std::string object;
    if (peek().kind == TokenKind::kIdent) object = next().text;
    if (object != def.object_type) {
      fail(kw, "attribute " + name + " is defined for '" + def.object_type + "' but set on '" +
                   object + "'");
    }
    std::map<std::string, std::string> sink;
    if (object == "BO_") {
      target = &message_by_id(kw, expect_integer("message id")).attributes;
    } else if (object == "SG_") {
      MessageDef& m = message_by_id(kw, expect_integer("message id"));
      target = &signal_by_name(kw, m, expect_ident("signal name")).attributes;
    } else if (object == "BU_" || object == "EV_") {
      expect_ident("node or variable name");
      target = &sink;
    }
    (*target)[name] = attribute_literal(kw, name);
    expect_punct(";", "BA_");
  }

  void value_descriptions(const Token& kw) {
    if (peek().kind != TokenKind::kNumber) {  // environment-variable value table: not ours
      skip_to_semicolon(kw);
      return;
    }
    MessageDef& m = message_by_id(kw, expect_integer("message id"));
    SignalDef& s = signal_by_name(kw, m, expect_ident("signal name"));
    while (!(peek().kind == TokenKind::kPunct && peek().text == ";")) {
      const std::int64_t value = expect_integer("value");
      s.value_descriptions[value] = expect_string("value description");
    }
    expect_punct(";", "VAL_");
  }

  // Applies attribute defaults and checks what the codec relies on.
  void finish() {
    std::set<std::string> names;
    const std::set<std::string> nodes(db_.nodes_.begin(), db_.nodes_.end());
    for (std::size_t i = 0; i < db_.messages_.size(); ++i) {
      MessageDef& m = db_.messages_[i];
      if (!names.insert(m.name).second) fail(m.source_line, "duplicate message name " + m.name);
      const std::uint64_t key = (std::uint64_t{m.extended} << 32) | m.id;
      if (!db_.index_by_key_.emplace(key, i).second) {
        fail(m.source_line, "duplicate message id " + std::to_string(m.id) + " (" + m.name + ")");
      }
      if (!m.sender.empty() && m.sender != "Vector__XXX" && !nodes.contains(m.sender)) {
        fail(m.source_line, "message " + m.name + ": sender " + m.sender + " is not a BU_ node");
      }
      for (const auto& [attr, def] : attribute_definitions_) {
        if (def.object_type == "BO_" && def.default_value && !m.attributes.contains(attr)) {
          m.attributes[attr] = *def.default_value;
        }
      }
      if (auto it = m.attributes.find("GenMsgCycleTime"); it != m.attributes.end()) {
        int cycle = -1;
        const auto [ptr, ec] =
            std::from_chars(it->second.data(), it->second.data() + it->second.size(), cycle);
        if (ec != std::errc{} || ptr != it->second.data() + it->second.size() || cycle < 0) {
          fail(m.source_line, "message " + m.name + ": GenMsgCycleTime '" + it->second +
                                  "' is not a non-negative integer (ms)");
        }
        m.cycle_time_ms = cycle;
      }
      std::uint64_t used = 0;
      std::set<std::string> signal_names;
      for (const auto& s : m.signals) {
        if (!signal_names.insert(s.name).second) {
          fail(s.source_line, "message " + m.name + ": duplicate signal " + s.name);
        }
        if (bits_needed(s) > m.dlc * 8 || (s.byte_order == ByteOrder::kMotorola &&
                                           motorola_msb_index(s.start_bit) + s.length > 64)) {
          fail(s.source_line, "signal " + s.name + " does not fit the " + std::to_string(m.dlc) +
                                  "-byte message " + m.name);
        }
        const std::uint64_t bits = mask_of(s.length) << load_shift(s);
        // Overlap is only comparable within one byte order's load; mixed orders are checked per
        // bit through the DBC bit numbering below.
        std::uint64_t dbc_bits = 0;
        for (unsigned b = 0; b < 64; ++b) {
          if (((bits >> b) & 1U) == 0) continue;
          // Map a bit of the load back to DBC numbering (byte*8 + bit-in-byte).
          const unsigned dbc = s.byte_order == ByteOrder::kIntel ? b : ((63 - b) / 8) * 8 + (b % 8);
          dbc_bits |= std::uint64_t{1} << dbc;
        }
        if ((dbc_bits & used) != 0) {
          fail(s.source_line, "signal " + s.name + " overlaps another signal of message " + m.name);
        }
        used |= dbc_bits;
        for (const auto& r : s.receivers) {
          if (r != "Vector__XXX" && !nodes.contains(r)) {
            fail(s.source_line, "signal " + s.name + ": receiver " + r + " is not a BU_ node");
          }
        }
      }
    }
    for (const auto& [attr, def] : attribute_definitions_) {
      if (def.object_type.empty() && def.default_value && !db_.attributes_.contains(attr)) {
        db_.attributes_[attr] = *def.default_value;
      }
    }
  }

  std::string source_;
  std::vector<Token> tokens_;
  std::size_t pos_{0};
  Dbc db_;
  std::optional<std::size_t> current_message_;
  bool skip_orphan_signals_{false};
  std::map<std::string, AttributeDefinition> attribute_definitions_;
};

Dbc Dbc::from_string(std::string_view text, std::string source_name) {
  return DbcParser(text, std::move(source_name)).parse();
}

Dbc Dbc::from_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw DbcError(path, 0, "cannot open DBC file");
  std::ostringstream buffer;
  buffer << in.rdbuf();
  if (in.bad()) throw DbcError(path, 0, "cannot read DBC file");
  return from_string(buffer.str(), path);
}

std::int64_t Dbc::integer_attribute(const std::string& attribute_name) const {
  auto it = attributes_.find(attribute_name);
  if (it == attributes_.end())
    throw DbcError(source_name_, 0, "network attribute " + attribute_name + " is missing");
  std::int64_t v = 0;
  const auto [ptr, ec] =
      std::from_chars(it->second.data(), it->second.data() + it->second.size(), v);
  if (ec != std::errc{} || ptr != it->second.data() + it->second.size()) {
    throw DbcError(
        source_name_, 0,
        "network attribute " + attribute_name + " = '" + it->second + "' is not an integer");
  }
  return v;
}

const MessageDef* Dbc::find(std::uint32_t id, bool extended) const {
  auto it = index_by_key_.find((std::uint64_t{extended} << 32) | id);
  return it == index_by_key_.end() ? nullptr : &messages_[it->second];
}

const MessageDef* Dbc::find(std::string_view message_name) const {
  for (const auto& m : messages_) {
    if (m.name == message_name) return &m;
  }
  return nullptr;
}

const MessageDef& Dbc::message(std::string_view message_name) const {
  if (const auto* m = find(message_name)) return *m;
  throw DbcError(source_name_, 0,
                 "required message " + std::string(message_name) + " is not defined");
}

std::string default_heap_dbc_path() {
  return DRYSTONE_HAL_DBC_PATH;
}

}  // namespace drystone::hal
