#pragma once
/// @file pcl_bridge.hpp
/// Conversions between drystone::model::PointCloud and PCL clouds. Include only in .cpp files that
/// call PCL (its headers are expensive to compile). Link drystone::model_pcl.
///
/// model::CloudPoint and pcl::PointXYZ have the same 16-byte layout (checked at compile time in
/// pcl_bridge.cpp), so each conversion is one contiguous copy of the point buffer.

#include "drystone/model/point_cloud.hpp"

#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

namespace drystone::model {

pcl::PointCloud<pcl::PointXYZ>::Ptr to_pcl(const PointCloud& cloud);
PointCloud from_pcl(const pcl::PointCloud<pcl::PointXYZ>& cloud);

}  // namespace drystone::model
