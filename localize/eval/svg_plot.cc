#include "localize/eval/svg_plot.h"

#include <algorithm>
#include <cstdio>
#include <stdexcept>

#include "localize/eval/html_page.h"

namespace camreloc {
namespace {

constexpr int kLeft = 56, kRight = 16, kTop = 30, kBottom = 44;  // plot margins (px)
constexpr double kCharPx = 7.0;  // width of a character at the 11 px font, about (at most)

// A value people read: whole numbers from 100 on, else 3 significant digits.
std::string Value(double x) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), std::abs(x) >= 100 ? "%.0f" : "%.3g", x);
  return buf;
}

std::string Num(double x, const char* format = "%.4g") {
  char buf[32];
  std::snprintf(buf, sizeof(buf), format, x);
  return buf;
}

// Tick positions at 1, 2 or 5 times a power of ten, about five of them over [lo, hi].
std::vector<double> Ticks(double lo, double hi) {
  const double raw = (hi - lo) / 5.0;
  const double power = std::pow(10.0, std::floor(std::log10(raw)));
  double step = power;
  for (const double f : {2.0, 5.0, 10.0}) {
    if (step >= raw) break;
    step = f * power;
  }
  std::vector<double> ticks;
  for (double t = std::ceil(lo / step) * step; t <= hi + 1e-9 * step; t += step)
    ticks.push_back(std::abs(t) < 1e-12 * step ? 0.0 : t);
  return ticks;
}

std::string Text(double x, double y, const std::string& text, const std::string& attributes) {
  return "<text x=\"" + Num(x, "%.1f") + "\" y=\"" + Num(y, "%.1f") + "\" " + attributes + ">" +
         HtmlEscape(text) + "</text>";
}

std::string Line(double x0, double y0, double x1, double y1, const std::string& attributes) {
  return "<line x1=\"" + Num(x0, "%.1f") + "\" y1=\"" + Num(y0, "%.1f") + "\" x2=\"" +
         Num(x1, "%.1f") + "\" y2=\"" + Num(y1, "%.1f") + "\" " + attributes + "/>";
}

std::string SvgOpen(int width, int height) {
  return "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" + std::to_string(width) +
         "\" height=\"" + std::to_string(height) + "\" viewBox=\"0 0 " + std::to_string(width) +
         " " + std::to_string(height) + "\" font-family=\"sans-serif\" font-size=\"11\">";
}

// Maps data coordinates to pixels of the plot area.
struct Frame {
  const PlotAxes& a;
  double Px(double x) const {
    return kLeft + (x - a.x_min) / (a.x_max - a.x_min) * (a.width_px - kLeft - kRight);
  }
  double Py(double y) const {
    return a.height_px - kBottom -
           (y - a.y_min) / (a.y_max - a.y_min) * (a.height_px - kTop - kBottom);
  }
};

std::string AxesMarkup(const PlotAxes& a, const Frame& f) {
  std::string svg = Text(a.width_px / 2.0, 16, a.title, "text-anchor=\"middle\" font-size=\"13\"");
  for (const double t : Ticks(a.x_min, a.x_max)) {
    svg += Line(f.Px(t), f.Py(a.y_min), f.Px(t), f.Py(a.y_max), "stroke=\"#eee\"");
    svg += Text(f.Px(t), f.Py(a.y_min) + 14, Num(t), "text-anchor=\"middle\"");
  }
  for (const double t : Ticks(a.y_min, a.y_max)) {
    svg += Line(f.Px(a.x_min), f.Py(t), f.Px(a.x_max), f.Py(t), "stroke=\"#eee\"");
    svg += Text(f.Px(a.x_min) - 4, f.Py(t) + 4, Num(t), "text-anchor=\"end\"");
  }
  svg += "<rect x=\"" + Num(kLeft) + "\" y=\"" + Num(kTop) + "\" width=\"" +
         Num(a.width_px - kLeft - kRight) + "\" height=\"" + Num(a.height_px - kTop - kBottom) +
         "\" fill=\"none\" stroke=\"#888\"/>";
  for (const double m : a.x_marks) {
    if (m <= a.x_min || m >= a.x_max) continue;
    svg += Line(f.Px(m), f.Py(a.y_min), f.Px(m), f.Py(a.y_max),
                "stroke=\"#999\" stroke-dasharray=\"2,3\"");
  }
  svg += Text((kLeft + a.width_px - kRight) / 2.0, a.height_px - 8, a.x_label,
              "text-anchor=\"middle\"");
  const double mid_y = (kTop + a.height_px - kBottom) / 2.0;
  svg += Text(14, mid_y, a.y_label,
              "text-anchor=\"middle\" transform=\"rotate(-90 14 " + Num(mid_y, "%.1f") + ")\"");
  return svg;
}

constexpr int kValueWidth = 150, kMinBar = 60;  // bar charts: room for the values, the bars

// Bar labels get the room the longest needs, up to what leaves the bars kMinBar px; longer ones
// are cut to max_chars (the whole label is the tooltip).
struct LabelLayout {
  int width_px;
  std::size_t max_chars;
};

LabelLayout LayOutLabels(const std::vector<PlotBar>& bars, int width_px) {
  std::size_t longest = 1;
  for (const PlotBar& b : bars) longest = std::max(longest, b.label.size());
  const int room = width_px - kValueWidth - kMinBar;
  if (kCharPx * longest + 10 <= room) return {static_cast<int>(kCharPx * longest + 10), longest};
  return {room, static_cast<std::size_t>((room - 10) / kCharPx)};
}

// One line per series (a sample of its stroke and its name) on a white box inside the plot area.
std::string LegendMarkup(const PlotAxes& a, const std::vector<PlotSeries>& series) {
  constexpr int kLine = 15, kSample = 22;
  std::size_t longest = 0;
  for (const PlotSeries& s : series) longest = std::max(longest, s.name.size());
  const double w = kSample + 14 + kCharPx * longest, h = kLine * series.size() + 6.0;
  const bool top_left = a.legend == PlotAxes::Legend::kTopLeft;
  const double x = top_left ? kLeft + 4 : a.width_px - kRight - 4 - w;
  const double y = top_left ? kTop + 4 : a.height_px - kBottom - 4 - h;
  std::string svg = "<rect x=\"" + Num(x, "%.1f") + "\" y=\"" + Num(y, "%.1f") + "\" width=\"" +
                    Num(w, "%.1f") + "\" height=\"" + Num(h, "%.1f") +
                    "\" fill=\"white\" fill-opacity=\"0.85\"/>";
  for (std::size_t k = 0; k < series.size(); ++k) {
    const PlotSeries& s = series[k];
    const double ly = y + kLine * (k + 1.0);
    svg += Line(x + 4, ly - 4, x + 4 + kSample, ly - 4,
                "stroke=\"" + HtmlEscape(s.colour) + "\" stroke-width=\"2\"" +
                    (s.dashed ? " stroke-dasharray=\"5,3\"" : ""));
    svg += Text(x + kSample + 9, ly, s.name, "");
  }
  return svg;
}

}  // namespace

void PlotAxes::Check() const {
  if (!(std::isfinite(x_min) && std::isfinite(x_max) && x_max > x_min))
    throw std::invalid_argument("PlotAxes.x_max must be finite and > x_min");
  if (!(std::isfinite(y_min) && std::isfinite(y_max) && y_max > y_min))
    throw std::invalid_argument("PlotAxes.y_max must be finite and > y_min");
  if (width_px < kLeft + kRight + 20 || height_px < kTop + kBottom + 20)
    throw std::invalid_argument("PlotAxes.width_px / height_px too small");
}

std::string SvgLinePlot(const PlotAxes& axes, const std::vector<PlotSeries>& series) {
  axes.Check();
  const Frame f{axes};
  std::string svg = SvgOpen(axes.width_px, axes.height_px) + AxesMarkup(axes, f);
  for (std::size_t k = 0; k < series.size(); ++k) {
    const PlotSeries& s = series[k];
    if (s.x.size() != s.y.size())
      throw std::invalid_argument("PlotSeries '" + s.name + "': x and y differ in length");
    std::string points;
    for (std::size_t i = 0; i < s.x.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
      const double x = std::clamp(s.x[i], axes.x_min, axes.x_max);
      const double y = std::clamp(s.y[i], axes.y_min, axes.y_max);
      points += Num(f.Px(x), "%.1f") + "," + Num(f.Py(y), "%.1f") + " ";
    }
    svg += "<polyline fill=\"none\" stroke=\"" + HtmlEscape(s.colour) + "\" stroke-width=\"1.8\"" +
           (s.dashed ? " stroke-dasharray=\"5,3\"" : "") + " points=\"" + points + "\"/>";
  }
  return svg + LegendMarkup(axes, series) + "</svg>";
}

std::string SvgBarChart(const std::string& title, const std::string& unit,
                        const std::vector<PlotBar>& bars, int width_px) {
  constexpr int kRow = 22;
  if (width_px < 120 + kValueWidth + kMinBar)
    throw std::invalid_argument("SvgBarChart: width_px must be >= " +
                                std::to_string(120 + kValueWidth + kMinBar));
  const auto [label_width, max_chars] = LayOutLabels(bars, width_px);
  double max_value = 0.0;
  for (const PlotBar& b : bars) {
    if (!(b.value >= 0.0) || !std::isfinite(b.value))
      throw std::invalid_argument("PlotBar '" + b.label + "': value must be finite and >= 0");
    max_value = std::max({max_value, b.value, std::isfinite(b.whisker) ? b.whisker : 0.0});
  }
  const int height = kTop + kRow * static_cast<int>(std::max<std::size_t>(bars.size(), 1)) + 8;
  const double scale = max_value > 0 ? (width_px - label_width - kValueWidth) / max_value : 0.0;
  std::string svg = SvgOpen(width_px, height);
  svg += Text(width_px / 2.0, 16, title, "text-anchor=\"middle\" font-size=\"13\"");
  if (bars.empty()) svg += Text(width_px / 2.0, kTop + 14, "none", "text-anchor=\"middle\"");
  for (std::size_t k = 0; k < bars.size(); ++k) {
    const PlotBar& b = bars[k];
    const double y = kTop + kRow * static_cast<double>(k);
    const std::string shown =
        b.label.size() > max_chars ? b.label.substr(0, max_chars - 3) + "..." : b.label;
    svg += "<g><title>" + HtmlEscape(b.label) + "</title>" +
           Text(label_width - 6, y + 14, shown, "text-anchor=\"end\"") + "</g>";
    svg += "<rect x=\"" + Num(label_width) + "\" y=\"" + Num(y + 3) + "\" width=\"" +
           Num(std::max(1.0, b.value * scale), "%.1f") + "\" height=\"" + Num(kRow - 6) +
           "\" fill=\"" + HtmlEscape(b.colour) + "\"/>";
    std::string value = Value(b.value) + unit;
    double end = b.value * scale;
    if (std::isfinite(b.whisker)) {
      svg += Line(label_width + b.value * scale, y + kRow / 2.0, label_width + b.whisker * scale,
                  y + kRow / 2.0, "stroke=\"#333\"");
      value += " (" + Value(b.whisker) + unit + ")";
      end = std::max(end, b.whisker * scale);
    }
    svg += Text(label_width + end + 5, y + 14, value, "");
  }
  return svg + "</svg>";
}

}  // namespace camreloc
