// camreloc train-plot: the training curves of a camreloc_train run (log.csv, val.csv) as a PNG.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <map>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <stdexcept>

#include "apps/cli_common.h"

namespace camreloc::cli {
namespace {

// A numeric CSV table with a header row: column name -> values (NaN where a cell is not a number).
using Table = std::map<std::string, std::vector<double>>;

Table ReadCsv(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open");
  std::string line;
  if (!std::getline(in, line)) throw std::runtime_error(path + ": empty (no header row)");
  std::vector<std::string> names;
  std::stringstream header(line);
  for (std::string name; std::getline(header, name, ',');) names.push_back(name);
  Table table;
  for (const auto& n : names) table[n];
  while (std::getline(in, line)) {
    if (line.empty() || line.rfind("step,", 0) == 0) continue;  // a resumed run repeats no header
    std::stringstream row(line);
    std::size_t k = 0;
    for (std::string cell; std::getline(row, cell, ',') && k < names.size(); ++k) {
      char* end = nullptr;
      const double v = std::strtod(cell.c_str(), &end);
      table[names[k]].push_back(end != cell.c_str() ? v : NAN);
    }
    for (; k < names.size(); ++k) table[names[k]].push_back(NAN);
  }
  if (!table.count("step") || table["step"].empty())
    throw std::runtime_error(path + ": no 'step' column or no rows");
  return table;
}

// Running mean over `window` rows (training rows are noisy single-pair statistics).
std::vector<double> Smooth(const std::vector<double>& v, int window) {
  std::vector<double> out(v.size(), NAN);
  double sum = 0.0;
  int count = 0;
  for (std::size_t i = 0; i < v.size(); ++i) {
    if (std::isfinite(v[i])) sum += v[i], ++count;
    if (i >= static_cast<std::size_t>(window) && std::isfinite(v[i - window]))
      sum -= v[i - window], --count;
    if (count > 0) out[i] = sum / count;
  }
  return out;
}

struct Curve {
  std::string label;
  std::vector<double> x, y;
  cv::Scalar colour;
};

// One panel: curves over [0, max step] x [y_min, y_max] inside `area` of `image`, with a legend.
void DrawPanel(cv::Mat* image, const cv::Rect& area, const std::string& title,
               const std::vector<Curve>& curves, double x_max) {
  double y_min = INFINITY, y_max = -INFINITY;
  for (const auto& c : curves)
    for (double y : c.y)
      if (std::isfinite(y)) y_min = std::min(y_min, y), y_max = std::max(y_max, y);
  if (!std::isfinite(y_min)) y_min = 0.0, y_max = 1.0;
  if (y_max - y_min < 1e-9) y_max = y_min + 1.0;
  cv::rectangle(*image, area, cv::Scalar(180, 180, 180), 1);
  auto px = [&](double x, double y) {
    return cv::Point(
        area.x + static_cast<int>(area.width * x / std::max(x_max, 1.0)),
        area.y + area.height - static_cast<int>(area.height * (y - y_min) / (y_max - y_min)));
  };
  const auto font = cv::FONT_HERSHEY_SIMPLEX;
  cv::putText(*image, title, {area.x + 4, area.y - 8}, font, 0.5, cv::Scalar(0, 0, 0), 1);
  char text[64];
  std::snprintf(text, sizeof(text), "%.3g", y_max);
  cv::putText(*image, text, {area.x + 4, area.y + 14}, font, 0.4, cv::Scalar(60, 60, 60), 1);
  std::snprintf(text, sizeof(text), "%.3g", y_min);
  cv::putText(*image, text, {area.x + 4, area.y + area.height - 4}, font, 0.4,
              cv::Scalar(60, 60, 60), 1);
  std::snprintf(text, sizeof(text), "step %.0f", x_max);
  cv::putText(*image, text, {area.x + area.width - 90, area.y + area.height + 16}, font, 0.45,
              cv::Scalar(60, 60, 60), 1);
  for (std::size_t c = 0; c < curves.size(); ++c) {
    const Curve& curve = curves[c];
    for (std::size_t i = 1; i < curve.x.size(); ++i) {
      if (!std::isfinite(curve.y[i - 1]) || !std::isfinite(curve.y[i])) continue;
      cv::line(*image, px(curve.x[i - 1], curve.y[i - 1]), px(curve.x[i], curve.y[i]), curve.colour,
               2, cv::LINE_AA);
    }
    const cv::Point legend(area.x + area.width - 260, area.y + 18 + 18 * static_cast<int>(c));
    cv::line(*image, legend, legend + cv::Point(20, 0), curve.colour, 2);
    cv::putText(*image, curve.label, legend + cv::Point(26, 5), font, 0.45, cv::Scalar(0, 0, 0), 1);
  }
}

void Run(const std::string& run_dir, std::string out) {
  const Table train = ReadCsv(run_dir + "/log.csv");
  Table val;
  std::ifstream probe(run_dir + "/val.csv");
  if (probe) val = ReadCsv(run_dir + "/val.csv");
  if (out.empty()) out = run_dir + "/curves.png";
  const std::vector<double>& steps = train.at("step");
  const double x_max = steps.back();
  auto column = [](const Table& t, const std::string& name) {
    const auto it = t.find(name);
    return it == t.end() ? std::vector<double>{} : it->second;
  };
  cv::Mat image(720, 1000, CV_8UC3, cv::Scalar(255, 255, 255));
  DrawPanel(&image, {60, 40, 900, 280}, "training loss (mean over 20 logs)",
            {{"total", steps, Smooth(column(train, "loss"), 20), cv::Scalar(0, 0, 200)},
             {"coarse L_c", steps, Smooth(column(train, "coarse"), 20), cv::Scalar(200, 0, 0)}},
            x_max);
  std::vector<Curve> precision = {{"train MNN precision", steps,
                                   Smooth(column(train, "mnn_precision"), 20),
                                   cv::Scalar(0, 150, 0)}};
  if (!val.empty()) {
    const std::vector<double>& vs = val.at("step");
    precision.push_back(
        {"val MNN precision", vs, column(val, "mnn_precision"), cv::Scalar(200, 0, 0)});
    precision.push_back({"val matches at prior cell", vs, column(val, "mnn_own_cell_fraction"),
                         cv::Scalar(0, 120, 220)});
  }
  DrawPanel(&image, {60, 400, 900, 280}, "coarse matching (fractions) vs step", precision, x_max);
  WritePng(out, image);
  std::cout << out << std::endl;
}

}  // namespace

void AddTrainPlotCommand(CLI::App& app, const GlobalOptions& /*global*/) {
  auto run_dir = std::make_shared<std::string>();
  auto out = std::make_shared<std::string>();
  CLI::App* cmd = app.add_subcommand(
      "train-plot", "Plot the curves of a camreloc_train run (log.csv, val.csv) into a PNG");
  cmd->add_option("--run", *run_dir, "The trainer's --out folder")->required();
  cmd->add_option("--out", *out, "PNG path (default: RUN/curves.png)");
  cmd->callback([run_dir, out] { Run(*run_dir, *out); });
}

}  // namespace camreloc::cli
