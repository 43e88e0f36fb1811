// Pieces of a self-contained HTML page (the run reports of localize/eval/report.h): escaping,
// images embedded as data: URIs, tables that sort by a click on their header, the page itself.
// Nothing refers to the network; the only script is the table sorting, a few lines inline.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace camreloc {

// `text` with & < > " ' replaced by their entities (safe in element text and quoted attributes).
std::string HtmlEscape(const std::string& text);

// Standard base64 (RFC 4648, with '=' padding) of `bytes`.
std::string Base64(const std::vector<unsigned char>& bytes);

enum class ImageFormat { kJpeg, kPng };

struct ImageEmbedOptions {
  int max_width_px = 640;  // wider images are scaled down (aspect kept)
  ImageFormat format = ImageFormat::kJpeg;
  int jpeg_quality = 80;  // 1..100
  void Check() const;     // throws std::invalid_argument naming the bad field
};

// <img> holding `image` (8-bit gray or BGR) as a data: URI, with its width and height (after
// scaling) as attributes. Throws std::invalid_argument for an empty image or one OpenCV cannot
// encode.
std::string HtmlImage(const cv::Mat& image, const std::string& alt,
                      const ImageEmbedOptions& options);

struct HtmlCell {
  std::string html;      // the cell's content (already markup: escape text with HtmlEscape)
  std::string sort_key;  // sorting: a number sorts numerically, else as text; empty: the content
};

struct HtmlTable {
  std::string id;                   // element id (may be empty)
  std::vector<std::string> header;  // empty: no header row
  std::vector<std::vector<HtmlCell>> rows;
  bool sortable = false;  // a click on a header cell sorts by that column (again: reversed)
};

std::string HtmlTableMarkup(const HtmlTable& table);

// The whole page: doctype, UTF-8, the title, an inline style sheet, `body_html` and the script
// that makes sortable tables sort.
std::string HtmlDocument(const std::string& title, const std::string& body_html);

}  // namespace camreloc
