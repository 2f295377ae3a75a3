#include "drystone/fsm/diagram.hpp"

#include "drystone/fsm/failsafe.hpp"
#include "drystone/fsm/transition_table.hpp"

namespace drystone::fsm {
namespace {

std::string label(const Transition& t) {
  std::string l(to_string(t.on));
  if (t.guard != Guard::kAlways) l += " [" + std::string(to_string(t.guard)) + "]";
  if (t.gate == Gate::kStep) l += " (step)";
  if (t.internal) l += " (internal)";
  return l;
}

std::string node(State s) {
  return s == State::kRoot ? "AnyState" : std::string(to_string(s));
}

void emit_children(std::string& out, State parent_state, int depth) {
  const std::string indent(static_cast<std::size_t>(depth) * 2 + 2, ' ');
  for (const StateInfo& si : kStates) {
    if (si.state == State::kRoot || si.parent != parent_state) continue;
    if (is_composite(si.state)) {
      out += indent + "state " + std::string(si.name) + " {\n";
      out += indent + "  [*] --> " + std::string(to_string(si.initial_child)) + "\n";
      emit_children(out, si.state, depth + 1);
      out += indent + "}\n";
    }
  }
}

}  // namespace

std::string mermaid_diagram() {
  std::string out = "stateDiagram-v2\n";
  out += "  state \"any state\" as AnyState\n";
  out += "  [*] --> " + std::string(to_string(info(State::kRoot).initial_child)) + "\n";
  emit_children(out, State::kRoot, 0);
  for (const Transition& t : kTransitions) {
    const std::string to = t.internal ? node(t.from)
                           : t.to == State::kHistory
                               ? std::string("Operational")  // history: back where Paused began
                               : node(t.to);
    out += "  " + node(t.from) + " --> " + to + " : " + label(t) +
           (t.to == State::kHistory ? " (history)" : "") + "\n";
  }
  out += "  Done --> [*]\n";
  return out;
}

std::string markdown_document() {
  std::string out =
      "# Controller state machine\n\n"
      "Generated from `fsm/include/drystone/fsm/transition_table.hpp` by "
      "`drystone fsm-diagram --out docs/fsm-diagram.md`; do not edit by hand (a unit test "
      "compares this file with the table).\n\n"
      "Unhandled events bubble to the parent state; rows on `any state` are Root's. `(step)`: in "
      "supervised mode the transition waits for the operator's `step`. `(history)`: back to the "
      "state Paused was entered from. `(internal)`: no exit/entry.\n\n"
      "```mermaid\n" +
      mermaid_diagram() + "```\n\n";
  out += "| from | event | guard | to | supervised | reason |\n";
  out += "| --- | --- | --- | --- | --- | --- |\n";
  for (const Transition& t : kTransitions) {
    out += "| " + node(t.from) + " | " + std::string(to_string(t.on)) + " | " +
           std::string(to_string(t.guard)) + " | " +
           (t.internal ? std::string("(internal)") : std::string(to_string(t.to))) + " | " +
           (t.gate == Gate::kStep ? "step" : "at once") + " | " + std::string(t.reason) + " |\n";
  }
  out += "\n## Failsafe rules (fault flag -> action)\n\n";
  out += "| flag | action | latched | debounce ms |\n| --- | --- | --- | --- |\n";
  for (const FailsafeRule& r : kFailsafeRules) {
    out +=
        "| " + std::string(r.name) + " | " + std::string(to_string(r.action)) + " | " +
        (r.latched ? "yes" : "no") + " | " +
        std::to_string(std::chrono::duration_cast<std::chrono::milliseconds>(r.debounce).count()) +
        " |\n";
  }
  return out;
}

}  // namespace drystone::fsm
