#include "map/io/scan_io.h"

#include <pcl/PCLPointCloud2.h>
#include <pcl/io/lzf.h>
#include <pcl/io/ply_io.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "map/io/atomic_file.h"

namespace camreloc {
namespace {

namespace fs = std::filesystem;

[[noreturn]] void Fail(const std::string& path, const std::string& what) {
  throw std::runtime_error(path + ": " + what);
}

bool EndsWith(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() &&
         s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

std::vector<char> ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) Fail(path, "cannot open file");
  in.seekg(0, std::ios::end);
  std::vector<char> bytes(static_cast<std::size_t>(in.tellg()));
  in.seekg(0);
  if (!bytes.empty() && !in.read(bytes.data(), static_cast<std::streamsize>(bytes.size()))) {
    Fail(path, "read error");
  }
  return bytes;
}

// Raw values before validation and normalization: one entry per record of the file.
struct RawScan {
  std::vector<Eigen::Vector3f> points;
  std::vector<float> intensity;  // sensor units
};

// ---------------------------------------------------------------- flat float records (.bin)

// `stride` floats per record, x y z intensity first (KITTI: 4, nuScenes: 5).
RawScan ReadFloatRecords(const std::string& path, std::size_t stride) {
  const std::vector<char> bytes = ReadBytes(path);
  const std::size_t record = stride * sizeof(float);
  if (bytes.size() % record != 0) {
    Fail(path, "size " + std::to_string(bytes.size()) + " B is not a whole number of " +
                   std::to_string(record) + " B records");
  }
  const std::size_t n = bytes.size() / record;
  RawScan raw;
  raw.points.resize(n);
  raw.intensity.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    float v[4];
    std::memcpy(v, bytes.data() + i * record, sizeof(v));
    raw.points[i] = Eigen::Vector3f(v[0], v[1], v[2]);
    raw.intensity[i] = v[3];
  }
  return raw;
}

// ---------------------------------------------------------------- PCD

struct PcdField {
  std::string name;
  int size = 4;
  char type = 'F';
  int count = 1;
  std::size_t offset = 0;  // bytes within a binary record, or column index in ascii
  std::size_t column = 0;
};

struct PcdHeader {
  std::vector<PcdField> fields;
  std::size_t num_points = 0;
  std::size_t record_bytes = 0;
  std::size_t record_columns = 0;  // ascii values per line
  std::string data;                // ascii / binary / binary_compressed
  std::size_t data_offset = 0;     // first byte after the DATA line
};

std::vector<std::string> Tokens(const std::string& line) {
  std::istringstream ss(line);
  std::vector<std::string> out;
  for (std::string t; ss >> t;) out.push_back(t);
  return out;
}

int ParseInt(const std::string& path, const std::string& key, const std::string& token) {
  try {
    std::size_t used = 0;
    const long v = std::stol(token, &used);
    if (used != token.size() || v < 0 || v > std::numeric_limits<int>::max()) {
      throw std::invalid_argument(token);
    }
    return static_cast<int>(v);
  } catch (const std::exception&) {
    Fail(path, "header " + key + ": bad value '" + token + "'");
  }
}

// Fills field sizes/types/counts from the header lines and derives offsets.
void SetFieldLayout(const std::string& path, const std::vector<std::string>& sizes,
                    const std::vector<std::string>& types, const std::vector<std::string>& counts,
                    PcdHeader* header) {
  auto& fields = header->fields;
  if (fields.empty()) Fail(path, "header FIELDS: missing");
  if (sizes.size() != fields.size()) Fail(path, "header SIZE: expected one value per field");
  if (types.size() != fields.size()) Fail(path, "header TYPE: expected one value per field");
  if (!counts.empty() && counts.size() != fields.size()) {
    Fail(path, "header COUNT: expected one value per field");
  }
  for (std::size_t i = 0; i < fields.size(); ++i) {
    PcdField& f = fields[i];
    f.size = ParseInt(path, "SIZE", sizes[i]);
    f.type = types[i].empty() ? '?' : static_cast<char>(std::toupper(types[i][0]));
    f.count = counts.empty() ? 1 : ParseInt(path, "COUNT", counts[i]);
    if (f.type != 'F' && f.type != 'U' && f.type != 'I')
      Fail(path, "header TYPE: bad '" + types[i] + "'");
    f.offset = header->record_bytes;
    f.column = header->record_columns;
    header->record_bytes += static_cast<std::size_t>(f.size) * f.count;
    header->record_columns += f.count;
  }
}

PcdHeader ParsePcdHeader(const std::string& path, const std::vector<char>& bytes) {
  PcdHeader header;
  std::vector<std::string> sizes, types, counts;
  std::size_t width = 0, height = 1;
  bool have_points = false;
  std::size_t pos = 0;
  while (header.data.empty()) {
    const auto eol = std::find(bytes.begin() + pos, bytes.end(), '\n');
    if (eol == bytes.end()) Fail(path, "header: no DATA line");
    const std::string line(bytes.begin() + pos, eol);
    pos = static_cast<std::size_t>(eol - bytes.begin()) + 1;
    std::vector<std::string> tok = Tokens(line);
    if (tok.empty() || tok[0][0] == '#') continue;
    const std::string key = Lower(tok[0]);
    tok.erase(tok.begin());
    if (key == "fields") {
      for (const auto& name : tok) header.fields.push_back({name});
    } else if (key == "size") {
      sizes = tok;
    } else if (key == "type") {
      types = tok;
    } else if (key == "count") {
      counts = tok;
    } else if (key == "width" && !tok.empty()) {
      width = ParseInt(path, "WIDTH", tok[0]);
    } else if (key == "height" && !tok.empty()) {
      height = ParseInt(path, "HEIGHT", tok[0]);
    } else if (key == "points" && !tok.empty()) {
      header.num_points = ParseInt(path, "POINTS", tok[0]);
      have_points = true;
    } else if (key == "data") {
      if (tok.empty()) Fail(path, "header DATA: missing value");
      header.data = Lower(tok[0]);
    }
  }
  if (!have_points) header.num_points = width * height;
  header.data_offset = pos;
  SetFieldLayout(path, sizes, types, counts, &header);
  return header;
}

double ReadValue(const char* p, const PcdField& f) {
  switch (f.type * 16 + f.size) {
    case 'F' * 16 + 4: {
      float v;
      std::memcpy(&v, p, 4);
      return v;
    }
    case 'F' * 16 + 8: {
      double v;
      std::memcpy(&v, p, 8);
      return v;
    }
    case 'U' * 16 + 1: {
      std::uint8_t v;
      std::memcpy(&v, p, 1);
      return v;
    }
    case 'U' * 16 + 2: {
      std::uint16_t v;
      std::memcpy(&v, p, 2);
      return v;
    }
    case 'U' * 16 + 4: {
      std::uint32_t v;
      std::memcpy(&v, p, 4);
      return v;
    }
    case 'U' * 16 + 8: {
      std::uint64_t v;
      std::memcpy(&v, p, 8);
      return static_cast<double>(v);
    }
    case 'I' * 16 + 1: {
      std::int8_t v;
      std::memcpy(&v, p, 1);
      return v;
    }
    case 'I' * 16 + 2: {
      std::int16_t v;
      std::memcpy(&v, p, 2);
      return v;
    }
    case 'I' * 16 + 4: {
      std::int32_t v;
      std::memcpy(&v, p, 4);
      return v;
    }
    case 'I' * 16 + 8: {
      std::int64_t v;
      std::memcpy(&v, p, 8);
      return static_cast<double>(v);
    }
  }
  throw std::runtime_error("unsupported field type " + std::string(1, f.type) +
                           std::to_string(f.size));
}

const char* const kIntensityAliases[] = {"intensity", "i", "reflectance", "scalar_intensity",
                                         "remission"};

// Index of the field named `name` (or, for "intensity", a known alias) with count >= 1.
const PcdField& FindField(const std::string& path, const PcdHeader& header,
                          const std::string& name) {
  std::vector<std::string> names = {name};
  if (name == "intensity") names.assign(std::begin(kIntensityAliases), std::end(kIntensityAliases));
  for (const auto& n : names) {
    for (const auto& f : header.fields) {
      if (Lower(f.name) == n && f.count > 0) return f;
    }
  }
  Fail(path, "field '" + name + "': missing");
}

// Reads the x, y, z, intensity fields; `value(point, field)` returns one decoded value.
template <typename ValueFn>
RawScan CollectXyzi(const std::string& path, const PcdHeader& header, ValueFn value) {
  const PcdField* f[4] = {&FindField(path, header, "x"), &FindField(path, header, "y"),
                          &FindField(path, header, "z"), &FindField(path, header, "intensity")};
  RawScan raw;
  raw.points.resize(header.num_points);
  raw.intensity.resize(header.num_points);
  for (std::size_t i = 0; i < header.num_points; ++i) {
    raw.points[i] =
        Eigen::Vector3d(value(i, *f[0]), value(i, *f[1]), value(i, *f[2])).cast<float>();
    raw.intensity[i] = static_cast<float>(value(i, *f[3]));
  }
  return raw;
}

void RequireBytes(const std::string& path, std::size_t have, std::size_t need, const char* what) {
  if (have < need) {
    Fail(path, std::string("truncated ") + what + ": expected " + std::to_string(need) +
                   " B of point data, found " + std::to_string(have) + " B");
  }
}

// The point count must fit the data: at least `min_bytes_per_point` each (no allocation for a
// header that claims more points than the file can hold).
void RequirePointCount(const std::string& path, const PcdHeader& h, std::size_t data_bytes,
                       std::size_t min_bytes_per_point) {
  if (h.record_bytes == 0) Fail(path, "header SIZE/COUNT: a point record of 0 B");
  if (h.num_points > data_bytes / min_bytes_per_point) {
    Fail(path, "header POINTS: " + std::to_string(h.num_points) + " points do not fit in " +
                   std::to_string(data_bytes) + " B of " + h.data + " data");
  }
}

RawScan ReadPcdBinary(const std::string& path, const std::vector<char>& bytes, const PcdHeader& h) {
  if (h.record_bytes == 0) Fail(path, "header SIZE/COUNT: a point record of 0 B");
  if (h.num_points > std::numeric_limits<std::size_t>::max() / h.record_bytes) {
    RequirePointCount(path, h, bytes.size() - h.data_offset, h.record_bytes);
  }
  RequireBytes(path, bytes.size() - h.data_offset, h.num_points * h.record_bytes, "binary data");
  const char* data = bytes.data() + h.data_offset;
  return CollectXyzi(path, h, [&](std::size_t i, const PcdField& f) {
    return ReadValue(data + i * h.record_bytes + f.offset, f);
  });
}

// binary_compressed: uint32 compressed size, uint32 raw size, LZF (PCL's decoder) of the
// field-major layout (all values of field 0, then field 1, ...).
RawScan ReadPcdCompressed(const std::string& path, const std::vector<char>& bytes,
                          const PcdHeader& h) {
  RequireBytes(path, bytes.size() - h.data_offset, 8, "binary_compressed sizes");
  std::uint32_t sizes[2];
  std::memcpy(sizes, bytes.data() + h.data_offset, 8);
  RequireBytes(path, bytes.size() - h.data_offset - 8, sizes[0], "binary_compressed data");
  if (h.record_bytes == 0) Fail(path, "header SIZE/COUNT: a point record of 0 B");
  // LZF expands a 3-byte back reference to at most 264 bytes.
  if (sizes[1] / 88 > sizes[0] + 1) {
    Fail(path, "binary_compressed: raw size " + std::to_string(sizes[1]) + " B is impossible for " +
                   std::to_string(sizes[0]) + " B of LZF data");
  }
  if (sizes[1] != h.num_points * h.record_bytes) {
    Fail(path, "binary_compressed: raw size " + std::to_string(sizes[1]) + " B does not match " +
                   std::to_string(h.num_points) + " points x " + std::to_string(h.record_bytes) +
                   " B");
  }
  std::vector<char> raw(sizes[1]);
  if (sizes[1] > 0 && pcl::lzfDecompress(bytes.data() + h.data_offset + 8, sizes[0], raw.data(),
                                         sizes[1]) != sizes[1]) {
    Fail(path, "binary_compressed: LZF decompression failed");
  }
  return CollectXyzi(path, h, [&](std::size_t i, const PcdField& f) {
    const std::size_t column_start = f.offset * h.num_points;  // sum of earlier fields' bytes x N
    return ReadValue(raw.data() + column_start + i * f.size * f.count, f);
  });
}

RawScan ReadPcdAscii(const std::string& path, const std::vector<char>& bytes, const PcdHeader& h) {
  // Each value takes at least two characters (a digit and a separator).
  RequirePointCount(path, h, bytes.size() - h.data_offset + 1,
                    2 * std::max<std::size_t>(h.record_columns, 1));
  std::vector<double> values;
  values.reserve(h.num_points * h.record_columns);
  const char* p = bytes.data() + h.data_offset;
  const char* end = bytes.data() + bytes.size();
  const std::string text(p, end);  // strtod needs a terminated buffer
  const char* s = text.c_str();
  while (values.size() < h.num_points * h.record_columns) {
    char* next = nullptr;
    const double v = std::strtod(s, &next);
    if (next == s) break;
    values.push_back(v);
    s = next;
  }
  if (values.size() < h.num_points * h.record_columns) {
    Fail(path, "truncated ascii data: expected " + std::to_string(h.num_points) + " points of " +
                   std::to_string(h.record_columns) + " values, found " +
                   std::to_string(values.size()) + " values");
  }
  return CollectXyzi(path, h, [&](std::size_t i, const PcdField& f) {
    return values[i * h.record_columns + f.column];
  });
}

RawScan ReadPcd(const std::string& path) {
  const std::vector<char> bytes = ReadBytes(path);
  const PcdHeader header = ParsePcdHeader(path, bytes);
  if (header.data == "binary") return ReadPcdBinary(path, bytes, header);
  if (header.data == "binary_compressed") return ReadPcdCompressed(path, bytes, header);
  if (header.data == "ascii") return ReadPcdAscii(path, bytes, header);
  Fail(path, "header DATA: unsupported '" + header.data + "'");
}

// ---------------------------------------------------------------- PLY (through PCL)

double ReadCloud2Value(const pcl::PCLPointCloud2& cloud, std::size_t i,
                       const pcl::PCLPointField& f) {
  const std::uint8_t* p = cloud.data.data() + i * cloud.point_step + f.offset;
  using T = pcl::PCLPointField::PointFieldTypes;
  switch (f.datatype) {
    case T::INT8: {
      std::int8_t v;
      std::memcpy(&v, p, 1);
      return v;
    }
    case T::UINT8: {
      std::uint8_t v;
      std::memcpy(&v, p, 1);
      return v;
    }
    case T::INT16: {
      std::int16_t v;
      std::memcpy(&v, p, 2);
      return v;
    }
    case T::UINT16: {
      std::uint16_t v;
      std::memcpy(&v, p, 2);
      return v;
    }
    case T::INT32: {
      std::int32_t v;
      std::memcpy(&v, p, 4);
      return v;
    }
    case T::UINT32: {
      std::uint32_t v;
      std::memcpy(&v, p, 4);
      return v;
    }
    case T::FLOAT32: {
      float v;
      std::memcpy(&v, p, 4);
      return v;
    }
    case T::FLOAT64: {
      double v;
      std::memcpy(&v, p, 8);
      return v;
    }
  }
  throw std::runtime_error("unsupported PCL field datatype " + std::to_string(f.datatype));
}

const pcl::PCLPointField& FindCloud2Field(const std::string& path, const pcl::PCLPointCloud2& cloud,
                                          const std::string& name) {
  std::vector<std::string> names = {name};
  if (name == "intensity") names.assign(std::begin(kIntensityAliases), std::end(kIntensityAliases));
  for (const auto& n : names) {
    for (const auto& f : cloud.fields) {
      if (Lower(f.name) == n && f.count > 0) return f;
    }
  }
  Fail(path, "field '" + name + "': missing");
}

RawScan ReadPly(const std::string& path) {
  pcl::PCLPointCloud2 cloud;
  Eigen::Vector4f origin;
  Eigen::Quaternionf orientation;
  int version = 0;
  pcl::PLYReader reader;
  if (reader.read(path, cloud, origin, orientation, version) < 0) Fail(path, "PCL cannot read PLY");
  const pcl::PCLPointField* f[4] = {
      &FindCloud2Field(path, cloud, "x"), &FindCloud2Field(path, cloud, "y"),
      &FindCloud2Field(path, cloud, "z"), &FindCloud2Field(path, cloud, "intensity")};
  const std::size_t n = static_cast<std::size_t>(cloud.width) * cloud.height;
  if (cloud.data.size() < n * cloud.point_step) Fail(path, "truncated PLY data");
  RawScan raw;
  raw.points.resize(n);
  raw.intensity.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    raw.points[i] =
        Eigen::Vector3d(ReadCloud2Value(cloud, i, *f[0]), ReadCloud2Value(cloud, i, *f[1]),
                        ReadCloud2Value(cloud, i, *f[2]))
            .cast<float>();
    raw.intensity[i] = static_cast<float>(ReadCloud2Value(cloud, i, *f[3]));
  }
  return raw;
}

// ---------------------------------------------------------------- validation, normalization

// A point that is no "no return" slot (at the origin) and whose values are finite and plausible.
bool IsFiniteAndPlausible(const Eigen::Vector3f& p, float intensity, float max_abs_coordinate_m) {
  return p.allFinite() && std::isfinite(intensity) &&
         p.cwiseAbs().maxCoeff() <= max_abs_coordinate_m;
}
bool IsOrigin(const Eigen::Vector3f& p) { return p.squaredNorm() < 1e-12f; }

// Scale rule of ScanReadOptions::intensity_scale over the valid points' intensities.
float DetectIntensityScale(const RawScan& raw, float max_abs_coordinate_m) {
  float max_value = 0.0f;
  for (std::size_t i = 0; i < raw.points.size(); ++i) {
    const Eigen::Vector3f& p = raw.points[i];
    if (IsFiniteAndPlausible(p, raw.intensity[i], max_abs_coordinate_m) && !IsOrigin(p)) {
      max_value = std::max(max_value, raw.intensity[i]);
    }
  }
  if (max_value <= 1.0f) return 1.0f;
  if (max_value <= 255.0f) return 255.0f;
  return 65535.0f;
}

std::string ImplausibleWhat(float max_abs_coordinate_m) {
  std::ostringstream what;
  what << "a non-finite value or a coordinate beyond " << max_abs_coordinate_m << " m";
  return what.str();
}

PointCloud Finalize(const std::string& path, const RawScan& raw, const ScanReadOptions& options) {
  if (raw.points.empty()) Fail(path, "empty scan: the file holds no points");
  const float max_abs = options.max_abs_coordinate_m;
  PointCloud cloud;
  cloud.intensity_scale =
      options.intensity_scale > 0.0f ? options.intensity_scale : DetectIntensityScale(raw, max_abs);
  cloud.Reserve(raw.points.size());
  std::size_t implausible = 0;
  for (std::size_t i = 0; i < raw.points.size(); ++i) {
    const Eigen::Vector3f& p = raw.points[i];
    const float value = raw.intensity[i];
    if (!IsFiniteAndPlausible(p, value, max_abs)) {
      if (!options.drop_invalid_points) {
        Fail(path, "point " + std::to_string(i) + ": " + ImplausibleWhat(max_abs));
      }
      ++implausible;
      continue;
    }
    if (IsOrigin(p) && options.drop_invalid_points) continue;
    cloud.Add(p, std::clamp(value / cloud.intensity_scale, 0.0f, 1.0f));
  }
  const std::string counts =
      std::to_string(implausible) + " of " + std::to_string(raw.points.size()) + " points";
  if (cloud.size() == 0) {
    Fail(path, "no valid point: all " + std::to_string(raw.points.size()) +
                   " points lie at the origin or have " + ImplausibleWhat(max_abs));
  }
  if (implausible > 0 && options.warn) {
    options.warn(path + ": dropped " + counts + " with " + ImplausibleWhat(max_abs));
  }
  return cloud;
}

ScanFormat FormatFromName(const std::string& path) {
  const std::string name = Lower(path);
  if (EndsWith(name, ".pcd.bin")) return ScanFormat::kNuscenesBin;
  if (EndsWith(name, ".bin")) return ScanFormat::kKittiBin;
  if (EndsWith(name, ".pcd")) return ScanFormat::kPcd;
  if (EndsWith(name, ".ply")) return ScanFormat::kPly;
  Fail(path,
       "cannot tell the scan format from the file name (expected .bin, .pcd.bin, .pcd, .ply)");
}

RawScan ReadRaw(const std::string& path, ScanFormat format) {
  switch (format) {
    case ScanFormat::kKittiBin:
      return ReadFloatRecords(path, 4);
    case ScanFormat::kNuscenesBin:
      return ReadFloatRecords(path, 5);
    case ScanFormat::kPcd:
      return ReadPcd(path);
    case ScanFormat::kPly:
      return ReadPly(path);
    case ScanFormat::kAuto:
      break;
  }
  return ReadRaw(path, FormatFromName(path));
}

}  // namespace

ScanFormat ScanFormatFromString(const std::string& name) {
  const std::string n = Lower(name);
  if (n == "auto") return ScanFormat::kAuto;
  if (n == "kitti" || n == "kitti_bin") return ScanFormat::kKittiBin;
  if (n == "nuscenes" || n == "nuscenes_bin") return ScanFormat::kNuscenesBin;
  if (n == "pcd") return ScanFormat::kPcd;
  if (n == "ply") return ScanFormat::kPly;
  throw std::invalid_argument("unknown scan format '" + name +
                              "' (expected auto, kitti, nuscenes, pcd or ply)");
}

std::string ToString(ScanFormat format) {
  switch (format) {
    case ScanFormat::kAuto:
      return "auto";
    case ScanFormat::kKittiBin:
      return "kitti";
    case ScanFormat::kNuscenesBin:
      return "nuscenes";
    case ScanFormat::kPcd:
      return "pcd";
    case ScanFormat::kPly:
      return "ply";
  }
  return "auto";
}

void DeskewScan(const SweepMotion& motion, PointCloud* cloud) {
  const double sense = motion.clockwise ? -1.0 : 1.0;
  for (Eigen::Vector3f& point : cloud->points) {
    const Eigen::Vector3d p = point.cast<double>();
    // Sweep fraction at which the point was captured, in (-0.5, 0.5] around facing +x.
    const double s = sense * std::atan2(p.y(), p.x()) / (2.0 * M_PI);
    const Eigen::Vector3d w = s * motion.rotation;
    const double angle = w.norm();
    const Eigen::Vector3d rotated = angle > 1e-12 ? Eigen::AngleAxisd(angle, w / angle) * p : p;
    point = (rotated + s * motion.translation).cast<float>();
  }
}

PointCloud ReadScan(const std::string& path, const ScanReadOptions& options) {
  if (fs::is_directory(path)) Fail(path, "is a directory, not a file");
  if (!fs::is_regular_file(path)) Fail(path, "no such file");
  try {
    PointCloud cloud = Finalize(path, ReadRaw(path, options.format), options);
    if (options.deskew && options.sweep_motion) DeskewScan(*options.sweep_motion, &cloud);
    return cloud;
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    if (what.rfind(path, 0) == 0) throw;
    Fail(path, what);
  }
}

void WritePcdBinary(const std::string& path, const PointCloud& cloud) {
  if (cloud.points.size() != cloud.intensity.size()) {
    Fail(path, "points and intensity differ in size");
  }
  const std::size_t n = cloud.size();
  std::ostringstream header;
  header << "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z intensity\n"
         << "SIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH " << n << "\nHEIGHT 1\n"
         << "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS " << n << "\nDATA binary\n";
  std::vector<float> data(4 * n);
  for (std::size_t i = 0; i < n; ++i) {
    data[4 * i + 0] = cloud.points[i].x();
    data[4 * i + 1] = cloud.points[i].y();
    data[4 * i + 2] = cloud.points[i].z();
    data[4 * i + 3] = cloud.intensity[i];
  }
  std::string bytes = header.str();
  bytes.append(reinterpret_cast<const char*>(data.data()), data.size() * sizeof(float));
  WriteFileAtomic(path, bytes);
}

}  // namespace camreloc
