// PCD/PLY clouds through pcl::io (the formats PCL, CloudCompare and Open3D users already have).
#include "drystone/perception/cloud_io.hpp"

#include "drystone/model/pcl_bridge.hpp"

#include <pcl/PCLPointCloud2.h>
#include <pcl/conversions.h>
#include <pcl/io/pcd_io.h>
#include <pcl/io/ply_io.h>

#include <algorithm>
#include <cctype>

namespace drystone::perception {
namespace {

std::string extension(const std::filesystem::path& path) {
  std::string e = path.extension().string();
  std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return e;
}

bool has_xyz(const pcl::PCLPointCloud2& blob) {
  auto has = [&](const char* field) {
    return std::any_of(blob.fields.begin(), blob.fields.end(), [&](const pcl::PCLPointField& f) { return f.name == field; });
  };
  return has("x") && has("y") && has("z");
}

}  // namespace

model::PointCloud read_cloud(const std::filesystem::path& path) {
  const std::string name = path.string();
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) throw InputError(name + ": no such file");
  const std::string ext = extension(path);
  pcl::PCLPointCloud2 blob;
  int rc = -1;
  if (ext == ".pcd") {
    // PCL's PCDReader::read crashes on some malformed headers (e.g. no FIELDS): check the header
    // first and only read bodies whose header makes sense.
    pcl::PCDReader reader;
    Eigen::Vector4f origin;
    Eigen::Quaternionf orientation;
    int version = 0, data_type = 0;
    unsigned int data_index = 0;
    if (reader.readHeader(name, blob, origin, orientation, version, data_type, data_index) < 0)
      throw InputError(name + ": not a valid PCD header");
    if (!has_xyz(blob)) throw InputError(name + ": the cloud has no x/y/z fields");
    if (std::size_t(blob.width) * blob.height == 0) return {};
    rc = reader.read(name, blob);
  } else if (ext == ".ply") {
    pcl::PLYReader reader;
    rc = reader.read(name, blob);
  } else {
    throw InputError(name + ": unsupported cloud format '" + ext + "' (expected .pcd or .ply)");
  }
  if (rc < 0) throw InputError(name + ": cannot parse the " + ext.substr(1) + " file");
  if (!has_xyz(blob)) throw InputError(name + ": the cloud has no x/y/z fields");
  pcl::PointCloud<pcl::PointXYZ> xyz;
  pcl::fromPCLPointCloud2(blob, xyz);
  return model::from_pcl(xyz);
}

void write_cloud(const std::filesystem::path& path, const model::PointCloud& cloud) {
  const std::string name = path.string();
  const std::string ext = extension(path);
  auto pcl_cloud = model::to_pcl(cloud);
  pcl_cloud->width = static_cast<std::uint32_t>(pcl_cloud->size());
  pcl_cloud->height = 1;
  pcl_cloud->is_dense = false;
  int rc = -1;
  const std::string partial = name + ".partial";
  if (ext == ".pcd") {
    rc = cloud.empty() ? pcl::PCDWriter().writeASCII(partial, *pcl_cloud) : pcl::io::savePCDFileBinary(partial, *pcl_cloud);
  } else if (ext == ".ply") {
    rc = pcl::io::savePLYFileBinary(partial, *pcl_cloud);
  } else {
    throw InputError(name + ": unsupported cloud format '" + ext + "' (expected .pcd or .ply)");
  }
  std::error_code ec;
  if (rc < 0) {
    std::filesystem::remove(partial, ec);
    throw InputError(name + ": cannot write the cloud");
  }
  std::filesystem::rename(partial, path, ec);
  if (ec) throw InputError(name + ": cannot write the cloud: " + ec.message());
}

}  // namespace drystone::perception
