#include "localize/learned/pair_shard.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <stdexcept>

namespace camreloc {
namespace {

using nlohmann::json;
constexpr char kShardMagic[8] = {'C', 'R', 'P', 'A', 'I', 'R', 'S', '1'};

template <typename T>
void AddArray(const std::string& name, const char* dtype, std::vector<int64_t> shape,
              const std::vector<T>& values, json* arrays, std::string* payload) {
  const std::size_t bytes = values.size() * sizeof(T);
  arrays->push_back({{"name", name},
                     {"dtype", dtype},
                     {"shape", shape},
                     {"offset", payload->size()},
                     {"bytes", bytes}});
  payload->append(reinterpret_cast<const char*>(values.data()), bytes);
}

template <typename T>
void GetArray(const json& arrays, const std::string& name, const char* dtype,
              const std::string& payload, std::vector<T>* values) {
  for (const auto& a : arrays) {
    if (a.at("name").get<std::string>() != name) continue;
    if (a.at("dtype").get<std::string>() != dtype)
      throw std::runtime_error(name + ": dtype must be " + dtype);
    const uint64_t offset = a.at("offset").get<uint64_t>(), bytes = a.at("bytes").get<uint64_t>();
    if (offset > payload.size() || bytes > payload.size() - offset || bytes % sizeof(T) != 0) {
      throw std::runtime_error(name + ": byte range outside the payload");
    }
    values->resize(bytes / sizeof(T));
    std::memcpy(values->data(), payload.data() + offset, bytes);
    return;
  }
  throw std::runtime_error("missing array '" + name + "'");
}

std::string EncodeRecord(const TrainingPair& p) {
  p.Check();
  json arrays = json::array();
  std::string payload;
  const int64_t h = p.height, w = p.width, g = static_cast<int64_t>(p.num_cells());
  AddArray("lidar_intensity", "u8", {h, w}, p.lidar_intensity, &arrays, &payload);
  AddArray("camera_gray", "u8", {h, w}, p.camera_gray, &arrays, &payload);
  AddArray("query_px", "f32", {g, 2}, p.query_px, &arrays, &payload);
  AddArray("anchor_depth_m", "f32", {g}, p.anchor_depth_m, &arrays, &payload);
  AddArray("repeatable", "u8", {g}, p.repeatable, &arrays, &payload);
  json header = {{"id", p.id},
                 {"source", p.source},
                 {"width", p.width},
                 {"height", p.height},
                 {"cell_px", p.cell_px},
                 {"prior_rotation_deg", p.prior_rotation_deg},
                 {"prior_translation_m", p.prior_translation_m},
                 {"arrays", arrays}};
  const std::string text = header.dump();
  const uint64_t n = text.size();
  std::string record(reinterpret_cast<const char*>(&n), 8);
  return record + text + payload;
}

// Decodes the record at bytes[*pos] and advances *pos past it.
TrainingPair DecodeRecord(const std::string& bytes, std::size_t* pos) {
  if (bytes.size() - *pos < 8) throw std::runtime_error("truncated record length");
  uint64_t n = 0;
  std::memcpy(&n, bytes.data() + *pos, 8);
  if (n > bytes.size() - *pos - 8) throw std::runtime_error("truncated record header");
  const json header = json::parse(bytes.substr(*pos + 8, n));
  std::size_t payload_bytes = 0;
  for (const auto& a : header.at("arrays")) {
    payload_bytes = std::max<std::size_t>(
        payload_bytes, a.at("offset").get<uint64_t>() + a.at("bytes").get<uint64_t>());
  }
  if (payload_bytes > bytes.size() - *pos - 8 - n) throw std::runtime_error("truncated payload");
  const std::string payload = bytes.substr(*pos + 8 + n, payload_bytes);
  *pos += 8 + n + payload_bytes;
  TrainingPair p;
  p.id = header.at("id").get<std::string>();
  p.source = header.at("source").get<std::string>();
  p.width = header.at("width").get<int>();
  p.height = header.at("height").get<int>();
  p.cell_px = header.at("cell_px").get<int>();
  p.prior_rotation_deg = header.at("prior_rotation_deg").get<double>();
  p.prior_translation_m = header.at("prior_translation_m").get<double>();
  const json& arrays = header.at("arrays");
  GetArray(arrays, "lidar_intensity", "u8", payload, &p.lidar_intensity);
  GetArray(arrays, "camera_gray", "u8", payload, &p.camera_gray);
  GetArray(arrays, "query_px", "f32", payload, &p.query_px);
  GetArray(arrays, "anchor_depth_m", "f32", payload, &p.anchor_depth_m);
  GetArray(arrays, "repeatable", "u8", payload, &p.repeatable);
  p.Check();
  return p;
}

}  // namespace

void TrainingPair::Check() const {
  auto fail = [&](const std::string& what) {
    throw std::invalid_argument("TrainingPair '" + id + "': " + what);
  };
  if (width < cell_px || height < cell_px || cell_px < 1) fail("width/height/cell_px: bad size");
  if (source != "synthetic" && source != "real") fail("source: must be synthetic or real");
  const std::size_t pixels = static_cast<std::size_t>(width) * height;
  if (lidar_intensity.size() != pixels) fail("lidar_intensity: size must be width * height");
  if (camera_gray.size() != pixels) fail("camera_gray: size must be width * height");
  if (query_px.size() != 2 * num_cells()) fail("query_px: size must be 2 * cells");
  if (anchor_depth_m.size() != num_cells())
    fail("anchor_depth_m: size must be the number of cells");
  if (repeatable.size() != num_cells()) fail("repeatable: size must be the number of cells");
}

void WritePairShard(const std::string& path, const std::vector<TrainingPair>& pairs) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw std::runtime_error(tmp + ": cannot open for writing");
    out.write(kShardMagic, 8);
    for (const auto& p : pairs) {
      const std::string record = EncodeRecord(p);
      out.write(record.data(), static_cast<std::streamsize>(record.size()));
    }
    if (!out) throw std::runtime_error(tmp + ": write failed");
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0)
    throw std::runtime_error(path + ": cannot rename " + tmp);
}

std::vector<TrainingPair> ReadPairShard(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path + ": cannot open shard");
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (bytes.size() < 8 || std::memcmp(bytes.data(), kShardMagic, 8) != 0) {
    throw std::runtime_error(path + ": not a pair shard (magic CRPAIRS1 missing)");
  }
  std::vector<TrainingPair> pairs;
  std::size_t pos = 8;
  while (pos < bytes.size()) {
    try {
      pairs.push_back(DecodeRecord(bytes, &pos));
    } catch (const std::exception& e) {
      throw std::runtime_error(path + ": record " + std::to_string(pairs.size()) + ": " + e.what());
    }
  }
  return pairs;
}

std::vector<std::string> ListPairShards(const std::string& dir) {
  std::vector<std::string> files;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(dir, ec)) {
    if (e.is_regular_file() && e.path().extension() == ".shard") files.push_back(e.path().string());
  }
  if (ec) throw std::runtime_error(dir + ": cannot list shards: " + ec.message());
  std::sort(files.begin(), files.end());
  return files;
}

int QueryCellOf(float u, float v, int cell_px, int grid_w, int grid_h) {
  if (!std::isfinite(u) || !std::isfinite(v)) return -1;
  const long x = std::lround(u / cell_px), y = std::lround(v / cell_px);
  if (x < 0 || y < 0 || x >= grid_w || y >= grid_h) return -1;
  return static_cast<int>(y * grid_w + x);
}

}  // namespace camreloc
