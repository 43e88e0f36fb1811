#include "localize/eval/localize_list.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "localize/eval/row_value.h"
#include "localize/statistics.h"
#include "map/io/atomic_file.h"
#include "map/rigid_transform.h"

namespace camreloc {
namespace {

using eval_internal::RowValue;
using nlohmann::json;

json Finite(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

}  // namespace

LocalizeListSummary SummarizeLocalizeList(const std::vector<LocalizeListRow>& rows) {
  LocalizeListSummary s;
  std::vector<double> ms;
  for (const LocalizeListRow& r : rows) {
    ++s.queries;
    s.successes += r.success;
    if (r.e_r_deg && r.e_t_m) {
      ++s.with_truth;
      s.within += r.success && *r.e_r_deg < 2.0 && *r.e_t_m < 0.5;
    }
    ms.push_back(r.time_ms);
  }
  s.median_time_ms = Median(ms);
  return s;
}

std::string LocalizeListLine(const LocalizeList& list) {
  const LocalizeListSummary& s = list.summary;
  char line[300];
  std::snprintf(line, sizeof(line),
                "localize: %d queries, %d successes, %d of %d with a known pose within 2 deg / "
                "0.5 m, %.0f ms per query (median)",
                s.queries, s.successes, s.within, s.with_truth, s.median_time_ms);
  return line;
}

void WriteLocalizeList(const LocalizeList& list, const std::string& path) {
  json rows = json::array();
  for (const LocalizeListRow& r : list.rows) {
    json row = {{"index", r.index},
                {"id", r.id},
                {"success", r.success},
                {"failure_reason", r.failure_reason},
                {"cam_from_map", r.success ? json(RowMajor(r.cam_from_map)) : json(nullptr)},
                {"inliers", r.num_inliers},
                {"time_ms", r.time_ms}};
    row["e_r_deg"] = r.e_r_deg ? Finite(*r.e_r_deg) : json(nullptr);
    row["e_t_m"] = r.e_t_m ? Finite(*r.e_t_m) : json(nullptr);
    rows.push_back(row);
  }
  json software = json::object();
  for (const auto& [k, v] : list.software) software[k] = v;
  const LocalizeListSummary& s = list.summary;
  const json j = {{"kind", "localize_list"},
                  {"camreloc", software},
                  {"dataset", list.dataset},
                  {"map", list.map},
                  {"matcher", list.matcher},
                  {"list_size", list.list_size},
                  {"shard", {{"index", list.shard_index}, {"count", list.shard_count}}},
                  {"summary",
                   {{"queries", s.queries},
                    {"successes", s.successes},
                    {"with_truth", s.with_truth},
                    {"within_2deg_0.5m", s.within},
                    {"median_time_ms", Finite(s.median_time_ms)}}},
                  {"rows", rows},
                  {"warnings", list.warnings}};
  WriteFileAtomic(path, j.dump(2) + "\n");
}

bool IsLocalizeListFile(const std::string& path) {
  return eval_internal::ResultFileKind(path) == "localize_list";
}

LocalizeList ReadLocalizeList(const std::string& path) {
  const json j = eval_internal::ReadJsonFile(path);
  if (RowValue<std::string>(j, "kind", path) != "localize_list")
    throw std::runtime_error(path + ".kind: not localize_list");
  LocalizeList l;
  l.dataset = RowValue<std::string>(j, "dataset", path);
  l.map = RowValue<std::string>(j, "map", path);
  l.matcher = RowValue<std::string>(j, "matcher", path);
  l.list_size = RowValue<int>(j, "list_size", path);
  const json none = json::object();
  const json& shard = j.contains("shard") ? j["shard"] : none;
  l.shard_index = RowValue<int>(shard, "index", path + ".shard");
  l.shard_count = RowValue<int>(shard, "count", path + ".shard");
  l.software = eval_internal::SoftwarePairs(j);
  l.warnings = eval_internal::Warnings(j);
  if (!j.contains("rows") || !j["rows"].is_array())
    throw std::runtime_error(path + ".rows: missing");
  for (std::size_t i = 0; i < j["rows"].size(); ++i) {
    const json& row = j["rows"][i];
    const std::string w = path + ".rows[" + std::to_string(i) + "]";
    LocalizeListRow r;
    r.index = RowValue<int>(row, "index", w);
    r.id = RowValue<std::string>(row, "id", w);
    r.success = RowValue<bool>(row, "success", w);
    r.failure_reason = RowValue<std::string>(row, "failure_reason", w);
    if (r.success)
      r.cam_from_map = RigidFromRowMajor(RowValue<std::vector<double>>(row, "cam_from_map", w),
                                         w + ".cam_from_map");
    r.num_inliers = RowValue<int>(row, "inliers", w);
    r.time_ms = RowValue<double>(row, "time_ms", w);
    if (row.contains("e_r_deg") && row["e_r_deg"].is_number())
      r.e_r_deg = row["e_r_deg"].get<double>();
    if (row.contains("e_t_m") && row["e_t_m"].is_number()) r.e_t_m = row["e_t_m"].get<double>();
    l.rows.push_back(r);
  }
  l.summary = SummarizeLocalizeList(l.rows);
  return l;
}

LocalizeList MergeLocalizeLists(const std::vector<LocalizeList>& shards) {
  if (shards.empty()) throw std::invalid_argument("merge: no localize_list shards");
  const LocalizeList& first = shards.front();
  LocalizeList merged = first;
  merged.rows = eval_internal::JoinShardRows(
      shards, "localize_list", first.shard_count, first.list_size,
      [](const LocalizeList& s) { return s.shard_index; },
      [&](const LocalizeList& s) {
        return s.dataset == first.dataset && s.map == first.map && s.matcher == first.matcher &&
               s.list_size == first.list_size && s.shard_count == first.shard_count;
      },
      "dataset, map, matcher, list size or shard count", &LocalizeList::rows,
      [](const LocalizeListRow& r) { return r.index; }, "query", &merged.warnings);
  merged.shard_index = 0;
  merged.shard_count = 1;
  merged.summary = SummarizeLocalizeList(merged.rows);
  return merged;
}

}  // namespace camreloc
