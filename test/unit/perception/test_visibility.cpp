// Free-space evidence (perception/visibility.hpp): a scanner above a 1 x 1 x 0.5 m box on flat
// ground. The returns are cast here by hand: straight down from 3 m over a 5 cm grid.
#include "drystone/perception/visibility.hpp"

#include "drystone/model/assert.hpp"
#include "drystone/model/mesh.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>

namespace drystone::perception {
namespace {

model::Stone box_stone() {
  return model::make_stone("box", model::box_mesh({0.5, 0.5, 0.25}));
}

struct Scan {
  model::PointCloud returns;
  std::vector<RayOrigin> origins;
};

// One vertical ray per 5 cm cell over [-1, 1]^2 from z = 3 m; the return is where it meets the
// surface top_z(x, y) (the box top or the ground at z = 0).
template <class TopZ>
Scan scan_down(TopZ top_z) {
  Scan s;
  // Cell centres (never on the box's edges at +-0.5 m).
  for (double x = -0.975; x < 1.0; x += 0.05)
    for (double y = -0.975; y < 1.0; y += 0.05) {
      s.origins.push_back({s.returns.size(), model::Vector3(x, y, 3.0)});
      s.returns.push_back(model::Vector3(x, y, top_z(x, y)));
    }
  return s;
}

model::Transform box_on_ground(double x = 0.0) {
  model::Transform t = model::Transform::Identity();
  t.translation() = model::Vector3(x, 0.0, 0.25);
  return t;
}

bool over_box(double x, double y) {
  return std::abs(x) < 0.5 && std::abs(y) < 0.5;
}

TEST(ViewEvidence, StoneWhereBelievedIsSeen) {
  // Narrated: the box lies where it is believed; every ray above it ends on its top face.
  const auto stone = box_stone();
  const Scan s = scan_down([](double x, double y) { return over_box(x, y) ? 0.5 : 0.0; });
  const auto e = view_evidence(stone, box_on_ground(), s.returns, s.origins);
  EXPECT_EQ(e.verdict, ViewVerdict::kSeen) << to_string(e.verdict);
  EXPECT_GT(e.rays_on_surface, 300u);
  EXPECT_EQ(e.rays_through, 0u);
}

TEST(ViewEvidence, StoneThatRolledAwayIsContradicted) {
  // Narrated: the box rolled off; the rays over where it was now reach the ground, 0.5 m below
  // the top it is believed to have.
  const auto stone = box_stone();
  const Scan s = scan_down([](double, double) { return 0.0; });
  const auto e = view_evidence(stone, box_on_ground(), s.returns, s.origins);
  EXPECT_EQ(e.verdict, ViewVerdict::kContradicted) << to_string(e.verdict);
  EXPECT_GT(e.rays_through, 300u);
  EXPECT_EQ(e.rays_on_surface, 0u);
  EXPECT_NEAR(e.through_share(), 1.0, 1e-12);
}

TEST(ViewEvidence, CoveredStoneIsUnseenNotContradicted) {
  // Narrated: another stone was laid on the box (a slab at 1.0 m): the rays end on the slab, in
  // front of the box. They say nothing about it, so the verdict is "unseen", not "gone".
  const auto stone = box_stone();
  const Scan s = scan_down([](double x, double y) { return over_box(x, y) ? 1.0 : 0.0; });
  const auto e = view_evidence(stone, box_on_ground(), s.returns, s.origins);
  EXPECT_EQ(e.verdict, ViewVerdict::kUnseen) << to_string(e.verdict);
  EXPECT_GT(e.rays_short, 300u);
  EXPECT_EQ(e.rays_through + e.rays_on_surface, 0u);
}

TEST(ViewEvidence, PoseOffByTheStonesWidthIsContradictedAndSmallErrorsAreNot) {
  // The box is at x = 0; a belief 0.9 m off puts most of it over bare ground (rays through it);
  // one 2 cm off is within the margin.
  const auto stone = box_stone();
  const Scan s = scan_down([](double x, double y) { return over_box(x, y) ? 0.5 : 0.0; });
  EXPECT_EQ(view_evidence(stone, box_on_ground(0.9), s.returns, s.origins).verdict,
            ViewVerdict::kContradicted);
  const auto near = view_evidence(stone, box_on_ground(0.02), s.returns, s.origins);
  EXPECT_EQ(near.verdict, ViewVerdict::kSeen);
  EXPECT_LT(near.through_share(), 0.1);
}

TEST(ViewEvidence, ReturnsWithNoKnownOriginAreIgnoredAndBadOriginsAreRefused) {
  const auto stone = box_stone();
  Scan s = scan_down([](double, double) { return 0.0; });
  const std::vector<RayOrigin> none;
  EXPECT_EQ(view_evidence(stone, box_on_ground(), s.returns, none).rays_near, 0u);
  // Returns whose origin is unknown (a non-finite origin) say nothing.
  const std::vector<RayOrigin> unknown{{0, model::Vector3::Constant(std::nan(""))}};
  EXPECT_EQ(view_evidence(stone, box_on_ground(), s.returns, unknown).rays_near, 0u);
  std::vector<RayOrigin> past_end{{s.returns.size() + 1, model::Vector3(0, 0, 3)}};
  // The assertion hook's message, on stderr where the death test reads it.
  const auto to_stderr = [](std::string_view, int, std::string_view, std::string_view message) {
    std::fprintf(stderr, "%.*s\n", int(message.size()), message.data());
    std::abort();
  };
  EXPECT_DEATH(
      {
        set_assertion_handler(to_stderr);
        view_evidence(stone, box_on_ground(), s.returns, past_end);
      },
      "ray origins");
}

}  // namespace
}  // namespace drystone::perception
