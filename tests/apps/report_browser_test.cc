// The reports of a small synthetic eval, track and calibrate run (`--report`) opened in headless
// Chromium through file://: the title and the per-row table are there, every image decodes with a
// non-zero size, the table sorts by a click, the page logs nothing to the console, and a
// screenshot is not blank. A broken page run through the same checks must fail them (the checks
// can fail). Skips when Chromium is absent.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <sstream>

#include "map/synthetic/synthetic_dataset.h"
#include "test_support.h"

namespace camreloc {
namespace {

namespace fs = std::filesystem;

// The first of chromium, chromium-browser on PATH; empty when none.
std::string FindChromium() {
  const char* path = std::getenv("PATH");
  std::stringstream dirs(path ? path : "");
  std::string dir;
  while (std::getline(dirs, dir, ':')) {
    for (const char* name : {"chromium", "chromium-browser"}) {
      const std::string candidate = dir + "/" + name;
      if (!dir.empty() && access(candidate.c_str(), X_OK) == 0) return candidate;
    }
  }
  return "";
}

std::string ReadText(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// At the top of <head>: collects script errors and failed resource loads (capture phase).
constexpr char kErrorCatcher[] = R"(<script>window.__errors = [];
window.addEventListener('error', function (e) {
  window.__errors.push(e.message ? String(e.message) : 'failed to load ' + e.target.tagName);
}, true);</script>)";

// At the end of <body>: once loaded, sorts the samples table by the column window.__sortBy with a
// click on its header and writes what the page shows into <pre id="probe"> (read back with
// --dump-dom).
constexpr char kProbe[] = R"(<script>window.addEventListener('load', function () {
  var table = document.getElementById('samples'), col = -1, sorted = [];
  var heads = table ? table.querySelectorAll('th') : [];
  heads.forEach(function (h, i) { if (h.textContent === window.__sortBy) col = i; });
  if (col >= 0) {
    heads[col].click();
    Array.prototype.forEach.call(table.tBodies[0].rows, function (r) {
      sorted.push(r.cells[col].getAttribute('data-sort'));
    });
  }
  var probe = {title: document.title, rows: table ? table.tBodies[0].rows.length : -1,
    images: Array.prototype.map.call(document.images, function (i) {
      return [i.naturalWidth, i.naturalHeight]; }),
    svgs: document.querySelectorAll('svg').length, sorted: sorted, errors: window.__errors};
  var pre = document.createElement('pre');
  pre.id = 'probe';
  pre.textContent = JSON.stringify(probe);
  document.body.appendChild(pre);
});</script>)";

struct PageCheck {
  nlohmann::json probe;
  std::vector<std::string> console;  // Chromium's CONSOLE log lines
};

class Browser {
 public:
  Browser(std::string chromium, std::string dir) : chromium_(std::move(chromium)), dir_(dir) {}

  // Opens a copy of `page` with the probe (sorting by the column headed `sort_by`) and returns
  // what it found.
  PageCheck Check(const std::string& page, const std::string& name,
                  const std::string& sort_by = "e_r (deg)") const {
    std::string html = ReadText(page);
    const std::size_t head = html.find("<head>"), body = html.rfind("</body>");
    EXPECT_NE(head, std::string::npos);
    EXPECT_NE(body, std::string::npos);
    html.insert(body, kProbe);
    html.insert(head + 6, kErrorCatcher + std::string("<script>window.__sortBy = '") + sort_by +
                              "';</script>");
    const std::string probed = dir_ + "/" + name + "_probe.html";
    test::WriteText(probed, html);
    const std::string dom = dir_ + "/" + name + ".dom", log = dir_ + "/" + name + ".log";
    EXPECT_EQ(Run("--enable-logging=stderr --v=0 --dump-dom file://" + probed, dom, log), 0)
        << ReadText(log);
    PageCheck check;
    std::stringstream lines(ReadText(log));
    for (std::string line; std::getline(lines, line);) {
      if (line.find(":CONSOLE") != std::string::npos) check.console.push_back(line);
    }
    const std::string text = ReadText(dom);
    const std::size_t at = text.find("<pre id=\"probe\">"), end = text.find("</pre>", at);
    if (at == std::string::npos || end == std::string::npos) {
      ADD_FAILURE() << "no probe in the DOM of " << probed;
      return check;
    }
    check.probe = nlohmann::json::parse(Unescape(text.substr(at + 16, end - at - 16)));
    return check;
  }

  // A screenshot of `page` at width x height.
  cv::Mat Screenshot(const std::string& page, int width, int height) const {
    const std::string png = dir_ + "/screenshot.png";
    fs::remove(png);
    EXPECT_EQ(Run("--hide-scrollbars --window-size=" + std::to_string(width) + "," +
                      std::to_string(height) + " --screenshot=" + png + " file://" + page,
                  dir_ + "/screenshot.out", dir_ + "/screenshot.log"),
              0)
        << ReadText(dir_ + "/screenshot.log");
    return cv::imread(png, cv::IMREAD_COLOR);
  }

 private:
  int Run(const std::string& args, const std::string& out, const std::string& err) const {
    const std::string cmd = "timeout 60 " + chromium_ +
                            " --headless --no-sandbox --disable-gpu --no-first-run "
                            "--user-data-dir=" +
                            dir_ + "/profile " + args + " > " + out + " 2> " + err;
    return std::system(cmd.c_str());
  }

  // The text of an element as the DOM serializer writes it.
  static std::string Unescape(std::string s) {
    for (const auto& [entity, c] : {std::pair<std::string, std::string>{"&lt;", "<"},
                                    {"&gt;", ">"},
                                    {"&nbsp;", " "},
                                    {"&amp;", "&"}}) {
      for (std::size_t at = s.find(entity); at != std::string::npos; at = s.find(entity, at + 1))
        s.replace(at, entity.size(), c);
    }
    return s;
  }

  std::string chromium_, dir_;
};

// The checks every page must pass: the title, `rows` rows sorted ascending by the probe's click,
// `images` images that all decode, `svgs` inline plots, no script error and no console message.
void ExpectPageRendered(const PageCheck& page, const std::string& title, std::size_t rows,
                        std::size_t images, std::size_t svgs) {
  const nlohmann::json& p = page.probe;
  ASSERT_TRUE(p.is_object());
  EXPECT_EQ(p["title"].get<std::string>().rfind(title, 0), 0u) << p["title"];
  EXPECT_EQ(p["rows"], rows);
  EXPECT_EQ(p["svgs"], svgs);
  ASSERT_EQ(p["images"].size(), images);
  for (const auto& size : p["images"]) {
    EXPECT_GT(size[0].get<int>(), 0) << p["images"];
    EXPECT_GT(size[1].get<int>(), 0) << p["images"];
  }
  ASSERT_EQ(p["sorted"].size(), rows);
  std::vector<double> sorted;
  for (const auto& key : p["sorted"]) {
    if (!key.is_null() && !key.get<std::string>().empty())
      sorted.push_back(std::stod(key.get<std::string>()));
  }
  EXPECT_FALSE(sorted.empty());
  for (std::size_t i = 1; i < sorted.size(); ++i)
    EXPECT_LE(sorted[i - 1], sorted[i]) << p["sorted"];
  EXPECT_TRUE(p["errors"].empty()) << p["errors"];
  EXPECT_TRUE(page.console.empty()) << page.console.front();
}

TEST(ReportInBrowser, SyntheticEvalReportRenders) {
  const std::string chromium = FindChromium();
  if (chromium.empty())
    GTEST_SKIP() << "chromium is not installed (apt-get install chromium): the report is not "
                    "checked in a browser";
  const std::string dir = test::TempDir("report_browser", "", /*fresh=*/true);
  WriteSyntheticDataset(test::SmallStreet(5), dir + "/sequence");
  // 3 frames x 2 priors, 2 of them in detail.
  const std::string eval = std::string(CAMRELOC_CLI) + " --quiet -j 2 eval --dataset " + dir +
                           "/sequence --trials 2 --seed 1 --max-yaw 3 --shift 0.3 --report "
                           "--report-samples 2 --out " +
                           dir + "/eval > " + dir + "/eval.log 2>&1";
  ASSERT_EQ(std::system(eval.c_str()), 0) << ReadText(dir + "/eval.log");
  const std::string report = dir + "/eval/report.html";
  ASSERT_TRUE(fs::exists(report)) << ReadText(dir + "/eval.log");

  const Browser browser(chromium, dir);
  // 6 rows, 2 details x (prior, estimate, truth, matches, intensity), the e_r and e_t curves,
  // failure reasons and time per stage.
  ExpectPageRendered(browser.Check(report, "report"), "camreloc eval: ", 6, 10, 4);

  const cv::Mat shot = browser.Screenshot(report, 1200, 1600);
  ASSERT_EQ(shot.size(), cv::Size(1200, 1600));
  cv::Scalar mean, stddev;
  cv::meanStdDev(shot, mean, stddev);
  EXPECT_GT(stddev[0], 10.0) << "the screenshot is blank";

  // The same checks on a broken page: a script error and an image that does not decode.
  test::WriteText(dir + "/broken.html",
                  "<!DOCTYPE html><html><head><title>broken</title></head><body>"
                  "<img src=\"data:image/png;base64,AAAA\"><script>noSuchFunction();</script>"
                  "</body></html>");
  const PageCheck broken = browser.Check(dir + "/broken.html", "broken");
  EXPECT_FALSE(broken.console.empty());
  EXPECT_FALSE(broken.probe["errors"].empty());
  ASSERT_EQ(broken.probe["images"].size(), 1u);
  EXPECT_EQ(broken.probe["images"][0][0], 0);
  EXPECT_EQ(broken.probe["rows"], -1);
}

// track and calibrate on the same kind of synthetic street: their pages pass the same checks.
TEST(ReportInBrowser, SyntheticTrackAndCalibrateReportsRender) {
  const std::string chromium = FindChromium();
  if (chromium.empty())
    GTEST_SKIP() << "chromium is not installed (apt-get install chromium): the reports are not "
                    "checked in a browser";
  const std::string dir = test::TempDir("report_browser_track", "", /*fresh=*/true);
  // Full-size camera and 64 beams (the small street's 480x160 view is too small to track).
  WriteSyntheticDataset(test::StraightStreet(11, 3), dir + "/sequence");
  const std::string cli = std::string(CAMRELOC_CLI) + " --quiet -j 2 ";
  const auto run = [&](const std::string& args, const std::string& log) {
    const std::string cmd = cli + args + " > " + dir + "/" + log + " 2>&1";
    return std::system(cmd.c_str());
  };
  ASSERT_EQ(run("map build --dataset " + dir + "/sequence --out " + dir + "/map", "map.log"), 0)
      << ReadText(dir + "/map.log");
  ASSERT_EQ(run("track --dataset " + dir + "/sequence --map " + dir +
                    "/map --frames 000000,000001,000002 --matcher dense --report "
                    "--report-samples 2 --out " +
                    dir + "/track",
                "track.log"),
            0)
      << ReadText(dir + "/track.log");
  ASSERT_EQ(run("calibrate --dataset " + dir +
                    "/sequence --frames 000000,000002 --matcher dense "
                    "--report --out " +
                    dir + "/calibrate",
                "calibrate.log"),
            0)
      << ReadText(dir + "/calibrate.log");

  const Browser browser(chromium, dir);
  // Track: 3 frames, the trajectory and 2 details x (prediction, estimate, truth, intensity,
  // matches); errors over time (2), time per stage (tracking, wide search), states, loss reasons
  // (none: the chart says so).
  const PageCheck track = browser.Check(dir + "/track/report.html", "track");
  ExpectPageRendered(track, "camreloc track: ", 3, 1 + 2 * 5, 6);
  // Calibrate: 2 frames x (guess, own estimate, joint estimate, intensity, matches); consistency
  // in rotation and translation, failure reasons, time per stage.
  const PageCheck calibrate =
      browser.Check(dir + "/calibrate/report.html", "calibrate", "to joint (deg)");
  ExpectPageRendered(calibrate, "camreloc calibrate: ", 2, 2 * 5, 4);
  const cv::Mat shot = browser.Screenshot(dir + "/calibrate/report.html", 1200, 1600);
  ASSERT_EQ(shot.size(), cv::Size(1200, 1600));
  cv::Scalar mean, stddev;
  cv::meanStdDev(shot, mean, stddev);
  EXPECT_GT(stddev[0], 10.0) << "the screenshot is blank";
}

}  // namespace
}  // namespace camreloc
