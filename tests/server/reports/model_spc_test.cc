// The report side of the fleet control charts (reports/model_spc.h,
// report_builder.h): a period report's "models" block renders as an
// "Out of control" table naming rule, serials and points, a capability
// row and the I-MR chart SVG; a metric without a chart has no SVG.
#include "reports/model_spc.h"

#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <string>

#include "reports/report_builder.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

json Metric() {
  json points = json::array();
  json mr = json::array({nullptr});
  for (int i = 0; i < 6; ++i) {
    points.push_back({{"serial", i % 2 ? "SN-B" : "SN-A"},
                      {"run", 10 + i},
                      {"fit", 100 + i},
                      {"t", 1.75e9 + i},
                      {"value", i == 4 ? 5.0 : 0.1 * i},
                      {"se", 0.01}});
    if (i > 0) mr.push_back(0.1);
  }
  return {
      {"unit", "deg/h"},
      {"label", "a0"},
      {"points", points},
      {"chart",
       {{"n", 6},
        {"centre", 1},
        {"sigma_within", 0.5},
        {"sigma_overall", 1},
        {"lcl", -0.5},
        {"ucl", 2.5}}},
      {"mr", {{"values", mr}, {"centre", 0.1}, {"ucl", 0.33}, {"lcl", 0}, {"above", {4}}}},
      {"violations",
       {{{"rule", 1},
         {"name", "one point beyond 3 sigma"},
         {"indices", {4}},
         {"serials", {"SN-A"}},
         {"runs", {14}}}}},
      {"out_of_control", true},
      {"limit",
       {{"key", "a0_abs_deg_per_h"}, {"value", 6}, {"source", "profile"}, {"two_sided", true}}},
      {"capability", {{"cpk", 1.23456}, {"cpk_ci_low", 0.9}, {"cpk_ci_high", 1.5}, {"ppk", 0.8}}},
      {"capability_reason", nullptr}};
}

TEST(ModelSpcReport, OutOfControlSectionAndChart) {
  json report = BuildReport(ReportMeta{}, {});
  json no_chart = {{"unit", "h"},
                   {"label", "warm-up"},
                   {"points", json::array()},
                   {"chart", nullptr},
                   {"violations", json::array()},
                   {"capability", nullptr},
                   {"capability_reason", "no control chart"}};
  report["models"] = {{{"model", "ESG-M"},
                       {"campaigns", 6},
                       {"gyros", 2},
                       {"out_of_control", true},
                       {"analysis", {{"inputs_sha256", "abc123"}, {"software_version", "9.9"}}},
                       {"metrics", {{"a0", Metric()}, {"warmup_h", no_chart}}}}};
  const std::string html = RenderReportHtml(report);
  EXPECT_NE(html.find("Fleet control charts per gyro model"), std::string::npos);
  EXPECT_NE(html.find("Model ESG-M: 6 campaign(s) of 2 gyro(s) — out of control"),
            std::string::npos);
  EXPECT_NE(html.find("Out of control"), std::string::npos);
  EXPECT_NE(html.find("Nelson 1"), std::string::npos);
  EXPECT_NE(html.find("one point beyond 3 sigma"), std::string::npos);
  EXPECT_NE(html.find("5 (SN-A run #14)"), std::string::npos);  // point 5 = index 4
  EXPECT_NE(html.find("1.23"), std::string::npos);              // Cpk
  EXPECT_NE(html.find("abc123"), std::string::npos);            // the inputs' hash
  EXPECT_NE(html.find("I-MR chart of a0"), std::string::npos);
  EXPECT_EQ(html.find("I-MR chart of warmup_h"), std::string::npos);
  // Without models (a run report) the section is absent.
  EXPECT_EQ(RenderReportHtml(BuildReport(ReportMeta{}, {})).find("Fleet control charts"),
            std::string::npos);
}

TEST(ModelSpcReport, SvgMarksFiredPointsAndHasTwoPanels) {
  const std::string svg = ModelSpcSvg(Metric(), "ESG-M a0");
  ASSERT_FALSE(svg.empty());
  EXPECT_NE(svg.find("<svg"), std::string::npos);
  EXPECT_NE(svg.find("fill=\"#c0262d\""), std::string::npos);  // the fired point
  EXPECT_NE(svg.find("moving range"), std::string::npos);
  EXPECT_NE(svg.find("UCL"), std::string::npos);
  json none = Metric();
  none["chart"] = nullptr;
  EXPECT_TRUE(ModelSpcSvg(none, "x").empty());
}

}  // namespace
}  // namespace servodrift::server
