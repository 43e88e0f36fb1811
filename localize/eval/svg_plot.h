// Small plots as inline SVG for the run reports (localize/eval/report.h): curves on linear axes and
// horizontal bar charts. Text is escaped; the markup stands alone inside an HTML page.
#pragma once

#include <cmath>
#include <string>
#include <vector>

namespace camreloc {

struct PlotSeries {
  std::string name;          // legend
  std::string colour;        // any SVG colour ("#1f77b4")
  std::vector<double> x, y;  // same length; non-finite points are skipped
  bool dashed = false;
};

struct PlotAxes {
  std::string title, x_label, y_label;
  double x_min = 0.0, x_max = 1.0, y_min = 0.0, y_max = 1.0;  // x_max > x_min, y_max > y_min
  std::vector<double> x_marks;  // vertical reference lines (e.g. an accuracy threshold)
  enum class Legend { kTopLeft, kBottomRight } legend = Legend::kTopLeft;  // inside the plot area
  int width_px = 460, height_px = 300;
  void Check() const;  // throws std::invalid_argument naming the bad field
};

// The series as polylines (points outside the axes are clamped to them), with ticks, labels and a
// legend.
std::string SvgLinePlot(const PlotAxes& axes, const std::vector<PlotSeries>& series);

struct PlotBar {
  std::string label;
  double value = 0.0;    // >= 0
  double whisker = NAN;  // drawn as a line from the bar's end to this value (NaN: none)
  std::string colour = "#4c78a8";
};

// One horizontal bar per entry, labelled, with its value (and whisker) in `unit` written after it;
// no entries: the title and "none".
std::string SvgBarChart(const std::string& title, const std::string& unit,
                        const std::vector<PlotBar>& bars, int width_px = 460);

}  // namespace camreloc
