// The report of tracking metrics (eval/track_report.hpp): the Table II layout's rows and
// columns, the markdown tables, the plots' series, and the files written.
#include "eval/track_report.hpp"

#include <filesystem>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "core/fs.hpp"

namespace airtrack::eval {
namespace {

TrackMetrics metrics(double p, double r, double p_track_near, double err_near) {
  TrackMetrics m;
  m.precision = p;
  m.recall = r;
  m.fppi = 0.25;
  m.are_deg_s = 0.85;
  m.frames = 40;
  m.above.precision = 0.5;
  m.below.recall = 0.125;
  RangeTrackBin near_bin{0, 200, 10, 5, p_track_near, 4, err_near, err_near, wilson_interval(5, 10),
                         3};
  RangeTrackBin far_bin{200, 1000, 0, 0, NAN, 0, NAN, NAN};
  m.by_range = {near_bin, far_bin};
  return m;
}

TEST(TrackReport, TableIILayoutHasOneColumnPerBranch) {
  const std::vector<ReportColumn> cols = {{"SC off", metrics(0.5, 0.75, 0.5, 0.1)},
                                          {"SC on", metrics(1.0, 0.5, 0.3, 0.2)}};
  const std::string t = format_track_table(cols);
  EXPECT_NE(t.find("SC off"), std::string::npos);
  EXPECT_NE(t.find("SC on"), std::string::npos);
  // Rows: the metric, then SC off, then SC on; undefined EDR as "-".
  EXPECT_NE(t.find("P                                0.5000       1.0000"), std::string::npos) << t;
  EXPECT_NE(t.find("R                                0.7500       0.5000"), std::string::npos) << t;
  EXPECT_NE(t.find("EDR                                   -            -"), std::string::npos) << t;
  EXPECT_NE(t.find("ARE (deg/s)                       0.850        0.850"), std::string::npos) << t;

  const std::string md = markdown_report("title", {{"frames", "40"}}, cols);
  EXPECT_NE(md.find("# title\n\n- frames: 40\n"), std::string::npos) << md;
  EXPECT_NE(md.find("| metric | SC off | SC on |"), std::string::npos) << md;
  EXPECT_NE(md.find("| P | 0.5000 | 1.0000 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| above | 0.5000 | - | 0.5000 | - |"), std::string::npos) << md;
  EXPECT_NE(md.find("| below | - | 0.1250 | - | 0.1250 |"), std::string::npos) << md;
  // Wilson 95 % of 5 / 10: centre 0.5, half 1.95996 / 1.38415 x sqrt(0.025 + 0.0096) = 0.2634.
  EXPECT_NE(md.find("| 0-200 | 3 | 10 | 0.500 | 0.237-0.763 | 0.100 | 3 | 10 | 0.300 | "
                    "0.237-0.763 | 0.200 |"),
            std::string::npos)
      << md;
  EXPECT_NE(md.find("| 200-1000 | 0 | 0 | - | - | - | 0 | 0 | - | - | - |"), std::string::npos)
      << md;
  // The text table's by-range block: objects and frames, then each column's P(track) [interval].
  EXPECT_NE(t.find("P(track) by range   objects   frames  SC off               SC on"),
            std::string::npos)
      << t;
  EXPECT_NE(t.find("0-200 m                   3       10  0.500 [0.24-0.76]    0.300 [0.24-0.76]"),
            std::string::npos)
      << t;
  EXPECT_NE(t.find("200-1000 m                0        0  -                    -"),
            std::string::npos)
      << t;
  EXPECT_NE(md.find("(p_track_vs_range.png)"), std::string::npos);
}

TEST(TrackReport, PlotsHaveOnePointPerBinAndTheAstmLines) {
  const std::vector<ReportColumn> cols = {{"SC off", metrics(0.5, 0.75, 0.5, 0.1)},
                                          {"SC on", metrics(1.0, 0.5, 0.3, 0.2)}};
  const plot::Chart p = p_track_chart(cols);
  ASSERT_EQ(p.series.size(), 2u);
  ASSERT_EQ(p.series[1].points.size(), 2u);
  EXPECT_DOUBLE_EQ(p.series[1].points[0].y, 0.3);
  EXPECT_TRUE(std::isnan(p.series[1].points[1].y));
  EXPECT_EQ(p.x_tick_labels, (std::vector<std::string>{"0-200", "200-1000"}));
  ASSERT_EQ(p.references.size(), 1u);
  EXPECT_DOUBLE_EQ(p.references[0].y, 0.95);
  const plot::Chart e = range_error_chart(cols);
  EXPECT_DOUBLE_EQ(e.series[0].points[0].y, 0.1);
  EXPECT_DOUBLE_EQ(e.references[0].y, 0.15);

  const auto dir = std::filesystem::temp_directory_path() / "airtrack_track_report_test";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  write_track_report(dir, "t", {}, cols);
  for (const char* png : {kPTrackPlot, kRangeErrorPlot}) {
    const cv::Mat img = cv::imread((dir / png).string());
    EXPECT_EQ(img.cols, 800) << png;
  }
  EXPECT_NE(read_file(dir / kReportFile).find("| R | 0.7500 | 0.5000 |"), std::string::npos);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace airtrack::eval
