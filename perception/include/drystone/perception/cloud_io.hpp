#pragma once
/// @file cloud_io.hpp
/// Reading and writing point clouds as PCD (PCL's own) and PLY, through pcl::io, so that users can
/// feed their own scans (CloudCompare, Open3D and PCL exports) to the perception commands.
/// Only x, y, z are read; other fields are ignored. Non-finite points are kept (callers drop them
/// and report the count).

#include "drystone/model/errors.hpp"
#include "drystone/model/point_cloud.hpp"

#include <filesystem>

namespace drystone::perception {

/// Reads a .pcd or .ply cloud (extension, case-insensitive). Throws InputError naming the file when
/// it is missing, unreadable, of another extension or has no x/y/z fields.
model::PointCloud read_cloud(const std::filesystem::path& path);
/// Writes a binary .pcd or .ply cloud. Throws InputError naming the file on failure.
void write_cloud(const std::filesystem::path& path, const model::PointCloud& cloud);

}  // namespace drystone::perception
