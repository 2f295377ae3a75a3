#pragma once
/// @file lidar.hpp
/// LiDAR scans as plain data: points in the sensor frame plus the sensor pose at each firing, so
/// a consumer can de-skew a scan taken while the cabin slews. No PCL here.

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "drystone/hal/io_status.hpp"
#include "drystone/hal/time.hpp"

namespace drystone::hal {

struct LidarPoint {
  float x{0.0F};  ///< m, sensor frame (x forward, z up)
  float y{0.0F};
  float z{0.0F};
  float intensity{0.0F};  ///< 0..255 reflectivity
  std::uint16_t ring{0};  ///< laser index, 0 = lowest elevation
};

/// One firing (e.g. a VLP-16 column of 16 lasers): its time, where the sensor was, which points.
struct LidarFiring {
  Time stamp{0};
  Eigen::Isometry3d sensor_in_site{Eigen::Isometry3d::Identity()};  ///< site_T_sensor at stamp
  std::uint32_t first_point{0};  ///< index into LidarScan::points
  std::uint32_t point_count{0};
};

struct LidarScan {
  std::string sensor_id;
  Time start{0};  ///< stamp of the first firing
  Time end{0};    ///< stamp of the last firing
  std::vector<LidarPoint> points;
  std::vector<LidarFiring> firings;
};

/// LiDAR interface. Implementations: MockLidar here; VLP-16 packet decoder in the sim/runtime.
/// Not thread-safe.
class LidarSource {
 public:
  virtual ~LidarSource() = default;
  virtual std::string sensor_id() const = 0;
  /// Ok: a complete scan was moved into `scan`; WouldBlock: none ready; Error: sensor failed.
  [[nodiscard]] virtual IoStatus read_scan(LidarScan& scan) = 0;
};

}  // namespace drystone::hal
