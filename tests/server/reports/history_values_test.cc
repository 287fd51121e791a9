// The shared extraction table of the gyro history and the fleet control
// charts (server/reports/history_values.cc): the path layout per
// coefficient and how a value and its SE are read back.
#include "reports/history_values.h"

#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace servodrift::server {
namespace {

using nlohmann::json;

constexpr double kTol = 1e-12;

HistoryExtractor Of(const std::vector<std::string>& keys) {
  std::vector<const HistoryCoefficient*> cs;
  for (const std::string& k : keys) cs.push_back(FindHistoryCoefficient(k));
  return HistoryExtractor(std::move(cs));
}

TEST(HistoryValues, PathsPerCoefficient) {
  const HistoryExtractor x = Of({"a0_deg_per_h", "residual_std_inner_arcsec", "warmup_h"});
  const std::vector<std::string> expected = {"$.drift.a0_deg_per_h",
                                             "$.drift.a0_deg_per_h_se",
                                             "$.residuals.inner.std_arcsec",
                                             "$.residuals.inner.std_ci_low_arcsec",
                                             "$.residuals.inner.std_ci_high_arcsec",
                                             "$.robustness.warmup_used_h",
                                             "$.options.warmup_h",
                                             "$.options.warmup_max_h"};
  EXPECT_EQ(x.paths(), expected);
  EXPECT_EQ(x.size(), 3u);
  EXPECT_STREQ(x.coefficient(1).unit, "arcsec");
  EXPECT_EQ(FindHistoryCoefficient("nope"), nullptr);
  EXPECT_EQ(HistoryCoefficients().size(), 10u);
}

TEST(HistoryValues, ValueAndStandardError) {
  const HistoryExtractor x = Of({"a0_deg_per_h", "residual_std_inner_arcsec", "warmup_h"});
  // a0 with its SE; the std's SE from its 95 % interval; an auto warm-up.
  const json v = json::array({0.05, 0.01, 2.0, 1.8, 2.3, 4.5, "auto", 8.0});
  auto a0 = x.Extract(v, 0);
  ASSERT_TRUE(a0);
  EXPECT_EQ(a0->value, 0.05);
  EXPECT_EQ(a0->se, 0.01);
  auto sd = x.Extract(v, 1);
  ASSERT_TRUE(sd);
  EXPECT_NEAR(sd->se, 0.5 / (2 * 1.959963984540054), kTol);
  auto w = x.Extract(v, 2);
  ASSERT_TRUE(w);
  EXPECT_EQ(w->value, 4.5);
  EXPECT_EQ(w->se, kHistoryWarmupSeH);
  // A missing SE is NaN; a missing value no point at all.
  const json no_se = json::array({0.05, nullptr, nullptr, 1.8, 2.3, 4.5, 3.0, 8.0});
  EXPECT_TRUE(std::isnan(x.Extract(no_se, 0)->se));
  EXPECT_FALSE(x.Extract(no_se, 1));  // no value either: its std is null
  EXPECT_FALSE(x.Extract(json::array({nullptr, 0.01}), 0));
  EXPECT_FALSE(x.Extract(json("not an array"), 0));
  // A fixed warm-up (not "auto") or one censored at warmup_max_h: none.
  EXPECT_FALSE(x.Extract(no_se, 2));
  EXPECT_FALSE(x.Extract(json::array({0, 0, 0, 0, 0, 8.0, "auto", 8.0}), 2));
}

// ValuesOf reads the same paths from a parsed fit (compare, api/compare.cc):
// absent paths and a wrong shape give null, a reversed interval no SE.
TEST(HistoryValues, ValuesOfAParsedFit) {
  const HistoryExtractor x = Of({"a0_deg_per_h", "residual_std_inner_arcsec", "b1_per_h"});
  const json fit = {
      {"drift", {{"a0_deg_per_h", 0.01}, {"a0_deg_per_h_se", 0.002}, {"b1_per_h", "x"}}},
      {"residuals",
       {{"inner",
         {{"std_arcsec", 2.0}, {"std_ci_low_arcsec", 2.1}, {"std_ci_high_arcsec", 1.9}}}}}};
  const json values = x.ValuesOf(fit);
  ASSERT_TRUE(values.is_array());
  ASSERT_EQ(values.size(), x.paths().size());
  const auto a0 = x.Extract(values, 0);
  ASSERT_TRUE(a0.has_value());
  EXPECT_NEAR(a0->value, 0.01, kTol);
  EXPECT_NEAR(a0->se, 0.002, kTol);
  const auto std_inner = x.Extract(values, 1);
  ASSERT_TRUE(std_inner.has_value());
  EXPECT_NEAR(std_inner->value, 2.0, kTol);
  EXPECT_TRUE(std::isnan(std_inner->se));          // high < low: no SE
  EXPECT_FALSE(x.Extract(values, 2).has_value());  // not a number
  EXPECT_TRUE(values.back().is_null());            // b1_per_h_se absent
  const json not_an_object = x.ValuesOf(json(3.0));
  EXPECT_EQ(not_an_object, json(std::vector<json>(x.paths().size(), nullptr)));
}

}  // namespace
}  // namespace servodrift::server
