#pragma once
/// @file errors.hpp
/// Base class of every error caused by bad input (a file, a config field, a value given by the
/// user), as opposed to a programmer bug (DRYSTONE_DEMAND) or a runtime fault (status values).
/// The message always names the file and, where it applies, the field or line and the value.

#include <stdexcept>

namespace drystone {

class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace drystone
