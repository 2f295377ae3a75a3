#include <sstream>

#include "drystone/firmware_like/runtime.hpp"
#include "drystone/model/errors.hpp"

namespace drystone::firmware_like {
namespace {

std::optional<fsm::State> state_named(const std::string& name) {
  for (const fsm::StateInfo& s : fsm::kStates)
    if (s.name == name) return s.state;
  return std::nullopt;
}

void trim_back(std::string& s) {
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.back()))) s.pop_back();
}

}  // namespace

OperatorScript OperatorScript::parse(const std::string& text, const std::string& source) {
  OperatorScript script;
  std::istringstream in(text);
  std::string raw;
  int number = 0;
  while (std::getline(in, raw)) {
    ++number;
    const std::string line = raw.substr(0, raw.find('#'));
    std::istringstream words(line);
    std::string first;
    if (!(words >> first)) continue;
    const auto where = [&] { return source + ":" + std::to_string(number) + ": "; };
    Line l;
    if (first == "when" || first == "on") {
      std::string cond;
      words >> cond;
      if (cond == "pending") {
        l.when = Line::When::kPending;
        // An optional state filter: `when pending Select pick 1`.
        const auto mark = words.tellg();
        std::string maybe_state;
        if (words >> maybe_state) {
          if (auto s = state_named(maybe_state))
            l.state = s;
          else
            words.seekg(mark);
        }
      } else {
        l.when = Line::When::kState;
        l.state = state_named(cond);
        if (!l.state) throw InputError(where() + "unknown state '" + cond + "'");
      }
      std::getline(words >> std::ws, l.command);
      trim_back(l.command);  // before a trailing comment
      if (l.command.empty()) throw InputError(where() + "'" + first + "' without a command");
      (first == "on" ? script.rules_ : script.lines_).push_back(std::move(l));
      continue;
    }
    l.command = line.substr(line.find(first));
    trim_back(l.command);
    script.lines_.push_back(std::move(l));
  }
  return script;
}

bool OperatorScript::ready(const Line& l, const fsm::StateMachine& machine) {
  switch (l.when) {
    case Line::When::kNow:
      return true;
    case Line::When::kState:
      return machine.in(*l.state);
    case Line::When::kPending:
      return machine.pending().has_value() && (!l.state || machine.in(*l.state));
  }
  return false;
}

std::optional<std::string> OperatorScript::next(const fsm::StateMachine& machine) {
  if (!finished() && ready(lines_[index_], machine)) return lines_[index_++].command;
  std::optional<std::string> out;
  for (Line& r : rules_) {
    const bool now = ready(r, machine);
    if (!now) {
      r.armed = true;
    } else if (r.armed && !out) {
      r.armed = false;
      out = r.command;
      ++rules_fired_;
    }
  }
  return out;
}

}  // namespace drystone::firmware_like
