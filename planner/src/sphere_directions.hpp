#pragma once
// Private: evenly spread unit directions (a Fibonacci sphere), shared by the planner's searches
// over directions.
#include "drystone/model/geometry.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>

namespace drystone::planner::detail {

inline std::vector<model::Vector3> fibonacci_sphere(std::size_t n) {
  std::vector<model::Vector3> out;
  out.reserve(n);
  const double golden = M_PI * (3.0 - std::sqrt(5.0));
  for (std::size_t i = 0; i < n; ++i) {
    const double z = 1.0 - 2.0 * (double(i) + 0.5) / double(n);
    const double r = std::sqrt(std::max(0.0, 1.0 - z * z));
    const double phi = golden * double(i);
    out.emplace_back(r * std::cos(phi), r * std::sin(phi), z);
  }
  return out;
}

}  // namespace drystone::planner::detail
