// `camreloc localize` over a query list: one row per query (its result in short), shardable
// (query k of the list belongs to shard k % N) and merged back into the list's order.
#pragma once

#include <Eigen/Geometry>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace camreloc {

struct LocalizeListRow {
  int index = 0;  // position in the query list
  std::string id;
  bool success = false;
  std::string failure_reason;
  Eigen::Isometry3d cam_from_map = Eigen::Isometry3d::Identity();  // a result only on success
  int num_inliers = 0;
  double time_ms = 0.0;
  std::optional<double> e_r_deg, e_t_m;  // against the dataset's pose, when known
};

struct LocalizeListSummary {
  int queries = 0, successes = 0;
  int with_truth = 0, within = 0;  // successes within 2 deg / 0.5 m of the dataset's pose
  double median_time_ms = 0.0;     // NaN without rows
};

struct LocalizeList {
  std::string dataset, map, matcher;
  int list_size = 0;  // queries in the whole list (all shards)
  int shard_index = 0, shard_count = 1;
  std::vector<std::pair<std::string, std::string>> software;  // "camreloc": {...}
  std::vector<std::string> warnings;
  std::vector<LocalizeListRow> rows;  // this shard's queries, in list order
  LocalizeListSummary summary;
};

LocalizeListSummary SummarizeLocalizeList(const std::vector<LocalizeListRow>& rows);
// "localize: 12 queries, 9 successes, ..." (one line).
std::string LocalizeListLine(const LocalizeList& list);
// localize_list.json ("kind": "localize_list"), atomically; the reader throws
// std::runtime_error naming the file and the field.
void WriteLocalizeList(const LocalizeList& list, const std::string& path);
LocalizeList ReadLocalizeList(const std::string& path);
bool IsLocalizeListFile(const std::string& path);
// The shards joined in list order, the summary recomputed; throws std::invalid_argument when a
// shard is missing, repeated or from another run.
LocalizeList MergeLocalizeLists(const std::vector<LocalizeList>& shards);

}  // namespace camreloc
