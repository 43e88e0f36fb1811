#include "localize/eval/html_page.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

namespace camreloc {
namespace {

constexpr char kStyle[] = R"(
body { font-family: sans-serif; margin: 1.5em auto; max-width: 1320px; padding: 0 1em;
       color: #222; line-height: 1.4; }
h1 { font-size: 1.5em; } h2 { font-size: 1.25em; margin-top: 2em; border-bottom: 1px solid #ccc; }
h3 { font-size: 1.05em; margin-top: 1.5em; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.5em; text-align: left; vertical-align: top; }
th { background: #f0f0f0; }
table.sortable th { cursor: pointer; user-select: none; }
table.sortable th[data-dir=asc]::after { content: " \25B2"; }
table.sortable th[data-dir=desc]::after { content: " \25BC"; }
td.ok { color: #080; } td.fail { color: #b00; }
code, .mono { font-family: monospace; font-size: 0.95em; }
pre { background: #f6f6f6; padding: 0.5em; white-space: pre-wrap; word-break: break-all; }
figure { display: inline-block; margin: 0.3em 0.6em 0.6em 0; vertical-align: top; }
figcaption { font-size: 0.85em; color: #555; }
img { max-width: 100%; height: auto; border: 1px solid #ddd; }
.columns { display: flex; flex-wrap: wrap; column-gap: 3em; align-items: flex-start; }
.plots svg { margin: 0 1em 1em 0; vertical-align: top; }
.note { color: #555; font-size: 0.9em; }
)";

// Sorts the rows of each table.sortable by the clicked column: numbers numerically (before text),
// the rest as text; a second click reverses.
constexpr char kSortScript[] = R"(
document.querySelectorAll('table.sortable').forEach(function (table) {
  var heads = table.querySelectorAll('th');
  heads.forEach(function (th, col) {
    th.addEventListener('click', function () {
      var dir = th.getAttribute('data-dir') === 'asc' ? -1 : 1;
      heads.forEach(function (h) { h.removeAttribute('data-dir'); });
      th.setAttribute('data-dir', dir === 1 ? 'asc' : 'desc');
      var key = function (row) {
        var cell = row.cells[col], k = cell.getAttribute('data-sort');
        return k === null ? cell.textContent : k;
      };
      var num = function (s) { return s === '' ? NaN : Number(s); };
      var body = table.tBodies[0], rows = Array.prototype.slice.call(body.rows);
      rows.sort(function (a, b) {
        var x = key(a), y = key(b), nx = num(x), ny = num(y);
        if (isNaN(nx) !== isNaN(ny)) return isNaN(nx) ? 1 : -1;
        if (!isNaN(nx)) return dir * (nx < ny ? -1 : nx > ny ? 1 : 0);
        return dir * x.localeCompare(y);
      });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
)";

}  // namespace

std::string HtmlEscape(const std::string& text) {
  std::string out;
  out.reserve(text.size());
  for (const char c : text) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      case '\'':
        out += "&#39;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

std::string Base64(const std::vector<unsigned char>& bytes) {
  static constexpr char kAlphabet[] =
      "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((bytes.size() + 2) / 3 * 4);
  for (std::size_t i = 0; i < bytes.size(); i += 3) {
    const std::size_t left = bytes.size() - i;
    // Three bytes (zero-padded) as 24 bits, written as four 6-bit digits.
    const unsigned int bits =
        (bytes[i] << 16) | (left > 1 ? bytes[i + 1] << 8 : 0) | (left > 2 ? bytes[i + 2] : 0);
    out += kAlphabet[(bits >> 18) & 63];
    out += kAlphabet[(bits >> 12) & 63];
    out += left > 1 ? kAlphabet[(bits >> 6) & 63] : '=';
    out += left > 2 ? kAlphabet[bits & 63] : '=';
  }
  return out;
}

void ImageEmbedOptions::Check() const {
  if (max_width_px < 16)
    throw std::invalid_argument("ImageEmbedOptions.max_width_px must be >= 16");
  if (jpeg_quality < 1 || jpeg_quality > 100)
    throw std::invalid_argument("ImageEmbedOptions.jpeg_quality must be in [1, 100]");
}

std::string HtmlImage(const cv::Mat& image, const std::string& alt,
                      const ImageEmbedOptions& options) {
  options.Check();
  if (image.empty()) throw std::invalid_argument("HtmlImage: empty image '" + alt + "'");
  cv::Mat scaled = image;
  if (image.cols > options.max_width_px) {
    const double s = static_cast<double>(options.max_width_px) / image.cols;
    cv::resize(image, scaled,
               cv::Size(options.max_width_px, std::max(1, static_cast<int>(image.rows * s + 0.5))),
               0, 0, cv::INTER_AREA);
  }
  std::vector<unsigned char> bytes;
  const bool jpeg = options.format == ImageFormat::kJpeg;
  const std::vector<int> params =
      jpeg ? std::vector<int>{cv::IMWRITE_JPEG_QUALITY, options.jpeg_quality}
           : std::vector<int>{cv::IMWRITE_PNG_COMPRESSION, 9};
  if (!cv::imencode(jpeg ? ".jpg" : ".png", scaled, bytes, params))
    throw std::invalid_argument("HtmlImage: cannot encode image '" + alt + "'");
  return "<img src=\"data:image/" + std::string(jpeg ? "jpeg" : "png") + ";base64," +
         Base64(bytes) + "\" width=\"" + std::to_string(scaled.cols) + "\" height=\"" +
         std::to_string(scaled.rows) + "\" alt=\"" + HtmlEscape(alt) + "\">";
}

std::string HtmlTableMarkup(const HtmlTable& table) {
  std::string html = "<table";
  if (!table.id.empty()) html += " id=\"" + HtmlEscape(table.id) + "\"";
  if (table.sortable) html += " class=\"sortable\"";
  html += ">\n";
  if (!table.header.empty()) {
    html += "<thead><tr>";
    for (const std::string& h : table.header) html += "<th>" + HtmlEscape(h) + "</th>";
    html += "</tr></thead>\n";
  }
  html += "<tbody>\n";
  for (const auto& row : table.rows) {
    html += "<tr>";
    for (const HtmlCell& cell : row) {
      html += "<td";
      if (!cell.sort_key.empty()) html += " data-sort=\"" + HtmlEscape(cell.sort_key) + "\"";
      html += ">" + cell.html + "</td>";
    }
    html += "</tr>\n";
  }
  return html + "</tbody>\n</table>\n";
}

std::string HtmlDocument(const std::string& title, const std::string& body_html) {
  return "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>" +
         HtmlEscape(title) + "</title>\n<style>" + kStyle + "</style>\n</head>\n<body>\n" +
         body_html + "<script>" + kSortScript + "</script>\n</body>\n</html>\n";
}

}  // namespace camreloc
