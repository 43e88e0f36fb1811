// Private to camreloc's result readers (summary.json, survey_eval.json): one checked JSON value.
#pragma once

#include <fstream>
#include <nlohmann/json.hpp>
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

}  // namespace camreloc::eval_internal
