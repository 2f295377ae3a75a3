// Fast end-to-end checks of each perception step on a small simulated scene (8 stones of the
// paper-wall site, one cabin slew). The full measurements live in test_measurements.cpp.
#include "drystone/model/stone_generator.hpp"
#include "drystone/perception/reconstruction.hpp"
#include "drystone/perception/refinement.hpp"
#include "drystone/perception/testing/surface_distance.hpp"
#include "perception_test_support.hpp"

#include <gtest/gtest.h>

#include <iostream>
#include <random>

namespace drystone::perception {
namespace {

using namespace drystone::perception::test;

class SmallSite : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    scene_ = new testing::Scene(testing::staging_scene(paper_wall(), 21, 8));
    run_ = new MapRun(build_map(*scene_, 0.0, 2.0 * M_PI, 24, noise_for(*scene_), 5));
  }
  static void TearDownTestSuite() {
    delete run_;
    delete scene_;
  }
  static testing::Scene* scene_;
  static MapRun* run_;
};
testing::Scene* SmallSite::scene_ = nullptr;
MapRun* SmallSite::run_ = nullptr;

TEST_F(SmallSite, MapAfterANoisySlewIsWithinOneAndAHalfRangeNoise) {
  const auto cloud = run_->map.cloud();
  const testing::SurfaceDistance truth(scene_->ground_truth_mesh());
  const double error = truth.mean_distance(cloud);
  std::cout << "map: " << cloud.size() << " voxels, mean error " << error << " m, "
            << run_->registered << " registered, " << run_->rejected << " rejected\n";
  EXPECT_EQ(run_->inserted, 24u);
  EXPECT_GE(run_->registered, 20u);
  EXPECT_LE(error, 1.5 * scene_->site.sensors.lidar_range_noise_m);
}

TEST_F(SmallSite, DetectsEveryStoneOnceAndAssociatesIt) {
  const auto priors = noisy_priors(*scene_, 0.1, 3);
  const auto result = detect_stones(run_->map.cloud(), priors);
  ASSERT_EQ(result.status, DetectionStatus::kOk) << result.message;
  const auto s = score_detections(*scene_, result);
  std::cout << result.message << "\n";
  for (std::size_t i = 0; i < scene_->stones.size(); ++i)
    std::cout << "stone " << i << " at " << scene_->poses[i].translation().transpose()
              << " extents " << scene_->stones[i].extents().transpose() << "\n";
  for (const auto& d : result.detections)
    std::cout << "detection " << d.points.size() << " pts at "
              << d.box.pose.translation().transpose() << " size " << d.box.extents().transpose()
              << " h " << d.height_above_ground_m << "\n";
  EXPECT_EQ(s.detected_once, 8);
  EXPECT_EQ(s.splits + s.merges + s.ghosts + s.missed, 0);
  EXPECT_EQ(s.associated_correctly, 8);
  EXPECT_TRUE(result.unmatched_stones.empty());
  for (const auto& d : result.detections) {
    EXPECT_GT(d.box.half_extents.minCoeff(), 0.05);
    EXPECT_GT(d.height_above_ground_m, 0.12);
  }
}

TEST_F(SmallSite, RefinesStonesOnTheTerrainFromPerturbedPriors) {
  std::mt19937_64 rng(17);
  std::vector<KnownStonePose> others;
  int ok = 0;
  for (std::size_t i = 0; i < scene_->stones.size(); ++i) {
    const auto prior = perturb(scene_->poses[i], 0.2, 20.0 * M_PI / 180.0, rng);
    const auto r = refine_in_map(scene_->stones[i], prior, run_->map.cloud(), others,
                                 OrientationPrior::kKnown);
    ok += r.ok() && pose_ok(r.pose, scene_->poses[i]);
    EXPECT_TRUE(r.ok()) << r.message;
  }
  EXPECT_GE(ok, 7);
}

TEST_F(SmallSite, MultiStartFindsAnOverturnedStone) {
  std::mt19937_64 rng(23);
  const auto cube = cube_rotations();
  ASSERT_EQ(cube.size(), 24u);
  int ok = 0;
  for (std::size_t i = 0; i < 4; ++i) {
    // The inventory believes a different resting face: truth = prior * C for a cube rotation C.
    model::Transform wrong = scene_->poses[i];
    wrong.linear() = scene_->poses[i].linear() * cube[5 + 4 * i].transpose();
    const auto prior = perturb(wrong, 0.2, 20.0 * M_PI / 180.0, rng);
    const auto r =
        refine_in_map(scene_->stones[i], prior, run_->map.cloud(), {}, OrientationPrior::kUnknown);
    ok += r.ok() && pose_ok(r.pose, scene_->poses[i]);
    EXPECT_EQ(r.starts, 24u);
  }
  EXPECT_GE(ok, 3);
}

TEST(Reconstruction, HeldStoneBecomesAClosedInventoryStone) {
  const auto truth = model::generate_stone("held", 600.0, 77, model::kGneissDensity_kg_m3);
  const auto held = testing::hold_stone(truth);
  testing::SpinPlan plan;
  plan.steps_per_revolution = 32;
  const auto scans =
      testing::spin_scans(held, testing::CabinRig::heap_like(), testing::LidarPattern{}, plan, 3);
  const auto r = reconstruct_held_stone(scans, held.grapple_geometry(), "held");
  ASSERT_EQ(r.status, ReconstructionStatus::kOk) << r.message;
  ASSERT_TRUE(r.stone.has_value());
  EXPECT_TRUE(model::analyze_mesh(r.stone->mesh).is_valid_solid());
  const double volume_error =
      std::abs(r.stone->mass_properties.volume / truth.mass_properties.volume - 1.0);
  const double distance = testing::mean_surface_distance(
      r.mesh_grapple, truth.mesh.transformed(held.grapple_T_stone), 10000);
  std::cout << r.message << "\nvolume error " << volume_error << ", mean surface distance "
            << distance << " m\n";
  EXPECT_LE(volume_error, 0.05);
  EXPECT_LE(distance, 0.02);
  // No grapple points survived the self filter.
  for (const auto& q : r.points_grapple)
    for (const auto& shape : held.grapple_geometry())
      EXPECT_FALSE(shape.contains(q.as_vector(), 0.0));

  // The held stone's pose in the grapple cloud can be refined against its (true) mesh.
  std::mt19937_64 rng(4);
  const auto prior = perturb(held.grapple_T_stone, 0.1, 10.0 * M_PI / 180.0, rng);
  const auto refined = refine_in_cloud(truth, prior, r.points_grapple, OrientationPrior::kKnown);
  EXPECT_TRUE(refined.ok()) << refined.message;
  EXPECT_TRUE(pose_ok(refined.pose, held.grapple_T_stone)) << refined.message;
}

// A block held between two flat jaws, pressed against its +-y faces: the self filter leaves no
// return within self_filter_margin_m of the jaws, so the faces under them are unseen. Trimmed by
// the distance to the nearest return (the rim of the hidden patch), they came out dented; put onto
// the jaw faces (project_onto_grapple), they come out flat, where the block is.
TEST(Reconstruction, AFaceHeldFlatAgainstAJawComesOutFlatNotDented) {
  const model::Vector3 half(0.3, 0.25, 0.2);
  std::mt19937_64 rng(12);
  std::normal_distribution<double> noise(0.0, 0.002);
  model::PointCloud cloud;
  const double step = 0.01;
  for (int axis = 0; axis < 3; ++axis) {
    const int u = (axis + 1) % 3, v = (axis + 2) % 3;
    for (const double side : {-1.0, 1.0})
      for (double a = -half[u]; a <= half[u] + 1e-9; a += step)
        for (double b = -half[v]; b <= half[v] + 1e-9; b += step) {
          model::Vector3 q;
          q[axis] = side * half[axis] + noise(rng);
          q[u] = a;
          q[v] = b;
          cloud.push_back(q);
        }
  }
  std::vector<ConvexPolytope> jaws;
  for (const double side : {-1.0, 1.0}) {
    model::OrientedBox plate;  // 12 cm thick, 0.4 m wide, 0.5 m deep, flat on the face
    plate.pose = model::Transform(Eigen::Translation3d(0.0, side * (half.y() + 0.06), 0.0));
    plate.half_extents = model::Vector3(0.2, 0.06, 0.25);
    jaws.push_back(ConvexPolytope::from_box(plate));
  }
  // Where the block is under the jaws: its +-y faces, within the plates' footprint.
  std::vector<model::Vector3> under_jaws;
  for (const double side : {-1.0, 1.0})
    for (double x = -0.18; x <= 0.18 + 1e-9; x += 0.02)
      for (double z = -0.18; z <= 0.18 + 1e-9; z += 0.02)
        under_jaws.emplace_back(x, side * half.y(), z);
  const auto largest_deviation = [&](const ReconstructionResult& r) {
    const testing::SurfaceDistance to_surface(r.mesh_grapple);
    double largest = 0.0;
    for (const auto& q : under_jaws) largest = std::max(largest, to_surface.distance(q));
    return largest;
  };
  const double true_volume = 8.0 * half.prod();

  // As `drystone simulate` reconstructs: Poisson's surface leaves the points' bounds over the
  // hidden faces and comes out with a hole there, which the hole filling closes.
  ReconstructionParams params;
  params.max_hole_edges = 96;
  params.poisson_retry_depths = {8, 6, 9};
  params.project_onto_grapple = true;
  const auto r = reconstruct_from_cloud(cloud, jaws, "block", params);
  ASSERT_EQ(r.status, ReconstructionStatus::kOk) << r.message;
  ReconstructionParams trimmed = params;
  trimmed.project_onto_grapple = false;
  const auto old = reconstruct_from_cloud(cloud, jaws, "block", trimmed);
  ASSERT_EQ(old.status, ReconstructionStatus::kOk) << old.message;
  const double deviation = largest_deviation(r), old_deviation = largest_deviation(old);
  std::cout << "under the jaws: largest deviation " << deviation << " m put onto the jaws ("
            << r.vertices_inside_grapple << " vertices inside them), " << old_deviation
            << " m trimmed; volume " << r.stone->mass_properties.volume / true_volume - 1.0
            << " vs " << old.stone->mass_properties.volume / true_volume - 1.0 << "\n";
  EXPECT_LE(deviation, 0.015);
  EXPECT_GT(old_deviation, 0.03) << "the trim no longer dents the hidden faces: a weaker test";
  EXPECT_NEAR(r.stone->mass_properties.volume / true_volume, 1.0, 0.03);

  // With an inset the hidden faces go that far past the jaw faces, into the block: its width
  // across the jaws (y) shrinks by about twice the inset, the rest of the block stays.
  ReconstructionParams inset = params;
  inset.project_onto_grapple_inset_m = 0.02;
  const auto in = reconstruct_from_cloud(cloud, jaws, "block", inset);
  ASSERT_EQ(in.status, ReconstructionStatus::kOk) << in.message;
  const auto extent_y_at_centre = [](const ReconstructionResult& result) {
    double lo = 1e300, hi = -1e300;  // vertices over the middle of the jaw patch
    for (const auto& v : result.mesh_grapple.vertices)
      if (std::abs(v.x()) < 0.1 && std::abs(v.z()) < 0.1)
        lo = std::min(lo, v.y()), hi = std::max(hi, v.y());
    return hi - lo;
  };
  const double flush = extent_y_at_centre(r), inset_width = extent_y_at_centre(in);
  std::cout << "width across the jaws at the patch centre: " << flush << " m onto the faces, "
            << inset_width << " m with a 2 cm inset\n";
  EXPECT_NEAR(flush, 2.0 * half.y(), 0.01);
  EXPECT_NEAR(inset_width, 2.0 * half.y() - 2.0 * 0.02, 0.01);
}

// Degeneracy-aware refinement: a one-sided view of a block's flat top constrains only its height
// and its two tilts; the slide in the face's plane and the turn about its normal stay at the prior
// (not wherever ICP drifted), while the height offset is corrected.
TEST(Refinement, AOneSidedViewOfAFlatFaceLeavesItsSlideAndTurnAtThePrior) {
  const model::Stone block =
      model::make_stone("block", model::box_mesh(model::Vector3(0.4, 0.3, 0.2)));
  const model::Transform truth = model::Transform::Identity();
  std::mt19937_64 rng(9);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.002);
  model::PointCloud top;
  for (int i = 0; i < 1500; ++i)
    top.push_back(model::Vector3(0.35 * u(rng), 0.25 * u(rng), 0.2 + noise(rng)));
  model::Transform prior = model::Transform::Identity();
  prior.linear() =
      Eigen::AngleAxisd(4.0 * M_PI / 180.0, model::Vector3::UnitZ()).toRotationMatrix();
  prior.translation() = model::Vector3(0.03, 0.0, 0.02);

  RefinementParams params;
  params.degenerate_min_eigenvalue = 0.01;
  const auto r = refine_in_cloud(block, prior, top, OrientationPrior::kKnown, params);
  ASSERT_TRUE(r.ok()) << r.message;
  EXPECT_EQ(r.degenerate_directions, 3) << r.message;
  EXPECT_NEAR(r.pose.translation().z(), truth.translation().z(), 0.005);  // height corrected
  EXPECT_NEAR(r.pose.translation().x(), 0.03, 0.002);                     // slide: the prior's
  EXPECT_NEAR(r.pose.translation().y(), 0.0, 0.002);
  const model::Vector3 x_axis = r.pose.linear().col(0);
  EXPECT_NEAR(std::atan2(x_axis.y(), x_axis.x()), 4.0 * M_PI / 180.0,
              0.2 * M_PI / 180.0);                     // turn: the prior's
  EXPECT_NEAR(r.pose.linear().col(2).z(), 1.0, 1e-4);  // level, as the face says

  // Off by default: no direction is reset.
  const auto plain = refine_in_cloud(block, prior, top, OrientationPrior::kKnown);
  EXPECT_EQ(plain.degenerate_directions, 0);
}

// The prior's own fitness comes with the fit: a prior at the truth fits as well as ICP's
// answer, a prior 6 cm off fits the points clearly worse (what the in-grapple gate compares).
TEST(Refinement, TheResultCarriesThePriorsOwnFitness) {
  const model::Stone block =
      model::make_stone("block", model::box_mesh(model::Vector3(0.2, 0.15, 0.1)));
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.002);
  model::PointCloud seen;  // the top and one long side
  for (int i = 0; i < 1000; ++i)
    seen.push_back(model::Vector3(0.19 * u(rng), 0.14 * u(rng), 0.1 + noise(rng)));
  for (int i = 0; i < 600; ++i)
    seen.push_back(model::Vector3(0.19 * u(rng), -0.15 + noise(rng), 0.09 * u(rng)));
  const auto at_truth =
      refine_in_cloud(block, model::Transform::Identity(), seen, OrientationPrior::kKnown);
  ASSERT_TRUE(at_truth.ok()) << at_truth.message;
  EXPECT_GT(at_truth.prior_fitness, 0.95);
  EXPECT_NEAR(at_truth.prior_fitness, at_truth.fitness, 0.02);

  model::Transform off = model::Transform::Identity();
  off.translation() = model::Vector3(0.0, 0.06, 0.0);
  const auto from_off = refine_in_cloud(block, off, seen, OrientationPrior::kKnown);
  ASSERT_TRUE(from_off.ok()) << from_off.message;
  EXPECT_LT(from_off.prior_fitness, 0.8);
  EXPECT_GT(from_off.fitness, from_off.prior_fitness + 0.1);
}

// A box's top and one long side constrain everything but the slide along the box: PCL's own
// point-to-plane step inverted the singular normal equations there (a NaN pose, then an abort in
// the k-d tree). The slide stays at the prior; the offset across the side is corrected.
TEST(Refinement, AViewThatLeavesASlideUnconstrainedDoesNotMoveAlongIt) {
  const model::Stone block =
      model::make_stone("block", model::box_mesh(model::Vector3(0.2, 0.15, 0.1)));
  std::mt19937_64 rng(12);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  model::PointCloud seen;  // exact points: no noise to regularise the slide
  for (int i = 0; i < 800; ++i) seen.push_back(model::Vector3(0.15 * u(rng), 0.12 * u(rng), 0.1));
  for (int i = 0; i < 500; ++i) seen.push_back(model::Vector3(0.15 * u(rng), -0.15, 0.08 * u(rng)));
  model::Transform prior = model::Transform::Identity();
  prior.translation() = model::Vector3(0.03, 0.02, 0.0);
  const auto r = refine_in_cloud(block, prior, seen, OrientationPrior::kKnown);
  ASSERT_TRUE(r.ok()) << r.message;
  ASSERT_TRUE(r.pose.matrix().allFinite());
  EXPECT_NEAR(r.pose.translation().x(), 0.03, 0.003);  // the slide: the prior's
  EXPECT_NEAR(r.pose.translation().y(), 0.0, 0.003);   // across the side: corrected
  EXPECT_NEAR(r.pose.translation().z(), 0.0, 0.003);
}

// A box seen from above fits as well turned end for end: the orientation-free search says
// kAmbiguous and hands back the distinct runner-up pose with it (relocalize_stone settles it with
// the rays and the side asked to be down).
TEST(Refinement, AnAmbiguousFitCarriesTheRunnerUpPose) {
  const model::Stone block =
      model::make_stone("block", model::box_mesh(model::Vector3(0.3, 0.2, 0.12)));
  std::mt19937_64 rng(13);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  model::PointCloud top;
  for (int i = 0; i < 1500; ++i) top.push_back(model::Vector3(0.28 * u(rng), 0.18 * u(rng), 0.12));
  const auto r =
      refine_in_cloud(block, model::Transform::Identity(), top, OrientationPrior::kUnknown);
  ASSERT_EQ(r.status, RefinementStatus::kAmbiguous) << r.message;
  EXPECT_GT(r.runner_up_fitness, r.fitness - 0.03);
  const double apart_deg =
      Eigen::AngleAxisd(r.pose.linear().transpose() * r.runner_up_pose.linear()).angle() * 180.0 /
      M_PI;
  EXPECT_GT(apart_deg, 10.0);
  EXPECT_TRUE(r.runner_up_pose.matrix().allFinite());
}

}  // namespace
}  // namespace drystone::perception
