// The checked-in diagram is generated from the table: regenerate it when the table changes.
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include "drystone/fsm/diagram.hpp"
#include "drystone/fsm/transition_table.hpp"

using namespace drystone::fsm;

TEST(FsmDiagram, CheckedInDiagramMatchesTheTable) {
  const std::string path = std::string(DRYSTONE_SOURCE_DIR) + "/docs/fsm-diagram.md";
  std::ifstream in(path);
  ASSERT_TRUE(in) << path << " missing: run `drystone fsm-diagram --out docs/fsm-diagram.md`";
  std::stringstream ss;
  ss << in.rdbuf();
  EXPECT_EQ(ss.str(), markdown_document())
      << path << " is out of date: run `drystone fsm-diagram --out docs/fsm-diagram.md`";
}

TEST(FsmDiagram, EveryRowIsAnArrowAndEveryCompositeIsNested) {
  const std::string d = mermaid_diagram();
  EXPECT_EQ(d.rfind("stateDiagram-v2\n", 0), 0U);
  EXPECT_NE(d.find("Lift --> Place : lift_done (step)"), std::string::npos);
  EXPECT_NE(d.find("SafeStop --> Lift : reset [reset_ok_holding_stone]"), std::string::npos);
  EXPECT_NE(d.find("AnyState --> EStop : fault_estop"), std::string::npos);
  EXPECT_NE(d.find("state Build {\n"), std::string::npos);
  std::size_t arrows = 0;
  for (std::size_t p = d.find(" --> "); p != std::string::npos; p = d.find(" --> ", p + 1))
    ++arrows;
  // one per row, plus [*] entries of Root and the three composites, plus Done's end
  EXPECT_EQ(arrows, kTransitions.size() + 1 + 3 + 1);
}

TEST(FsmTable, EveryStateButRootAndCompositesIsTheSourceOrTargetOfARow) {
  for (const StateInfo& s : kStates) {
    if (s.state == State::kRoot) continue;
    bool used = false;
    for (const Transition& t : kTransitions)
      used = used || t.from == s.state || t.to == s.state || leaf_of(t.to) == s.state;
    EXPECT_TRUE(used) << s.name;
  }
}
