#pragma once
/// @file placement_planner.hpp
/// The geometric planner (paper 3.3): given the inventory's attributes, the terrain, the target
/// wall and the as-built stones, find where and how to place the next stone. Cheap checks first,
/// expensive ones only on the few survivors:
///   rim candidates -> FPFH kNN matches against every stone edge -> poses (edge tangent to the
///   rim, a stone face on the target face, both orientations) -> stability and fit heuristics
///   (d/h, exposed top normal, interpenetration, protrusion) -> ICP refinement against the
///   surroundings and the goal surface -> best N by ICP score -> ODE settle validation (in
///   parallel) -> scoring (gap volume under the stone + volume between its face and the target).
///
/// Frames: site. Units: SI. Deterministic for the same inputs (the physics is deterministic and
/// candidates are processed in a fixed order whatever the thread count).
/// Thread-safety: plan() is const and uses `threads` worker threads internally.

#include "drystone/physics/settle.hpp"
#include "drystone/planner/search_space.hpp"
#include "drystone/planner/stone_attributes.hpp"
#include "drystone/planner/wall_geometry.hpp"

#include <map>
#include <optional>
#include <string>
#include <vector>

namespace drystone::planner {

struct PlannerSettings {
  SearchSpaceSettings search{};
  int knn{10};  ///< matches per candidate rim point (paper: k about 10)
  /// FPFH radius for the rim points; must equal AttributeSettings::fpfh_radius_m.
  double fpfh_radius_m{0.18};
  /// Heuristics (paper eq. 1 and 2) and fit tolerances.
  double min_horizontal_vertical_ratio{0.5};
  double min_top_normal_up{0.7};      ///< n_g . n > this
  double min_top_normal_inward{0.0};  ///< n_w . n >= this
  double max_penetration_before_icp_m{0.06};
  double max_penetration_m{0.03};
  double max_protrusion_m{0.04};      ///< beyond a target face
  double max_end_protrusion_m{0.15};  ///< beyond the wall's end planes
  /// Double-faced wall: the room a face stone leaves before the other face must be at most
  /// through_stone_tolerance_m (it is a through stone) or at least min_opposite_slot_m (another
  /// face stone fits there); anything between is a slot no stone fills.
  double through_stone_tolerance_m{0.08};
  double min_opposite_slot_m{0.35};
  /// The seat search pushes a pose in until its most outward point on the rim's own face is on
  /// that face. Off (the library default, which the controller's runs until session 33 used): the
  /// larger protrusion of both faces is used, which pushes a stone sticking out of the far face
  /// further out of it. On in wall_building_settings (paper-wall seeds 1-3: the same walls).
  bool push_by_near_face{false};
  /// Centred through stones (not in the paper): a stone that, set against its face, leaves up to
  /// twice through_stone_tolerance_m before the other face is moved across by half that room,
  /// so that it reaches within through_stone_tolerance_m of both faces and binds them. Without
  /// it a stone 8-16 cm narrower than the wall is a "slot no stone fills" and is refused (the
  /// big stones of paper-wall, 0.9-1.03 m across in a 1.0-1.2 m wall). Off by default.
  bool centre_through_stones{false};
  /// With centre_through_stones: a centred through stone may stand back up to this far from
  /// each face (m); it is then moved across when it leaves up to twice this before the other
  /// face, and counts as a through stone. At most through_stone_tolerance_m (the default, 0):
  /// only stones 8-16 cm narrower than the wall. 0.12 takes the big paper-wall stones that
  /// leave 17-30 cm in the 1.2 m base.
  double centred_through_max_gap_m{0.0};
  /// Long through stones (not in the paper): a stone up to 2 max_protrusion_m longer than the
  /// wall is thick, which pushed onto its face would stick out of the other face beyond the
  /// tolerance, is moved back so that it stands equally proud of both faces. Off by default.
  bool balance_long_through_stones{false};
  /// A slot the other face's stones already fill (the upper surface in its middle at least at
  /// the stone's mid-height) does not count: the stone closes against them. Off: not yet measured
  /// on its own (the one 3-seed run had a scoring bug, since fixed).
  bool fill_filled_slots{false};
  /// Joints along a face (not in the paper): the opening a face stone leaves to its neighbour
  /// or the wall end must be at most joint_tolerance_m or at least min_joint_slot_m (0: off).
  /// A stone is a face stone on a side when it comes within covered_face_m of that face; a
  /// neighbour is what rises joint_neighbour_rise_m above the stone's underside.
  double joint_tolerance_m{0.08};
  double min_joint_slot_m{0.0};
  /// Snug joints (not in the paper): a face stone must close against the stone beside it on
  /// that face, or the wall end, on at least one side: the opening there is at most
  /// snug_joint_max_m (verdict joint_gap). A course then grows from its ends and leaves one
  /// opening per face to close, not several of chance widths (paper-wall seed 1's first course
  /// had joints of 20, 25 and 55 cm on one face). 0: off.
  double snug_joint_max_m{0.0};
  /// When a step finds nothing with the joint rules above (min_joint_slot_m, snug_joint_max_m),
  /// it is planned again without them (stage count relaxed_joint_rules 1): late in a wall the
  /// rules keep out stones that would still stand and cover the face. Off by default.
  bool relax_joint_rules_when_stuck{false};
  /// When a step finds nothing even so, it is planned again without the opposite-face slot
  /// rule (min_opposite_slot_m; stage count relaxed_slot_rule 1): a face stone that leaves a
  /// slot no stone fills still covers its own face, where the alternative is to stop the
  /// wall with stones left. Off by default.
  bool relax_slot_rule_when_stuck{false};
  /// When a step finds nothing even so, it is planned once more (with the rules and the
  /// relaxations above) on a wider search: knn, seat_tries and max_icp_candidates times this,
  /// course_candidate_spacing_m divided by it (stage count wider_search 1). 1: off (default). At
  /// 3, greedy paper-wall seeds 4-9 placed 26.3 on average against 26.0, at the same heights,
  /// with up to 7 minutes per stuck step (docs/status.md, session 40).
  int stuck_search_factor{1};
  /// Holes no stone left fits (not in the paper): the rim surface is also closed over valleys
  /// narrower than this fraction of the smallest extent of the slimmest available stone
  /// (SurfaceMap::closed with a radius of half that, when it exceeds
  /// search.gap_closing_radius_m). A joint left in a course that no stone can go down into
  /// counts as full, and the band starts above it instead of at its bottom; the pose is still
  /// seated on the real surface. 0: off (the library default). wall_building_settings (so
  /// `drystone plan` and the controller) uses 0.9: greedy paper-wall seeds 1-3 placed
  /// 30 / 27 / 27 against 28 / 27 / 23, and with the search 34 / 27 / 27, all at 0.75 m; the
  /// 6-stone simulate 6 of 6 (5 without); at 0.8 and 1.0 the gain did not hold (docs/status.md,
  /// sessions 34-36).
  double gap_closing_inventory_fraction{0.0};
  double covered_face_m{0.10};
  double joint_neighbour_rise_m{0.10};
  /// Stones are posed with their most outward point this far inside the face; negative: proud of
  /// it (at most max_protrusion_m), so that more of a rounded face lies within the report's
  /// 10 cm "covered" band.
  double face_inset_m{0.01};
  double min_other_face_down{0.5};  ///< the non-face side of the edge must point down
  /// Besides the paper's pose (edge on the rim, face on the target face), also try the pose with
  /// the edge's other face (the bed) turned level and the face yawed onto the target face.
  bool level_beds{true};
  /// Course poses (not in the paper): every available stone is also tried at the candidates
  /// (thinned to course_candidate_spacing_m per face) with a principal axis along the wall, its
  /// flattest downward face levelled and its most outward face on the target face, as a mason
  /// lays stretchers and headers; they go through the same seat search, heuristics, ICP and
  /// physics as the edge poses.
  bool course_poses{true};
  double course_candidate_spacing_m{0.45};
  /// Cheap before expensive: heuristic survivors are ranked by their score before ICP and only
  /// the best max_icp_candidates are refined: first at most max_icp_per_stone of each stone,
  /// then, if that leaves room (a small inventory), the next best of any stone.
  int max_icp_candidates{48};
  /// When no low candidate fits, the candidate band above the band base (the lowest rim point
  /// unless search.band_base_quantile) is widened step by step (x2, x4, then unlimited), at
  /// most to this height, m.
  double max_candidate_band_m{1e9};
  int max_icp_per_stone{4};
  /// Pose adjustment before the heuristics, as a mason would: push the stone in until its most
  /// outward point is on the target face, then slide it along the rim (at most max_slide_m) to
  /// the nearest place where, set down onto what lies below, it rises at most max_rise_m.
  double max_slide_m{0.7};
  double slide_step_m{0.025};
  double max_inward_shift_m{0.30};
  double max_rise_m{1.0};  ///< lift needed to clear what lies below, at the chosen slide
  /// Seats tried per pose (not in the paper): the heuristics run on the best seat along the
  /// slide, then on the next best ones (at least seat_separation_m apart) until one passes.
  int seat_tries{4};
  double seat_separation_m{0.10};
  /// plan()'s avoid_positions: a pose whose stone origin lies within this distance of one of
  /// them is rejected (stage "avoided"), m.
  double avoid_radius_m{0.3};
  /// Snug seats (not in the paper): the first seats tried are the two ends of the run of slide
  /// positions at the lowest seat height (within snug_tolerance_m), i.e. tight against the
  /// neighbour on either side, nearer end first; then the rest by least lift.
  bool snug_seats{true};
  double snug_tolerance_m{0.01};
  /// Static support check before physics (not in the paper): the stone's centre of mass must
  /// project inside the convex hull of its contact points (samples within contact_band_m of
  /// the upper surface) by at least support_margin_m; a stone resting on one point would roll.
  double contact_band_m{0.02};
  double support_margin_m{0.03};
  /// ICP refinement.
  double icp_max_correspondence_m{0.05};
  int icp_iterations{15};
  double min_icp_inlier_fraction{0.05};
  /// Candidates kept for physics after sorting by ICP score.
  int max_physics_candidates{12};
  /// Rounds before a band gives up (not in the paper): when every physics candidate of a round
  /// fails, the next max_icp_candidates heuristic survivors are refined and the best
  /// max_physics_candidates not yet simulated (of those and the earlier rounds' rest) are
  /// simulated. 1: a single round.
  int physics_rounds{3};
  /// Physics validation; a placed stone may shift up to 3 cm when a heavy stone lands on it.
  physics::SettleParameters settle{.max_placed_translation_m = 0.03};
  /// Seating by physics: a candidate that came to rest beyond the settle limits, but within
  /// these, without disturbing a placed stone, is re-validated from its rest pose (which must
  /// pass the protrusion and penetration checks) and, if stable there, kept at that pose.
  /// Whole-wall check (not in the paper): the best stable candidate, at its settled pose, is
  /// simulated for whole_wall_check_s with every placed stone dynamic (those the as-built
  /// reconciliation holds fixed too); if a stone (the
  /// candidate, or one that stands still without it) moves more than
  /// whole_wall_max_translation_m, the next best is checked. 0 s: off (default: at 3 s / 2 cm it
  /// ended paper-wall seeds 2 and 3 at 18 and 17 stones, "every stable candidate moved the wall",
  /// against 24 and 25 without it; with weight_face_cover 0.5 it made all three seeds stable).
  double whole_wall_check_s{0.0};
  double whole_wall_max_translation_m{0.02};
  /// The whole-wall check also refuses a candidate that, over the last whole_wall_late_window_s
  /// of it, still moves more than this (it crept under whole_wall_max_translation_m but has not
  /// come to rest; stage count whole_wall_still_moving). 0 m: off (default). Paper-wall seed 3 in
  /// session 40: a stone that moved under 2 cm in the 3 s check moved 0.27 m in the next step's
  /// reconciliation, and the build ended 2 stones later with every candidate moving the wall.
  double whole_wall_max_late_translation_m{0.0};
  double whole_wall_late_window_s{0.5};
  /// As-built reconciliation (not in the paper): before the physics validation the placed
  /// stones are simulated together, every one dynamic, for this long, and the candidates are
  /// validated against them at their rest poses; disturbance is then measured from there. A
  /// measured as-built pose (ICP of a reconstructed mesh) sinks into or floats above its
  /// neighbours by millimetres, and a stone that settles by itself in the validation world made
  /// every candidate near it fail as "disturbed_placed" (12-stone simulate: "placed stones
  /// disturbed: stone_002 x8", and the build ended at 6). The search space keeps the measured
  /// poses. Placements from `drystone plan` are already at rest and barely move. 0 s: off.
  double reconcile_as_built_s{2.0};
  /// A stone that moves more than this in the reconciliation is held fixed at its measured pose
  /// in the settle validation (physics::PlacedStone::hold_fixed; never "disturbed"): the model
  /// cannot hold it up there, the rescan saw it there (12-stone simulate: the reconciliation
  /// moved a stone by up to 8 cm).
  double reconcile_hold_beyond_m{0.03};
  /// Once stones are held fixed, the others settle again from their measured poses against the
  /// held ones (static), until no more stone has to be held: otherwise a neighbour settled
  /// while a held stone moved away is pushed by it, back at its measured pose, in every
  /// validation world (12-stone simulate: "disturbed" x8, the build ended).
  bool reconcile_resettle_after_hold{true};
  /// A stone that, from its reconciled pose, still moves more than this in a further run as
  /// long as a settle validation (settle.max_time_s, the held stones static, no candidate) is
  /// held fixed at its measured pose too: any candidate near it would be blamed for its motion
  /// ("disturbed_placed"). 0 m: off.
  double reconcile_hold_still_moving_m{0.0};
  /// The reconciliation's physics world: settle.world with these instead, when > 0 (a slow
  /// push-out and a damped motion, for measured poses a few centimetres into each other). Off:
  /// on the 12-stone simulate's replay a 0.05 m/s push-out still let a stone move 0.55 m.
  double reconcile_max_correcting_speed_m_s{0.0};
  double reconcile_linear_damping{0.0};   ///< fraction of linear velocity removed per step
  double reconcile_angular_damping{0.0};  ///< fraction of angular velocity removed per step
  /// Robustness check (not in the paper): the machine sets a stone down within about a
  /// centimetre and a degree of the planned pose, and a stone balanced on a ridge rolls off
  /// from there (measured in `drystone simulate`: 0.47 m right after a release 1 cm off). The
  /// best stable candidate is validated again from its planned pose (site_T_stone, where the
  /// machine lets it go; not the settled one) shifted by robust_offset_m along +-x and +-y of the
  /// site and lifted by robust_drop_m (so that the shift does not push it into a neighbour); unless
  /// all four come to rest within the settle limits (and the tilted starts of robust_tilt_rad), the
  /// next best is checked, then the next rounds' candidates. When none passes, the most robust
  /// stable one is placed all the same (stage `robust` 0; see robust_min_stable_share), unless
  /// robust_required (then kAllUnstable). 0 m: off (default).
  double robust_offset_m{0.0};
  double robust_drop_m{0.02};
  /// With the robustness check on, the planned pose is also tilted by this much about the site's
  /// x and y axes through the centre of mass (both ways, lifted by robust_drop_m): the planner
  /// sees the stone's reconstruction, whose underside is not the real stone's, and the machine
  /// holds it to a degree or two (in-grapple ICP). 6-stone simulate: stone_000's model settled
  /// from its planned pose, every 2 deg tilt of it tipped 27-30 deg, and the real stone released
  /// there tipped 28 deg and slid 0.35 m (its shifted starts failed too). 0: off.
  double robust_tilt_rad{0.0};  ///< site-file key robust_tilt_deg
  bool robust_required{false};
  /// When no candidate of any round is robust, a fragile one is placed only if at least this
  /// share of its shifted and tilted starts came to rest; the one with the largest share wins,
  /// then the best score. 0: any (the best score). A 40-stone simulate placed fragile stones
  /// with 1-3 of 8 starts at rest on its upper courses: each fell as the jaws opened, and the
  /// wall came down around them.
  double robust_min_stable_share{0.0};
  bool reseat_in_physics{true};
  double max_reseat_translation_m{0.25};
  double max_reseat_rotation_rad{0.45};
  /// Scoring weights (lower score is better): mean gap under the stone and mean gap between the
  /// stone and the target face over the stone's extent on that face.
  double weight_under_gap{1.0};
  double weight_face_gap{1.0};
  /// Per metre of the stone's underside above the band base (the lowest rim point unless
  /// search.band_base_quantile): keeps the courses level.
  double weight_height{0.3};
  /// Per metre between the stone's top and the top of a neighbour standing beside it on the
  /// same face: courses come out level, so the next course finds a level bed.
  double weight_course_step{0.3};
  /// Subtracted per m^2 of target face (either face) the stone covers where the wall does not
  /// yet: cells above the current upper surface that its surface comes within covered_face_m of
  /// (the report's "covered"). Favours big face and through stones. 0: off (default). 0.5 with
  /// the whole-wall check, paper-wall seeds 1-3: 26 / 19 / 21 placed, all stable, wall height
  /// 0.5 / 0.5 / 0 m (docs/status.md). 0.5 in wall_building_settings; the 6-stone simulate run
  /// of session 11 then met a turned stone whose multi-start ICP picked a wrong pose (0.20 m /
  /// 170 deg), and the controller kept 0 until session 33 (the turned stones' fits are settled by
  /// the rays since session 31; its 6-stone run with it found 3 of 3 within 1 cm / 1.6 deg).
  double weight_face_cover{0.0};
  /// Paired face stones (not in the paper): per metre between a face stone's depth into the
  /// wall and its target depth: half the wall's thickness there where the other face is still
  /// open, so that thick stones go where the wall is wide and each leaves the other face a slot
  /// the inventory fills; the room to the other face's stones where they already stand behind
  /// it, so that the stone fills their slot. Through stones pay nothing. 0: off (default, and
  /// in `drystone plan`). 1.0 with plan's defaults, paper-wall seeds 1-3: 31 / 21 / 33 placed
  /// (28 / 25 / 31 without), wall height 0.5 / 0.75 / 0.75 m (0.75 / 0.75 / 0.5), face
  /// deviation p95 0.101 / 0.150 / 0.136 m (0.126 / 0.140 / 0.083): mixed (docs/status.md,
  /// sessions 17 and 18).
  double weight_pair_depth{0.0};
  double scoring_cell_m{0.04};
  int threads{2};
};

/// The settings walls are built with, by `drystone plan` and (with its robustness check on top)
/// by `drystone simulate`: the library defaults above (the paper's search, heuristics and
/// physics) plus the additions measured on paper-wall, none of them in the paper. Stones 2 cm
/// proud of the face (face_inset_m -0.02: more of each rounded face within the report's 10 cm
/// "covered" band); the whole wall checked for every placement (3 s; session 7); face stones
/// snug against a neighbour or the wall end on one side (within 15 cm), the other side closed
/// or at least 45 cm open; new target-face cover favoured (0.5 per m^2; session 11); a stuck
/// step planned again without the joint rules (session 14), then without the opposite-face slot
/// rule (session 16); the push onto the face measured on the rim's own face (session 17); gap
/// closing at 0.9 of the slimmest stone left (sessions 34-36).
/// Greedy `plan`, paper-wall seed 1: 28 of 40 placed, 0.75 m; with the library defaults and
/// simulate's robustness check 20 placed, 0 m, the courses left open below stones stacked up to
/// 1.8 m (session 33). Sessions' figures: docs/status.md.
PlannerSettings wall_building_settings();

enum class PlanStatus {
  kPlaced,          ///< a best placement was found
  kInventoryEmpty,  ///< no stone left to place
  kNoCandidate,     ///< no rim candidate or no descriptor match
  kAllRejected,     ///< every pose failed the geometric heuristics or ICP
  kAllUnstable,     ///< every remaining candidate failed the physics validation
};
const char* to_string(PlanStatus status);

struct CandidateMetrics {
  double icp_fitness_m2{0.0};
  double under_gap_m{0.0};
  double face_gap_m{0.0};
  double height_m{0.0};       ///< underside above the band base (the height term of the score)
  double course_step_m{0.0};  ///< mean |top - neighbour's top| over the neighbours beside it
  double face_cover_m2{0.0};  ///< new target-face cover (computed only with weight_face_cover)
  /// |face stone's depth - half the wall thickness| (computed only with weight_pair_depth)
  double pair_depth_mismatch_m{0.0};
  double score{0.0};
  physics::SettleStatus settle{physics::SettleStatus::kDidNotSettle};
};

struct Placement {
  std::size_t stone_index{0};  ///< into the attributes list given to plan()
  std::string stone_id;
  model::Transform site_T_stone{model::Transform::Identity()};          ///< planned (after ICP)
  model::Transform settled_site_T_stone{model::Transform::Identity()};  ///< after ODE settling
  std::size_t rim_index{0};
  CandidateMetrics metrics;
};

/// A place that failed on the machine for one stone only (no grasp of it works there): that
/// stone is not proposed within avoid_radius_m of `position` (site frame, m) again; other
/// stones may be.
struct StoneAvoid {
  std::size_t stone{0};  ///< index into the attributes
  model::Vector3 position{model::Vector3::Zero()};
};

struct PlanResult {
  PlanStatus status{PlanStatus::kNoCandidate};
  std::vector<Placement> ranked;  ///< best first; empty unless kPlaced
  /// Candidates left after each stage, in order (rim_points, candidates, matches,
  /// course_poses, poses, heuristics, preranked, icp, physics_input, reconcile_mm (the largest
  /// movement in the as-built reconciliation, mm), reconcile_held (stones held at their
  /// measured pose), physics_rounds, reseated, stable, robust_checked, whole_wall_checked; the
  /// last two and the reconcile ones only when on); preranked, icp and physics_input are summed
  /// over the rounds.
  std::vector<std::pair<std::string, std::size_t>> stage_counts;
  /// Why poses were rejected in the heuristics stage (too_far_out: the push onto the face would
  /// exceed max_inward_shift_m; no_seat: no slide within max_rise_m; ratio, protrusion,
  /// end_protrusion, blocks_opposite_face, penetration, support, top_normal)
  /// and after ICP (icp_failed, icp_penetration), and in physics (the settle status names).
  std::map<std::string, std::size_t> rejections;
  std::string reason;  ///< human-readable, for kNo*/kAll* statuses
};

/// One line of the candidates each stage left and why the others were rejected, for logs:
/// "stage=count ...; rejected: reason=count ..." in the planner's stage order.
std::string stage_summary(const PlanResult& result);

/// The heuristics and score of one given pose (PlacementPlanner::check_pose).
struct PoseCheck {
  /// "pass" or the first failed heuristic: ratio (eq. 1), protrusion, end_protrusion,
  /// blocks_opposite_face, penetration, support, top_normal (eq. 2).
  std::string verdict;
  RimPoint rim;               ///< the rim point the checks referred to
  double penetration_m{0.0};  ///< deepest sample below the upper surface (> 0: into it)
  double protrusion_m{0.0};   ///< largest hull protrusion beyond a target face (> 0: outside)
  CandidateMetrics metrics;   ///< under_gap_m, face_gap_m, height_m and score (no ICP, no physics)
};

class PlacementPlanner {
 public:
  PlacementPlanner(const WallGeometry& wall, const model::Heightfield& terrain,
                   PlannerSettings settings = {});

  /// Plans the next stone among `available` (indices into `attributes`) given the as-built wall.
  /// `avoid_positions` (site frame, m): places already tried that failed on the machine (a held
  /// stone met an obstacle there); no pose within avoid_radius_m of one is proposed again.
  /// `avoid_for_stone`: the same for one stone each.
  PlanResult plan(const std::vector<StoneAttributes>& attributes,
                  std::span<const std::size_t> available,
                  std::span<const physics::PlacedStone> placed,
                  std::span<const model::Vector3> avoid_positions = {},
                  std::span<const StoneAvoid> avoid_for_stone = {}) const;

  /// Runs the stability and fit heuristics and the scoring on a pose exactly as given (no
  /// adjustment, ICP or physics), against the rim point on the nearer face at the stone's
  /// position along the wall: for tests, and for an operator asking "why not here?".
  /// DEMAND: stone < attributes.size().
  PoseCheck check_pose(const std::vector<StoneAttributes>& attributes, std::size_t stone,
                       const model::Transform& site_T_stone,
                       std::span<const physics::PlacedStone> placed) const;

  const PlannerSettings& settings() const { return settings_; }

 private:
  /// The placed stones as the physics stages see them (computed once per plan(), on first
  /// use): reconciled (see reconcile_as_built_s) or as given, and which of them move in the
  /// whole-wall baseline without any candidate.
  struct PhysicsBaseline {
    std::vector<physics::PlacedStone> placed;
    std::vector<char> moving_anyway;   ///< filled only with the whole-wall check on
    double max_reconcile_m{0.0};       ///< largest movement in the reconciliation
    std::size_t held_fixed{0};         ///< stones held at their measured pose
    std::size_t held_still_moving{0};  ///< of those, held because they kept moving
    std::string most_reconciled_id;
  };
  /// The closing radius of the rim surface: search.gap_closing_radius_m, or half
  /// gap_closing_inventory_fraction of the slimmest available stone's smallest extent if larger.
  double rim_closing_radius(const std::vector<StoneAttributes>& attributes,
                            std::span<const std::size_t> available) const;
  const PhysicsBaseline& physics_baseline(std::optional<PhysicsBaseline>& cache,
                                          std::span<const physics::PlacedStone> placed) const;
  PlanResult plan_in_band(const SearchSpace& space, const SurfaceMap& surface,
                          const std::vector<StoneAttributes>& attributes,
                          std::span<const std::size_t> available,
                          std::span<const physics::PlacedStone> placed,
                          std::span<const model::Vector3> avoid_positions,
                          std::span<const StoneAvoid> avoid_for_stone,
                          std::optional<PhysicsBaseline>& baseline) const;

  const WallGeometry& wall_;
  const model::Heightfield& terrain_;
  PlannerSettings settings_;
};

}  // namespace drystone::planner
