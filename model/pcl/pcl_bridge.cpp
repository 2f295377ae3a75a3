#include "drystone/model/pcl_bridge.hpp"

#include <cstring>
#include <type_traits>

namespace drystone::model {

static_assert(sizeof(pcl::PointXYZ) == sizeof(CloudPoint), "layout of pcl::PointXYZ changed");
static_assert(alignof(pcl::PointXYZ) == alignof(CloudPoint), "alignment of pcl::PointXYZ changed");
static_assert(std::is_trivially_copyable_v<CloudPoint>);

pcl::PointCloud<pcl::PointXYZ>::Ptr to_pcl(const PointCloud& cloud) {
  auto out = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  out->resize(cloud.size());
  if (!cloud.empty()) std::memcpy(static_cast<void*>(out->points.data()), cloud.points().data(), cloud.size() * sizeof(CloudPoint));
  out->width = static_cast<std::uint32_t>(cloud.size());
  out->height = 1;
  out->is_dense = true;
  for (const auto& p : cloud) {
    if (!p.finite()) {
      out->is_dense = false;
      break;
    }
  }
  return out;
}

PointCloud from_pcl(const pcl::PointCloud<pcl::PointXYZ>& cloud) {
  PointCloud out;
  out.points().resize(cloud.size());
  if (!cloud.empty()) std::memcpy(static_cast<void*>(out.points().data()), cloud.points.data(), cloud.size() * sizeof(CloudPoint));
  for (auto& p : out.points()) p.padding = 1.f;
  return out;
}

}  // namespace drystone::model
