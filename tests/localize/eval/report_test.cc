// The HTML run reports: base64 and escaping against literal values, embedded images decoded back,
// the choice of detailed samples, and the page of a small synthetic eval (every piece present,
// nothing that reaches the network).
#include "localize/eval/report.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <set>

#include "localize/eval/html_page.h"
#include "localize/eval/svg_plot.h"
#include "map/io/frames_io.h"
#include "test_support.h"

namespace camreloc {
namespace {

int Count(const std::string& text, const std::string& part) {
  int n = 0;
  for (std::size_t at = text.find(part); at != std::string::npos; at = text.find(part, at + 1)) ++n;
  return n;
}

std::vector<unsigned char> DecodeBase64(const std::string& text) {
  const std::string alphabet = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::vector<unsigned char> out;
  unsigned int bits = 0;
  int count = 0;
  for (const char c : text) {
    if (c == '=') break;
    bits = (bits << 6) | static_cast<unsigned int>(alphabet.find(c));
    if (++count % 4 == 0) {
      out.insert(out.end(),
                 {static_cast<unsigned char>(bits >> 16), static_cast<unsigned char>(bits >> 8),
                  static_cast<unsigned char>(bits)});
      bits = 0;
    }
  }
  if (count % 4 == 2) out.push_back(static_cast<unsigned char>(bits >> 4));
  if (count % 4 == 3)
    out.insert(out.end(),
               {static_cast<unsigned char>(bits >> 10), static_cast<unsigned char>(bits >> 2)});
  return out;
}

// The images embedded in `html` (data: URIs of <img> tags written by HtmlImage), in order.
struct Embedded {
  std::string format;  // "png", "jpeg"
  std::vector<unsigned char> bytes;
  int width = 0, height = 0;  // the tag's attributes
};

std::vector<Embedded> EmbeddedImages(const std::string& html) {
  std::vector<Embedded> images;
  const std::string start = "<img src=\"data:image/";
  for (std::size_t at = html.find(start); at != std::string::npos; at = html.find(start, at + 1)) {
    Embedded e;
    const std::size_t format = at + start.size(), data = html.find(";base64,", format) + 8;
    e.format = html.substr(format, data - 8 - format);
    const std::size_t end = html.find('"', data);
    e.bytes = DecodeBase64(html.substr(data, end - data));
    const std::size_t w = html.find(" width=\"", end) + 8, h = html.find(" height=\"", end) + 9;
    e.width = std::stoi(html.substr(w));
    e.height = std::stoi(html.substr(h));
    images.push_back(std::move(e));
  }
  return images;
}

std::vector<unsigned char> Bytes(const std::string& s) { return {s.begin(), s.end()}; }

TEST(HtmlPage, Base64MatchesRfc4648) {
  EXPECT_EQ(Base64(Bytes("")), "");
  EXPECT_EQ(Base64(Bytes("f")), "Zg==");
  EXPECT_EQ(Base64(Bytes("fo")), "Zm8=");
  EXPECT_EQ(Base64(Bytes("foo")), "Zm9v");
  EXPECT_EQ(Base64(Bytes("foob")), "Zm9vYg==");
  EXPECT_EQ(Base64(Bytes("fooba")), "Zm9vYmE=");
  EXPECT_EQ(Base64(Bytes("foobar")), "Zm9vYmFy");
  const std::vector<unsigned char> high = {0xff, 0xfe, 0x00, 0x80};
  EXPECT_EQ(Base64(high), "//4AgA==");
  EXPECT_EQ(DecodeBase64(Base64(high)), high);
}

TEST(HtmlPage, EscapesMarkup) {
  EXPECT_EQ(HtmlEscape("a<b> & \"c\" 'd'"), "a&lt;b&gt; &amp; &quot;c&quot; &#39;d&#39;");
}

TEST(HtmlPage, EmbeddedImageDecodesToTheScaledPicture) {
  cv::Mat image(300, 1000, CV_8UC3, cv::Scalar(20, 40, 60));
  cv::rectangle(image, {100, 50}, {400, 250}, cv::Scalar(0, 0, 255), cv::FILLED);
  ImageEmbedOptions options;
  options.max_width_px = 500;
  options.format = ImageFormat::kPng;
  const std::string tag = HtmlImage(image, "a \"test\"", options);
  EXPECT_NE(tag.find(" alt=\"a &quot;test&quot;\""), std::string::npos) << tag.substr(0, 100);
  const std::vector<Embedded> embedded = EmbeddedImages(tag);
  ASSERT_EQ(embedded.size(), 1u);
  EXPECT_EQ(embedded[0].format, "png");
  EXPECT_EQ(embedded[0].width, 500);
  EXPECT_EQ(embedded[0].height, 150);
  const cv::Mat back = cv::imdecode(embedded[0].bytes, cv::IMREAD_COLOR);
  ASSERT_EQ(back.size(), cv::Size(500, 150));
  EXPECT_EQ(back.at<cv::Vec3b>(75, 100), cv::Vec3b(0, 0, 255));  // inside the red rectangle
  EXPECT_EQ(back.at<cv::Vec3b>(10, 400), cv::Vec3b(20, 40, 60));
  // A small image keeps its size.
  options.format = ImageFormat::kJpeg;
  EXPECT_NE(HtmlImage(image(cv::Rect(0, 0, 200, 100)), "small", options).find("width=\"200\""),
            std::string::npos);
  test::ExpectError([&] { HtmlImage(cv::Mat(), "empty", options); }, {"empty image", "empty"});
  options.jpeg_quality = 0;
  test::ExpectError([&] { HtmlImage(image, "q", options); }, {"jpeg_quality"});
}

TEST(HtmlPage, SortableTableAndDocument) {
  HtmlTable table;
  table.id = "t";
  table.sortable = true;
  table.header = {"name", "value"};
  table.rows = {{{"x&amp;y", ""}, {"1.5", "1.5"}}};
  const std::string html = HtmlTableMarkup(table);
  EXPECT_NE(html.find("<table id=\"t\" class=\"sortable\">"), std::string::npos) << html;
  EXPECT_NE(html.find("<td data-sort=\"1.5\">1.5</td>"), std::string::npos) << html;
  const std::string page = HtmlDocument("T <1>", html);
  EXPECT_NE(page.find("<title>T &lt;1&gt;</title>"), std::string::npos);
  EXPECT_EQ(page.rfind("<!DOCTYPE html>", 0), 0u);
  EXPECT_NE(page.find("table.sortable"), std::string::npos);  // the sorting script
}

TEST(SvgPlot, CurvesBarsAndBadAxes) {
  PlotAxes axes;
  axes.title = "e <r>";
  axes.x_max = 10.0;
  axes.x_marks = {2.0};
  const std::string svg = SvgLinePlot(
      axes, {{"one", "#000", {0, 5, 20}, {0, 0.5, 2}, false}, {"two", "#f00", {0}, {0}, true}});
  EXPECT_EQ(Count(svg, "<polyline"), 2);
  EXPECT_NE(svg.find("e &lt;r&gt;"), std::string::npos);
  EXPECT_NE(svg.find(">one</text>"), std::string::npos);
  // Points beyond the axes are clamped to the plot area (x: 56 .. 444 px, y: 30 .. 256 px).
  EXPECT_NE(svg.find("444.0,30.0"), std::string::npos) << svg;
  axes.x_max = 0.0;
  test::ExpectError([&] { SvgLinePlot(axes, {}); }, {"PlotAxes.x_max"});
  const std::string bars = SvgBarChart("reasons", " ms", {{"a", 2.0, 3.0, "#00f"}, {"b", 1.0}});
  EXPECT_EQ(Count(bars, "<rect"), 2);
  EXPECT_NE(bars.find("2 ms (3 ms)"), std::string::npos) << bars;
  test::ExpectError([&] { SvgBarChart("x", "", {{"neg", -1.0}}); }, {"neg", ">= 0"});
}

EvalSample HandMade(int i, double e_r_deg, const std::string& failure = "") {
  EvalSample s;
  s.frame_id = "frame<" + std::to_string(i / 2) + ">";
  s.trial = i % 2;
  s.result.success = failure.empty();
  s.result.failure_reason = failure;
  s.error.rotation_deg = e_r_deg;
  s.error.center_m = 0.1;
  s.prior_error.rotation_deg = 8.0;
  s.prior_error.center_m = 1.0;
  s.result.timings = {10.0 + i, 20.0, 5.0, 40.0 + i};
  return s;
}

TEST(PickDetailedSamples, WorstBestAndRandomFew) {
  std::vector<EvalSample> samples;
  // Rotation errors 0.5 ... 10 deg in a shuffled order: sample i has (7 i mod 20 + 1) / 2.
  for (int i = 0; i < 20; ++i) samples.push_back(HandMade(i, 0.5 * ((7 * i) % 20 + 1)));
  ReportOptions o;
  o.detailed_samples = 7;
  const std::vector<DetailedSample> picks = PickDetailedSamples(o, samples);
  ASSERT_EQ(picks.size(), 7u);
  // 3 worst (10, 9.5, 9 deg), 2 best (0.5, 1 deg), 2 random from the rest.
  const double expected[] = {10.0, 9.5, 9.0, 0.5, 1.0};
  for (int k = 0; k < 5; ++k) EXPECT_EQ(samples[picks[k].index].error.rotation_deg, expected[k]);
  EXPECT_EQ(picks[0].why, "worst 1");
  EXPECT_EQ(picks[3].why, "best 1");
  std::set<std::size_t> distinct;
  for (const DetailedSample& d : picks) distinct.insert(d.index);
  EXPECT_EQ(distinct.size(), 7u);
  for (int k = 5; k < 7; ++k) {
    EXPECT_EQ(picks[k].why, "random");
    EXPECT_GT(samples[picks[k].index].error.rotation_deg, 1.0);
    EXPECT_LT(samples[picks[k].index].error.rotation_deg, 9.0);
  }
  // Same seed, same picks.
  EXPECT_EQ(PickDetailedSamples(o, samples)[6].index, picks[6].index);
  o.detailed_samples = 50;  // more than there are: all, worst first
  const std::vector<DetailedSample> all = PickDetailedSamples(o, samples);
  ASSERT_EQ(all.size(), 20u);
  EXPECT_EQ(samples[all.front().index].error.rotation_deg, 10.0);
  EXPECT_EQ(samples[all.back().index].error.rotation_deg, 0.5);
  o.detailed_samples = 0;
  EXPECT_TRUE(PickDetailedSamples(o, samples).empty());
  o.detailed_samples = -1;
  test::ExpectError([&] { PickDetailedSamples(o, samples); }, {"detailed_samples"});
}

TEST(EvalHtmlReport, HandMadeSamplesWithoutDetails) {
  EvalReport report;
  report.dataset = "<script>alert(1)</script>";
  report.matcher = "dense";
  for (int i = 0; i < 6; ++i) {
    report.samples.push_back(HandMade(i, 1.0 + i,
                                      i < 2    ? "too few inliers (" + std::to_string(i) + ")"
                                      : i == 2 ? "prior outside the map"
                                               : ""));
  }
  report.summary = Summarize(report.samples);
  ReportOptions o;
  o.detailed_samples = 0;
  const std::string page = EvalHtmlReport(
      o, {"camreloc eval --dataset x", {{"git_commit", "abc123"}}}, EvalOptions{}, {}, report);
  EXPECT_EQ(page.find("<script>alert"), std::string::npos);  // escaped
  EXPECT_NE(page.find("&lt;script&gt;alert(1)"), std::string::npos);
  EXPECT_NE(page.find("camreloc eval --dataset x"), std::string::npos);
  EXPECT_NE(page.find("abc123"), std::string::npos);
  EXPECT_EQ(Count(page.substr(page.find("id=\"samples\"")), "<tr>"), 6 + 1);
  // The histogram buckets reasons without their numbers.
  const std::string histogram = page.substr(page.find("Failure reasons"));
  const std::string bars = histogram.substr(0, histogram.find("</svg>"));
  EXPECT_EQ(Count(bars, "<rect"), 2);
  EXPECT_NE(bars.find(">too few inliers</text>"), std::string::npos) << bars;
  EXPECT_NE(bars.find(">prior outside the map</text>"), std::string::npos) << bars;
  EXPECT_EQ(Count(page, "<img"), 0);
  EXPECT_NE(page.find("Left out: the other 6 samples"), std::string::npos);
  EXPECT_EQ(Count(page, "<svg"), 4);  // e_r, e_t curves, failure reasons, time per stage
}

// A small synthetic eval (single-frame mode): three frames, two priors each.
class SyntheticEval : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const std::string dir = test::TempDir("report", "sequence", /*fresh=*/true);
    WriteSyntheticDataset(test::SmallStreet(3), dir);
    frames_ = new std::vector<Frame>(LoadFrames(dir));
    options_ = new EvalOptions;
    options_->trials = 2;
    options_->seed = 1;
    options_->perturbation.max_yaw_deg = 3.0;
    options_->perturbation.translation_m = 0.3;
    report_ = new EvalReport(RunEvaluation(*options_, *frames_));
    report_->dataset = dir;
  }
  static void TearDownTestSuite() {
    delete report_;
    delete options_;
    delete frames_;
  }
  static std::vector<Frame>* frames_;
  static EvalOptions* options_;
  static EvalReport* report_;
};
std::vector<Frame>* SyntheticEval::frames_ = nullptr;
EvalOptions* SyntheticEval::options_ = nullptr;
EvalReport* SyntheticEval::report_ = nullptr;

TEST_F(SyntheticEval, PageHoldsSummaryTablePlotsAndDetails) {
  ASSERT_EQ(report_->samples.size(), 6u);
  ReportOptions o;
  o.detailed_samples = 2;
  const std::string page = EvalHtmlReport(o, {"cmd", {}}, *options_, *frames_, *report_);
  EXPECT_NE(page.find("<title>camreloc eval: "), std::string::npos);
  // Two details, each with the map at the prior, the estimate and the truth, the match picture
  // and the rendered intensity; each linked from its table row.
  EXPECT_EQ(Count(page, "<img "), 10);
  EXPECT_EQ(Count(page, "<h3 id=\"sample-"), 2);
  int linked = 0;
  const std::string anchor = "<h3 id=\"sample-";
  for (std::size_t at = page.find(anchor); at != std::string::npos;
       at = page.find(anchor, at + 1)) {
    const std::size_t id = at + 8, end = page.find('"', id);
    EXPECT_NE(page.find("<a href=\"#" + page.substr(id, end - id) + "\">"), std::string::npos)
        << page.substr(id, end - id);
    ++linked;
  }
  EXPECT_EQ(linked, 2);
  EXPECT_NE(page.find("2 of 6 samples are shown"), std::string::npos);
  EXPECT_NE(page.find("Left out: the other 4 samples"), std::string::npos);
  EXPECT_EQ(Count(page, "<figcaption>matches of the final round") +
                Count(page, "<figcaption>rendered view at the estimate (top), query (bottom): no"),
            2);
  // Self-contained: no external resource.
  EXPECT_EQ(page.find("src=\"http"), std::string::npos);
  EXPECT_EQ(page.find("<link"), std::string::npos);
  EXPECT_EQ(page.find("<script src"), std::string::npos);
  // Every image is a decodable JPEG of the size its tag says.
  const std::vector<Embedded> images = EmbeddedImages(page);
  ASSERT_EQ(images.size(), 10u);
  for (const Embedded& e : images) {
    EXPECT_EQ(e.format, "jpeg");
    const cv::Mat image = cv::imdecode(e.bytes, cv::IMREAD_COLOR);
    EXPECT_EQ(image.cols, e.width);
    EXPECT_EQ(image.rows, e.height);
  }
}

TEST_F(SyntheticEval, LocalizePageWithAndWithoutTruth) {
  const EvalSample& s = report_->samples.front();
  const Frame& frame = frames_->front();
  const MapSource source = MapSourceForFrame(frame, nullptr);
  const cv::Mat image = cv::imread(frame.image_path, cv::IMREAD_COLOR);
  LocalizeRecord record{"data",  frame.id, frame.image_path, "",
                        "dense", s.prior,  std::nullopt,     s.result};
  const ResultPictures no_truth =
      DrawResultPictures(RenderOptions{}, source, frame.camera, image, s.prior, s.result, {});
  EXPECT_TRUE(no_truth.overlay_truth.empty());
  EXPECT_EQ(no_truth.overlay_prior.size(), image.size());
  // The match picture: the rendered view above the query, at the final round's scale.
  const Camera round = frame.camera.Scaled(s.result.match_scale);
  EXPECT_EQ(no_truth.matches.size(), cv::Size(round.width, 2 * round.height));
  const std::string page = LocalizeHtmlReport({}, {"cmd", {}}, record, no_truth);
  EXPECT_NE(page.find("unknown (errors not shown)"), std::string::npos);
  EXPECT_EQ(Count(page, "<img "), 4);
  record.cam_from_map_gt = s.cam_from_map_gt;
  const std::string with_truth =
      LocalizeHtmlReport({}, {"cmd", {}}, record,
                         DrawResultPictures(RenderOptions{}, source, frame.camera, image, s.prior,
                                            s.result, s.cam_from_map_gt));
  EXPECT_EQ(Count(with_truth, "<img "), 5);
  EXPECT_NE(with_truth.find("map at the ground truth"), std::string::npos);
  EXPECT_NE(with_truth.find("e_r / e_t of the prior"), std::string::npos);
}

}  // namespace
}  // namespace camreloc
