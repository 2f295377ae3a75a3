// The `perception:` section of a site file. Strict like the site loader: unknown keys and wrong
// types are errors that name the file and the dotted field, so a typo never silently falls back
// to a default.
#include "drystone/perception/params.hpp"

#include "drystone/model/errors.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>

namespace drystone::perception {
namespace {

std::string fmt(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

// One table entry per key: how to read it into the struct.
using Reader = std::function<void(const YAML::Node&, const std::string& field)>;

struct Section {
  std::map<std::string, Reader> keys;
};

template <typename T>
T scalar(const YAML::Node& node, const std::string& where) {
  if (!node.IsScalar()) throw InputError(where + ": expected a scalar");
  try {
    return node.as<T>();
  } catch (const YAML::Exception&) {
    throw InputError(where + ": wrong type (got '" + node.Scalar() + "')");
  }
}

Section map_section(MapParams& p) {
  Section s;
  auto d = [&](const char* key, double& v) {
    s.keys[key] = [&v](const YAML::Node& n, const std::string& w) { v = scalar<double>(n, w); };
  };
  auto deg = [&](const char* key, double& v) {
    s.keys[key] = [&v](const YAML::Node& n, const std::string& w) {
      v = scalar<double>(n, w) * kDegToRad;
    };
  };
  d("voxel_size_m", p.voxel_size_m);
  d("min_range_m", p.min_range_m);
  d("max_range_m", p.max_range_m);
  d("self_filter_margin_m", p.self_filter_margin_m);
  s.keys["anchor_to_prior_mean"] = [&p](const YAML::Node& n, const std::string& w) {
    p.anchor_to_prior_mean = scalar<bool>(n, w);
  };
  s.keys["register_scans"] = [&p](const YAML::Node& n, const std::string& w) {
    p.register_scans = scalar<bool>(n, w);
  };
  d("registration_voxel_m", p.registration_voxel_m);
  d("registration_max_correspondence_m", p.registration_max_correspondence_m);
  s.keys["registration_max_iterations"] = [&p](const YAML::Node& n, const std::string& w) {
    p.registration_max_iterations = scalar<int>(n, w);
  };
  s.keys["normal_neighbours"] = [&p](const YAML::Node& n, const std::string& w) {
    p.normal_neighbours = scalar<int>(n, w);
  };
  d("registration_crop_margin_m", p.registration_crop_margin_m);
  d("prior_translation_sigma_m", p.prior_translation_sigma_m);
  deg("prior_rotation_sigma_deg", p.prior_rotation_sigma_rad);
  d("max_correction_translation_m", p.max_correction_translation_m);
  deg("max_correction_rotation_deg", p.max_correction_rotation_rad);
  d("inlier_distance_m", p.inlier_distance_m);
  d("min_overlap_fraction", p.min_overlap_fraction);
  s.keys["min_scan_points"] = [&p](const YAML::Node& n, const std::string& w) {
    p.min_scan_points = scalar<std::size_t>(n, w);
  };
  return s;
}

Section detection_section(DetectionParams& p) {
  Section s;
  auto d = [&](const char* key, double& v) {
    s.keys[key] = [&v](const YAML::Node& n, const std::string& w) { v = scalar<double>(n, w); };
  };
  auto z = [&](const char* key, std::size_t& v) {
    s.keys[key] = [&v](const YAML::Node& n, const std::string& w) {
      v = scalar<std::size_t>(n, w);
    };
  };
  d("tile_size_m", p.tile_size_m);
  d("ground_distance_m", p.ground_distance_m);
  s.keys["ground_max_tilt_deg"] = [&p](const YAML::Node& n, const std::string& w) {
    p.ground_max_tilt_rad = scalar<double>(n, w) * kDegToRad;
  };
  s.keys["ransac_iterations"] = [&p](const YAML::Node& n, const std::string& w) {
    p.ransac_iterations = scalar<int>(n, w);
  };
  z("min_tile_points", p.min_tile_points);
  d("max_tile_step_m", p.max_tile_step_m);
  d("max_below_fraction", p.max_below_fraction);
  d("cluster_tolerance_m", p.cluster_tolerance_m);
  z("min_cluster_points", p.min_cluster_points);
  z("max_cluster_points", p.max_cluster_points);
  d("min_object_height_m", p.min_object_height_m);
  d("max_object_extent_m", p.max_object_extent_m);
  d("association_max_distance_m", p.association_max_distance_m);
  d("association_size_weight", p.association_size_weight);
  return s;
}

Section reconstruction_section(ReconstructionParams& p) {
  Section s;
  auto d = [&](const char* key, double& v) {
    s.keys[key] = [&v](const YAML::Node& n, const std::string& w) { v = scalar<double>(n, w); };
  };
  auto f = [&](const char* key, float& v) {
    s.keys[key] = [&v](const YAML::Node& n, const std::string& w) { v = scalar<float>(n, w); };
  };
  auto i = [&](const char* key, int& v) {
    s.keys[key] = [&v](const YAML::Node& n, const std::string& w) { v = scalar<int>(n, w); };
  };
  s.keys["roi_center_grapple_m"] = [&p](const YAML::Node& n, const std::string& w) {
    if (!n.IsSequence() || n.size() != 3) throw InputError(w + ": expected [x, y, z]");
    for (int k = 0; k < 3; ++k)
      p.roi_center_grapple_m[k] = scalar<double>(n[k], w + "[" + std::to_string(k) + "]");
  };
  d("roi_radius_m", p.roi_radius_m);
  d("self_filter_margin_m", p.self_filter_margin_m);
  d("voxel_size_m", p.voxel_size_m);
  i("outlier_neighbours", p.outlier_neighbours);
  d("outlier_stddev", p.outlier_stddev);
  i("normal_neighbours", p.normal_neighbours);
  i("poisson_depth", p.poisson_depth);
  f("poisson_point_weight", p.poisson_point_weight);
  f("poisson_samples_per_node", p.poisson_samples_per_node);
  d("trim_distance_m", p.trim_distance_m);
  d("trim_keep_near_grapple_m", p.trim_keep_near_grapple_m);
  s.keys["project_onto_grapple"] = [&p](const YAML::Node& n, const std::string& w) {
    p.project_onto_grapple = scalar<bool>(n, w);
  };
  d("project_onto_grapple_inset_m", p.project_onto_grapple_inset_m);
  s.keys["max_hole_edges"] = [&p](const YAML::Node& n, const std::string& w) {
    p.max_hole_edges = scalar<std::size_t>(n, w);
  };
  s.keys["poisson_retry_depths"] = [&p](const YAML::Node& n, const std::string& w) {
    if (!n.IsSequence()) throw InputError(w + ": expected a list of octree depths, e.g. [8]");
    p.poisson_retry_depths.clear();
    for (std::size_t k = 0; k < n.size(); ++k)
      p.poisson_retry_depths.push_back(scalar<int>(n[k], w + "[" + std::to_string(k) + "]"));
  };
  s.keys["min_points"] = [&p](const YAML::Node& n, const std::string& w) {
    p.min_points = scalar<std::size_t>(n, w);
  };
  d("density_kg_m3", p.density_kg_m3);
  return s;
}

Section refinement_section(RefinementParams& p) {
  Section s;
  auto d = [&](const char* key, double& v) {
    s.keys[key] = [&v](const YAML::Node& n, const std::string& w) { v = scalar<double>(n, w); };
  };
  auto z = [&](const char* key, std::size_t& v) {
    s.keys[key] = [&v](const YAML::Node& n, const std::string& w) {
      v = scalar<std::size_t>(n, w);
    };
  };
  z("model_samples", p.model_samples);
  d("prior_error_margin_m", p.prior_error_margin_m);
  d("ground_search_margin_m", p.ground_search_margin_m);
  d("ground_distance_m", p.ground_distance_m);
  s.keys["ground_max_tilt_deg"] = [&p](const YAML::Node& n, const std::string& w) {
    p.ground_max_tilt_rad = scalar<double>(n, w) * kDegToRad;
  };
  s.keys["ransac_iterations"] = [&p](const YAML::Node& n, const std::string& w) {
    p.ransac_iterations = scalar<int>(n, w);
  };
  d("refined_stone_margin_m", p.refined_stone_margin_m);
  d("cluster_tolerance_m", p.cluster_tolerance_m);
  z("min_cluster_points", p.min_cluster_points);
  d("max_cluster_distance_m", p.max_cluster_distance_m);
  s.keys["correspondence_schedule_m"] = [&p](const YAML::Node& n, const std::string& w) {
    if (!n.IsSequence() || n.size() == 0)
      throw InputError(w + ": expected a non-empty list of distances");
    p.correspondence_schedule_m.clear();
    for (std::size_t k = 0; k < n.size(); ++k)
      p.correspondence_schedule_m.push_back(
          scalar<double>(n[k], w + "[" + std::to_string(k) + "]"));
  };
  s.keys["max_iterations_per_stage"] = [&p](const YAML::Node& n, const std::string& w) {
    p.max_iterations_per_stage = scalar<int>(n, w);
  };
  d("inlier_distance_m", p.inlier_distance_m);
  d("min_fitness", p.min_fitness);
  z("min_scene_points", p.min_scene_points);
  d("ambiguity_margin", p.ambiguity_margin);
  s.keys["ambiguity_rotation_deg"] = [&p](const YAML::Node& n, const std::string& w) {
    p.ambiguity_rotation_rad = scalar<double>(n, w) * kDegToRad;
  };
  d("ambiguity_translation_m", p.ambiguity_translation_m);
  d("degenerate_min_eigenvalue", p.degenerate_min_eigenvalue);
  s.keys["multistart_yaw_steps"] = [&p](const YAML::Node& n, const std::string& w) {
    p.multistart_yaw_steps = scalar<int>(n, w);
  };
  z("multistart_keep", p.multistart_keep);
  s.keys["seed"] = [&p](const YAML::Node& n, const std::string& w) {
    p.seed = scalar<std::uint64_t>(n, w);
  };
  return s;
}

void read_section(const YAML::Node& node, Section section, const std::string& prefix) {
  if (!node.IsMap()) throw InputError(prefix + ": expected a mapping");
  for (const auto& kv : node) {
    const auto key = kv.first.as<std::string>();
    const auto it = section.keys.find(key);
    if (it == section.keys.end()) throw InputError(prefix + "." + key + ": unknown key");
    it->second(kv.second, prefix + "." + key);
  }
}

}  // namespace

std::string validate(const PerceptionParams& p) {
  auto positive = [](const char* field, double v) -> std::string {
    return v > 0.0 ? "" : std::string(field) + ": must be > 0 (got " + fmt(v) + ")";
  };
  auto non_negative = [](const char* field, double v) -> std::string {
    return v >= 0.0 ? "" : std::string(field) + ": must be >= 0 (got " + fmt(v) + ")";
  };
  auto fraction = [](const char* field, double v) -> std::string {
    return v >= 0.0 && v <= 1.0 ? ""
                                : std::string(field) + ": must be in [0, 1] (got " + fmt(v) + ")";
  };
  const std::string checks[] = {
      positive("map.voxel_size_m", p.map.voxel_size_m),
      positive("map.max_range_m", p.map.max_range_m),
      p.map.min_range_m >= 0.0 && p.map.min_range_m < p.map.max_range_m
          ? ""
          : "map.min_range_m: must be in [0, max_range_m) (got " + fmt(p.map.min_range_m) + ")",
      positive("map.registration_voxel_m", p.map.registration_voxel_m),
      positive("map.registration_max_correspondence_m", p.map.registration_max_correspondence_m),
      positive("map.registration_max_iterations", p.map.registration_max_iterations),
      p.map.normal_neighbours >= 3
          ? ""
          : "map.normal_neighbours: must be >= 3 (got " + fmt(p.map.normal_neighbours) + ")",
      positive("map.inlier_distance_m", p.map.inlier_distance_m),
      positive("map.prior_translation_sigma_m", p.map.prior_translation_sigma_m),
      positive("map.prior_rotation_sigma_deg", p.map.prior_rotation_sigma_rad),
      fraction("map.min_overlap_fraction", p.map.min_overlap_fraction),
      positive("detection.tile_size_m", p.detection.tile_size_m),
      positive("detection.ground_distance_m", p.detection.ground_distance_m),
      positive("detection.ransac_iterations", p.detection.ransac_iterations),
      positive("detection.cluster_tolerance_m", p.detection.cluster_tolerance_m),
      positive("detection.max_object_extent_m", p.detection.max_object_extent_m),
      fraction("detection.max_below_fraction", p.detection.max_below_fraction),
      positive("reconstruction.roi_radius_m", p.reconstruction.roi_radius_m),
      positive("reconstruction.voxel_size_m", p.reconstruction.voxel_size_m),
      p.reconstruction.poisson_depth >= 4 && p.reconstruction.poisson_depth <= 11
          ? ""
          : "reconstruction.poisson_depth: must be in [4, 11] (got " +
                fmt(p.reconstruction.poisson_depth) + ")",
      p.reconstruction.normal_neighbours >= 3
          ? ""
          : "reconstruction.normal_neighbours: must be >= 3 (got " +
                fmt(p.reconstruction.normal_neighbours) + ")",
      positive("reconstruction.trim_distance_m", p.reconstruction.trim_distance_m),
      non_negative("reconstruction.trim_keep_near_grapple_m",
                   p.reconstruction.trim_keep_near_grapple_m),
      p.reconstruction.project_onto_grapple_inset_m >= 0.0 &&
              p.reconstruction.project_onto_grapple_inset_m <= p.reconstruction.self_filter_margin_m
          ? ""
          : "reconstruction.project_onto_grapple_inset_m: must be in [0, "
            "reconstruction.self_filter_margin_m = " +
                fmt(p.reconstruction.self_filter_margin_m) + "] (got " +
                fmt(p.reconstruction.project_onto_grapple_inset_m) + ")",
      [&]() -> std::string {
        for (std::size_t k = 0; k < p.reconstruction.poisson_retry_depths.size(); ++k) {
          const int depth = p.reconstruction.poisson_retry_depths[k];
          if (depth < 4 || depth > 11)
            return "reconstruction.poisson_retry_depths[" + std::to_string(k) +
                   "]: must be in [4, 11] (got " + fmt(depth) + ")";
        }
        return "";
      }(),
      positive("reconstruction.density_kg_m3", p.reconstruction.density_kg_m3),
      p.refinement.model_samples >= 100 ? ""
                                        : "refinement.model_samples: must be >= 100 (got " +
                                              fmt(double(p.refinement.model_samples)) + ")",
      p.refinement.correspondence_schedule_m.empty()
          ? "refinement.correspondence_schedule_m: must not be empty"
          : "",
      positive("refinement.inlier_distance_m", p.refinement.inlier_distance_m),
      fraction("refinement.min_fitness", p.refinement.min_fitness),
      fraction("refinement.degenerate_min_eigenvalue", p.refinement.degenerate_min_eigenvalue),
      positive("refinement.max_iterations_per_stage", p.refinement.max_iterations_per_stage),
      p.refinement.multistart_yaw_steps >= 1
          ? ""
          : "refinement.multistart_yaw_steps: must be >= 1 (got " +
                fmt(p.refinement.multistart_yaw_steps) + ")",
      p.refinement.multistart_keep >= 1 ? "" : "refinement.multistart_keep: must be >= 1 (got 0)",
  };
  for (const auto& c : checks)
    if (!c.empty()) return c;
  for (double d : p.refinement.correspondence_schedule_m)
    if (!(d > 0.0))
      return "refinement.correspondence_schedule_m: every distance must be > 0 (got " + fmt(d) +
             ")";
  return "";
}

PerceptionParams parse_perception_params(const std::string& yaml_text,
                                         const std::filesystem::path& name) {
  return parse_perception_params(yaml_text, name, PerceptionParams{}, {}, "");
}

PerceptionParams parse_perception_params(const std::string& yaml_text,
                                         const std::filesystem::path& name, PerceptionParams base,
                                         const std::vector<std::string>& applied_sections,
                                         const std::string& applied_by) {
  const std::string file = name.string();
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::Exception& e) {
    throw InputError(file + ": not valid YAML: " + e.what());
  }
  PerceptionParams params = std::move(base);
  if (!root.IsMap() || !root["perception"]) return params;
  const YAML::Node section = root["perception"];
  if (!section.IsMap()) throw InputError(file + ": perception: expected a mapping");
  for (const auto& kv : section) {
    const auto key = kv.first.as<std::string>();
    const std::string where = file + ": perception." + key;
    if (!applied_sections.empty() && std::find(applied_sections.begin(), applied_sections.end(),
                                               key) == applied_sections.end()) {
      std::string applied;
      for (const auto& a : applied_sections) applied += (applied.empty() ? "" : ", ") + a;
      throw InputError(where + ": not used by " + applied_by + ", which applies only perception." +
                       applied + " from this file (remove the section)");
    }
    if (key == "map")
      read_section(kv.second, map_section(params.map), where);
    else if (key == "detection")
      read_section(kv.second, detection_section(params.detection), where);
    else if (key == "reconstruction")
      read_section(kv.second, reconstruction_section(params.reconstruction), where);
    else if (key == "refinement")
      read_section(kv.second, refinement_section(params.refinement), where);
    else
      throw InputError(where +
                       ": unknown key (expected map, detection, reconstruction, refinement)");
  }
  if (const auto error = validate(params); !error.empty())
    throw InputError(file + ": perception." + error);
  return params;
}

PerceptionParams load_perception_params(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path.string() + ": cannot open file");
  std::stringstream buffer;
  buffer << in.rdbuf();
  return parse_perception_params(buffer.str(), path);
}

}  // namespace drystone::perception
