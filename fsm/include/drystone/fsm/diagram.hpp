#pragma once
/// @file diagram.hpp
/// The state machine as a Mermaid state diagram, generated from states.hpp and the transition
/// table (never drawn by hand). docs/fsm-diagram.md holds markdown_document(); a unit test fails
/// when the checked-in file differs (regenerate with `drystone fsm-diagram --out
/// docs/fsm-diagram.md`).

#include <string>

namespace drystone::fsm {

/// `stateDiagram-v2` text: composite states nested, one arrow per table row labelled
/// "event [guard]", "(step)" on rows that wait for the operator in supervised mode. Rows on Root
/// start from a pseudo state "any state".
std::string mermaid_diagram();

/// A markdown page: a short legend, the Mermaid block and the table as a markdown table.
std::string markdown_document();

}  // namespace drystone::fsm
