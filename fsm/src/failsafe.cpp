#include "drystone/fsm/failsafe.hpp"

namespace drystone::fsm {

FailsafeDecision Arbiter::update(Time now, const FaultFlags& flags) {
  FailsafeDecision d;
  for (std::size_t i = 0; i < kFailsafeRules.size(); ++i) {
    const FailsafeRule& rule = kFailsafeRules[i];
    const std::uint32_t bit = 1U << i;
    const bool set = flags.*rule.flag;
    if (set && !was_set_[i]) set_since_[i] = now;
    was_set_[i] = set;
    const bool due = set && now - set_since_[i] >= rule.debounce;
    if (due && !(active_ & bit)) {
      active_ |= bit;
      d.newly_active |= bit;
    } else if (!set && !rule.latched) {
      active_ &= ~bit;  // unlatched rules follow their flag
    }
  }
  for (std::size_t i = 0; i < kFailsafeRules.size(); ++i) {
    if ((active_ & (1U << i)) && kFailsafeRules[i].action > d.action)
      d.action = kFailsafeRules[i].action;
  }
  for (std::size_t i = 0; i < kFailsafeRules.size(); ++i) {
    if ((active_ & (1U << i)) && kFailsafeRules[i].action == d.action) {
      if (!d.causes.empty()) d.causes += ",";
      d.causes += kFailsafeRules[i].name;
    }
  }
  return d;
}

bool Arbiter::can_reset(const FaultFlags& flags) const {
  for (const FailsafeRule& rule : kFailsafeRules) {
    if (rule.latched && flags.*rule.flag) return false;
  }
  return true;
}

bool Arbiter::reset(const FaultFlags& flags) {
  for (std::size_t i = 0; i < kFailsafeRules.size(); ++i) {
    if (kFailsafeRules[i].latched && !(flags.*kFailsafeRules[i].flag)) active_ &= ~(1U << i);
  }
  return can_reset(flags);
}

}  // namespace drystone::fsm
