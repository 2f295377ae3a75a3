#include "drystone/model/assert.hpp"

#include <spdlog/spdlog.h>

#include <atomic>
#include <cstdlib>

namespace drystone {
namespace {

[[noreturn]] void abort_handler(std::string_view, int, std::string_view, std::string_view) {
  std::abort();
}

std::atomic<AssertionHandler> g_handler{&abort_handler};

}  // namespace

AssertionHandler set_assertion_handler(AssertionHandler handler) {
  return g_handler.exchange(handler != nullptr ? handler : &abort_handler);
}

void assertion_failed(std::string_view file, int line, std::string_view condition,
                      std::string_view message) {
  spdlog::critical("internal error at {}:{}: DRYSTONE_DEMAND({}) failed: {}", file, line, condition,
                   message);
  spdlog::default_logger()->flush();
  g_handler.load()(file, line, condition, message);
  // A handler that returns would let a broken invariant run on: never allow that.
  std::abort();
}

}  // namespace drystone
