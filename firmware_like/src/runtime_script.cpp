#include <sstream>

#include "drystone/firmware_like/runtime.hpp"
#include "drystone/model/errors.hpp"

namespace drystone::firmware_like {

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
    Line l;
    if (first == "when") {
      std::string cond;
      words >> cond;
      if (cond == "pending") {
        l.when = Line::When::kPending;
      } else {
        l.when = Line::When::kState;
        bool found = false;
        for (const fsm::StateInfo& s : fsm::kStates) {
          if (s.name == cond) {
            l.state = s.state;
            found = true;
          }
        }
        if (!found)
          throw InputError(source + ":" + std::to_string(number) + ": unknown state '" + cond +
                           "'");
      }
      std::getline(words >> std::ws, l.command);
      if (l.command.empty())
        throw InputError(source + ":" + std::to_string(number) + ": 'when' without a command");
    } else {
      l.command = line.substr(line.find(first));
      while (!l.command.empty() && std::isspace(static_cast<unsigned char>(l.command.back())))
        l.command.pop_back();
    }
    script.lines_.push_back(std::move(l));
  }
  return script;
}

std::optional<std::string> OperatorScript::next(const fsm::StateMachine& machine) {
  if (finished()) return std::nullopt;
  const Line& l = lines_[index_];
  const bool ready = l.when == Line::When::kNow ||
                     (l.when == Line::When::kPending && machine.pending().has_value()) ||
                     (l.when == Line::When::kState && machine.in(l.state));
  if (!ready) return std::nullopt;
  ++index_;
  return l.command;
}

}  // namespace drystone::firmware_like
