// Private to camreloc's result readers (summary.json, survey_eval.json): one checked JSON value.
#pragma once

#include <algorithm>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace camreloc::eval_internal {

// row[key] as T; throws std::runtime_error "<where>.<key>: missing" or "...: wrong type".
template <typename T>
T RowValue(const nlohmann::json& row, const char* key, const std::string& where) {
  if (!row.is_object() || !row.contains(key))
    throw std::runtime_error(where + "." + key + ": missing");
  try {
    return row[key].get<T>();
  } catch (const nlohmann::json::exception&) {
    throw std::runtime_error(where + "." + key + ": wrong type");
  }
}

// The JSON document at `path`; throws std::runtime_error "<path>: cannot open" or "<path>: not
// valid JSON (...)".
inline nlohmann::json ReadJsonFile(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open");
  nlohmann::json j;
  try {
    in >> j;
  } catch (const std::exception& e) {
    throw std::runtime_error(path + ": not valid JSON (" + e.what() + ")");
  }
  return j;
}

// The "camreloc" object of a result file as key / value text pairs (none when absent).
inline std::vector<std::pair<std::string, std::string>> SoftwarePairs(const nlohmann::json& j) {
  std::vector<std::pair<std::string, std::string>> pairs;
  if (j.contains("camreloc") && j["camreloc"].is_object())
    for (const auto& [k, v] : j["camreloc"].items())
      pairs.push_back({k, v.is_string() ? v.get<std::string>() : v.dump()});
  return pairs;
}

// The "warnings" array of a result file as text (none when absent).
inline std::vector<std::string> Warnings(const nlohmann::json& j) {
  std::vector<std::string> out;
  if (j.contains("warnings") && j["warnings"].is_array())
    for (const nlohmann::json& w : j["warnings"])
      out.push_back(w.is_string() ? w.get<std::string>() : w.dump());
  return out;
}

// The "kind" of the JSON result file at `path` ("" when it has none or is not readable JSON):
// `camreloc merge` tells eval, survey and localize-list shards apart by it.
inline std::string ResultFileKind(const std::string& path) {
  try {
    const nlohmann::json j = ReadJsonFile(path);
    return j.is_object() && j.contains("kind") && j["kind"].is_string()
               ? j["kind"].get<std::string>()
               : "";
  } catch (const std::exception&) {
    return "";
  }
}

// The rows of one run's shards (survey_eval.json, localize_list.json) joined in the run's order.
// `shard_index(s)` is a shard's index among `count`; `same_run(s)` whether it belongs to the first
// shard's run (`run_fields` names what must agree); `position(row)` is a row's place in the run,
// 0 .. total - 1 (`noun` names a row). Warnings are kept once each, in shard order. Throws
// std::invalid_argument "merge: ..." when a shard is missing, repeated or foreign, or a row is
// missing or repeated.
template <typename Shard, typename Row, typename ShardIndex, typename SameRun, typename Position>
std::vector<Row> JoinShardRows(const std::vector<Shard>& shards, const std::string& kind, int count,
                               int total, ShardIndex shard_index, SameRun same_run,
                               const std::string& run_fields, std::vector<Row> Shard::*rows,
                               Position position, const std::string& noun,
                               std::vector<std::string>* warnings) {
  if (static_cast<int>(shards.size()) != count)
    throw std::invalid_argument("merge: " + std::to_string(shards.size()) + " " + kind +
                                " files for " + std::to_string(count) + " shards");
  std::set<int> seen;
  std::set<std::string> seen_warnings;
  std::vector<Row> joined;
  warnings->clear();
  for (const Shard& s : shards) {
    if (!same_run(s))
      throw std::invalid_argument("merge: shard " + std::to_string(shard_index(s)) +
                                  " is from another run (" + run_fields + " differ)");
    if (!seen.insert(shard_index(s)).second)
      throw std::invalid_argument("merge: shard " + std::to_string(shard_index(s)) +
                                  " is repeated");
    joined.insert(joined.end(), (s.*rows).begin(), (s.*rows).end());
    for (const std::string& w : s.warnings)
      if (seen_warnings.insert(w).second) warnings->push_back(w);
  }
  std::sort(joined.begin(), joined.end(),
            [&](const Row& a, const Row& b) { return position(a) < position(b); });
  for (std::size_t i = 0; i < joined.size(); ++i)
    if (position(joined[i]) != static_cast<int>(i))
      throw std::invalid_argument("merge: " + noun + " " + std::to_string(i) +
                                  " is missing or repeated");
  if (static_cast<int>(joined.size()) != total)
    throw std::invalid_argument("merge: " + std::to_string(joined.size()) + " of " +
                                std::to_string(total) + " " + noun + " rows");
  return joined;
}

}  // namespace camreloc::eval_internal
