#include "drystone/model/pcl_bridge.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace drystone::model {
namespace {

TEST(PointCloud, PclRoundTripAndZeroCopyView) {
  PointCloud cloud;
  for (int i = 0; i < 100; ++i) cloud.push_back(Vector3(i, -i * 0.5, i * 0.25));
  const auto view = cloud.coordinates();
  EXPECT_EQ(view.cols(), 100);
  EXPECT_EQ(view.data(), reinterpret_cast<const float*>(cloud.points().data()));  // no copy
  EXPECT_FLOAT_EQ(view(1, 10), -5.0f);
  const auto pcl_cloud = to_pcl(cloud);
  ASSERT_EQ(pcl_cloud->size(), 100u);
  EXPECT_FLOAT_EQ((*pcl_cloud)[42].z, 10.5f);
  EXPECT_TRUE(pcl_cloud->is_dense);
  const auto back = from_pcl(*pcl_cloud);
  ASSERT_EQ(back.size(), 100u);
  EXPECT_FLOAT_EQ(back[99].x, 99.0f);
}

TEST(PointCloud, NonFinitePointsAreFlaggedAndRemoved) {
  PointCloud cloud;
  cloud.push_back(Vector3(0, 0, 0));
  cloud.push_back(CloudPoint(NAN, 0, 0));
  cloud.push_back(CloudPoint(0, INFINITY, 0));
  EXPECT_FALSE(to_pcl(cloud)->is_dense);
  EXPECT_EQ(cloud.remove_non_finite(), 2u);
  EXPECT_EQ(cloud.size(), 1u);
}

TEST(PointCloud, TransformAndCentroid) {
  PointCloud cloud;
  cloud.push_back(Vector3(1, 0, 0));
  cloud.push_back(Vector3(-1, 0, 0));
  cloud.transform(make_transform(Vector3(0, 0, 2), 0, 0, M_PI / 2));
  EXPECT_NEAR(cloud[0].y, 1.0f, 1e-6);
  EXPECT_TRUE(cloud.centroid().isApprox(Vector3(0, 0, 2), 1e-6));
}

}  // namespace
}  // namespace drystone::model
