#pragma once
/// @file stone_generator.hpp
/// Procedural quarry boulders and the on-disk inventory format.
///
/// A generated stone is a rounded, irregular convex-ish block: the intersection of 6 box-like and
/// 3-8 random corner-cutting half-spaces around a box of random aspect ratio, evaluated as a smooth
/// (p-norm) minimum so that edges are rounded off, plus low-amplitude seeded surface noise. It is
/// sampled radially on a subdivided icosahedron, so the mesh is always closed, manifold and
/// outward oriented, then scaled so that its mass (at the given density) is exactly the drawn mass.
///
/// Masses follow a Beta(2, 2.97) distribution scaled to [mass_min, mass_max]: for the defaults
/// (230-1548 kg) the mean is 760 kg, as in the paper's inventory. Stone i depends only on
/// (seed, i), so a larger count extends a smaller one with the same seed.

#include "drystone/model/stone.hpp"

#include <cstdint>
#include <filesystem>
#include <vector>

namespace drystone::model {

/// The box a stone is cut from has half-extents 1 : middle : short, each ratio drawn uniformly
/// from its range. The rounding and the corner cuts shorten the long axis most, so the finished
/// stone's bounding box is chunkier than its box: the defaults (the original quarry blocks) give
/// bounding-box ratios middle/long 0.83 and short/long 0.62 (medians over paper-wall's 40 stones),
/// where the 132 real stones of stonepacking3d have 0.69 and 0.39.
struct StoneShapeRanges {
  double middle_ratio_min{0.55};
  double middle_ratio_max{0.95};
  double short_ratio_min{0.38};
  double short_ratio_max{0.78};

  /// Throws std::invalid_argument naming the range unless 0 < min <= max <= 1 for both.
  void validate() const;
};

struct StoneGeneratorSettings {
  std::size_t count{40};
  std::uint64_t seed{1};
  double mass_min_kg{230.0};
  double mass_max_kg{1548.0};
  double density_kg_m3{kGneissDensity_kg_m3};
  int subdivision_level{4};  ///< icosphere level: 4 -> 2562 vertices, 5120 faces
  std::string id_prefix{"stone_"};
  StoneShapeRanges shape{};

  /// Throws std::invalid_argument naming the field for count == 0, masses <= 0 or min > max,
  /// density <= 0, a subdivision level outside [1, 6], or a shape range outside (0, 1].
  void validate() const;
};

/// Generates one stone of exactly `mass_kg` from `seed` (its shape depends only on the seed and
/// the shape ranges).
Stone generate_stone(std::string id, double mass_kg, std::uint64_t seed, double density_kg_m3,
                     int subdivision_level = 4, const StoneShapeRanges& shape = {});

/// Generates stone number `index` of the inventory described by the settings (its id, mass and
/// shape depend only on seed and index). Settings are not validated here.
Stone generate_stone_at(const StoneGeneratorSettings& settings, std::size_t index);

/// Generates the inventory described by the settings (validated first).
std::vector<Stone> generate_stones(const StoneGeneratorSettings& settings);

/// One row of inventory.json.
struct InventoryEntry {
  std::string id;
  std::filesystem::path file;  ///< relative to the inventory directory
  double mass_kg{0.0};
  double volume_m3{0.0};
  Vector3 extents_m{Vector3::Zero()};
  double density_kg_m3{kGneissDensity_kg_m3};
};

/// Writes DIR/<id>.ply (canonical frame, binary PLY) for every stone and DIR/inventory.json.
/// Creates DIR. Every file is written atomically.
std::vector<InventoryEntry> write_inventory(const std::filesystem::path& directory,
                                            const std::vector<Stone>& stones);

/// Reads DIR/inventory.json and every mesh it names; throws naming the file and field on error.
std::vector<Stone> read_inventory(const std::filesystem::path& directory);

}  // namespace drystone::model
