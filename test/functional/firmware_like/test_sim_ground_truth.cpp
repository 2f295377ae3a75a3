// SimGroundTruth's models (issue 7, Digitize): once a stone's reconstruction (or survey proxy)
// replaces the simulator's mesh as its model, every pose the services hold is in the model's
// frame; where they hold none, the simulator's pose is expressed in that frame; estimates made in
// the old model's frame are dropped.
#include <gtest/gtest.h>

#include "drystone/firmware_like/sim_services.hpp"
#include "drystone/model/mesh.hpp"

namespace dfl = drystone::firmware_like;
namespace model = drystone::model;

namespace {

model::Transform pose(double x, double y, double z, double yaw) {
  model::Transform t = model::Transform::Identity();
  t.linear() = Eigen::AngleAxisd(yaw, model::Vector3::UnitZ()).toRotationMatrix();
  t.translation() = model::Vector3(x, y, z);
  return t;
}

}  // namespace

TEST(SimGroundTruth, ModelPosesAreInTheModelsFrameAndOldEstimatesAreDropped) {
  const model::Stone truth_stone =
      model::make_stone("s0", model::box_mesh(model::Vector3(0.4, 0.3, 0.2)));
  dfl::SimGroundTruth truth({truth_stone});
  dfl::SimGroundTruth::Snapshot snap;
  snap.site_T_stone = {pose(5.0, 1.0, 0.2, 0.3)};
  truth.publish(snap);
  // Before any model: the simulator's mesh and pose.
  EXPECT_EQ(truth.model(0)->mesh.vertices.size(), truth_stone.mesh.vertices.size());
  EXPECT_FALSE(truth.is_digitized(0));
  EXPECT_TRUE(truth.believed_pose(0, truth.snapshot()).isApprox(snap.site_T_stone[0]));

  truth.set_loose_estimate(0, pose(5.01, 1.0, 0.2, 0.3));
  // A reconstruction, 2 cm off and turned 90 deg in the stone's frame.
  const model::Transform true_T_model = pose(0.02, 0.0, 0.0, M_PI / 2);
  model::Stone reconstruction =
      model::make_stone("s0", model::box_mesh(model::Vector3(0.3, 0.41, 0.2)));
  truth.set_model(0, reconstruction, true_T_model, true);
  EXPECT_TRUE(truth.is_digitized(0));
  EXPECT_NEAR(truth.model(0)->extents().x(), reconstruction.extents().x(), 1e-12);
  EXPECT_FALSE(truth.loose_estimate(0).has_value());  // it was in the old model's frame
  EXPECT_TRUE(truth.true_T_model(0).isApprox(true_T_model));
  // No estimate: the simulator's pose, in the model's frame.
  const model::Transform expected = snap.site_T_stone[0] * true_T_model;
  EXPECT_TRUE(truth.believed_pose(0, truth.snapshot()).isApprox(expected));
  EXPECT_TRUE(truth.true_model_pose(0, truth.snapshot()).isApprox(expected));
  // An estimate (model frame) wins over the truth.
  truth.set_loose_estimate(0, pose(4.0, 1.0, 0.2, 0.0));
  EXPECT_TRUE(truth.believed_pose(0, truth.snapshot()).isApprox(pose(4.0, 1.0, 0.2, 0.0)));
}
