// GET /api/v1/gyros/{serial}/history (server/api/gyro_history.cc) on a small
// seeded history with a known spread: synthetic stored fits, so the
// expected statistics are closed forms (core/METHOD.md §8).
#include "api/gyro_history.h"

#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <vector>

#include "support/api_fixture.h"

namespace servodrift::server {
namespace {

using nlohmann::json;
using test_support::ApiFixture;

constexpr double kTol = 1e-9;
constexpr double kDay = 86400.0;
constexpr double kT0 = 1.75e9;
constexpr double kSe = 0.01;  // every campaign's a0 and b0 SE, °/h

// A stored fit's JSON with the keys the history reads.
std::string FitJson(double a0, double b0, double std_inner) {
  json j = {{"drift",
             {{"a0_deg_per_h", a0},
              {"a0_deg_per_h_se", kSe},
              {"a1_per_h", 0.01},
              {"a1_per_h_se", 0.001},
              {"a2_per_h", 0.02},
              {"a2_per_h_se", 0.001},
              {"b0_deg_per_h", b0},
              {"b0_deg_per_h_se", kSe},
              {"b1_per_h", 0.03},
              {"b1_per_h_se", 0.001},
              {"b2_per_h", 0.04},
              {"b2_per_h_se", 0.001}}},
            {"model", {{"omega_d_rad_s", 7.29e-5}, {"omega_d_rad_s_se", 1e-8}}},
            {"residuals",
             {{"inner",
               {{"std_arcsec", std_inner},
                {"std_ci_low_arcsec", std_inner - 0.196},
                {"std_ci_high_arcsec", std_inner + 0.196}}},
              {"outer",
               {{"std_arcsec", 7.45}, {"std_ci_low_arcsec", 7.0}, {"std_ci_high_arcsec", 7.9}}}}},
            {"verdict", {{"result", "pass"}}}};
  return j.dump();
}

class GyroHistoryTest : public ApiFixture {
 protected:
  void SetUp() override {
    ApiFixture::SetUp();
    writer_->WithStore([](Store& s) { ASSERT_TRUE(s.CreateTable("T1", 40.0).ok()); });
  }

  // A run of `serial`; finished unless `active`.
  std::int64_t MakeRun(const std::string& serial, bool active = false) {
    std::int64_t id = 0;
    writer_->WithStore([&](Store& s) {
      RunSpec spec;
      spec.gyro_serial = serial;
      spec.gyro_model = "ESG";
      spec.table_name = "T1";
      auto run = s.CreateRun(spec);
      ASSERT_TRUE(run.ok()) << run.error().message;
      id = run->id;
      if (!active) {
        ASSERT_TRUE(s.FinishRun(id).ok());
      }
    });
    return id;
  }

  // A scheduled window result ("campaign", "day-k") or, with an empty key, a
  // manual fit; fit window from t.
  void SaveFit(std::int64_t run, const std::string& key, double t, const std::string& result,
               const std::string& status = "ok") {
    writer_->WithStore([&](Store& s) {
      FitSpec f;
      f.run_id = run;
      f.method = "refined";
      f.fit_from = t;
      f.fit_to = t + kDay;
      f.eval_from = t + kDay;
      f.eval_to = t + 2 * kDay;
      f.result_json = result;
      if (key.empty()) {
        ASSERT_TRUE(s.SaveFit(f).ok());
        return;
      }
      f.trigger = "schedule";
      WindowResultSpec w;
      w.fit = f;
      w.window_key = key;
      w.status = status;
      auto saved = s.SaveWindowResult(w);
      ASSERT_TRUE(saved.ok()) << saved.error().message;
    });
  }
};

TEST_F(GyroHistoryTest, SeededHistoryWithKnownSpread) {
  // Six finished campaigns 30 days apart. a0 scatters about 0.05 °/h by
  // far more than its SE (a known turn-on spread); b0 ages exactly
  // linearly by 0.02 °/h per 30 days; the inner residual std repeats.
  const std::vector<double> a0 = {0.050, 0.080, 0.020, 0.065, 0.035, 0.050};
  std::vector<std::int64_t> runs;
  for (std::size_t i = 0; i < a0.size(); ++i) {
    const double t = kT0 + 30.0 * kDay * static_cast<double>(i);
    const std::int64_t run = MakeRun("ESG-H1");
    runs.push_back(run);
    SaveFit(run, "campaign", t, FitJson(a0[i], 0.1 + 0.02 * static_cast<double>(i), 2.0));
  }
  // Not campaigns of the history: an active run, a finished run whose only
  // result is insufficient_data, and another gyro's run.
  SaveFit(MakeRun("ESG-H1", true), "campaign", kT0 + 400 * kDay, FitJson(9, 9, 9));
  const std::int64_t no_fit = MakeRun("ESG-H1");
  SaveFit(no_fit, "campaign", kT0 + 410 * kDay, "{}", "insufficient_data");
  SaveFit(MakeRun("ESG-OTHER"), "campaign", kT0, FitJson(9, 9, 9));

  Response res = Call("GET", "/api/v1/gyros/ESG-H1/history", "", "");
  ASSERT_EQ(res.status, 200) << res.body;
  const json h = Body(res);
  EXPECT_EQ(h["serial"], "ESG-H1");
  EXPECT_EQ(h["model"], "ESG");
  EXPECT_EQ(h["campaigns"], 6);
  EXPECT_EQ(h["skipped_runs"], json::array({no_fit}));
  ASSERT_EQ(h["coefficients"].size(), GyroHistoryKeys().size());

  const json& ca = h["coefficients"]["a0_deg_per_h"];
  EXPECT_EQ(ca["unit"], "deg/h");
  ASSERT_EQ(ca["points"].size(), 6u);
  for (std::size_t i = 0; i < 6; ++i) {
    EXPECT_EQ(ca["points"][i]["run_id"], runs[i]);
    EXPECT_DOUBLE_EQ(ca["points"][i]["value"].get<double>(), a0[i]);
    EXPECT_DOUBLE_EQ(ca["points"][i]["se"].get<double>(), kSe);
    EXPECT_DOUBLE_EQ(ca["points"][i]["t"].get<double>(), kT0 + 30.0 * kDay * double(i));
  }
  // Equal SEs: τ² = SS/(k−1) − s², the mean the plain mean, Q = SS/s².
  double mean = 0;
  for (double v : a0) mean += v / 6;
  double ss = 0;
  for (double v : a0) ss += (v - mean) * (v - mean);
  const json& rep = ca["repeatability"];
  EXPECT_NEAR(rep["tau2"].get<double>(), ss / 5 - kSe * kSe, kTol);
  EXPECT_NEAR(rep["tau"].get<double>(), std::sqrt(ss / 5 - kSe * kSe), kTol);
  EXPECT_NEAR(rep["mean"].get<double>(), mean, kTol);
  EXPECT_NEAR(rep["cochran_q"]["q"].get<double>(), ss / (kSe * kSe), 1e-6);
  EXPECT_EQ(rep["cochran_q"]["df"], 5);
  EXPECT_EQ(rep["test"], "cochran_q");
  EXPECT_TRUE(rep["f_test"].is_null());
  EXPECT_LT(rep["p"].get<double>(), 0.05);
  EXPECT_EQ(rep["significant"], true);
  EXPECT_EQ(rep["reading"], "turn-on repeatability dominates");
  EXPECT_LT(rep["tau2_ci_low"].get<double>(), rep["tau2"].get<double>());
  EXPECT_GT(rep["tau2_ci_high"].get<double>(), rep["tau2"].get<double>());

  // b0: an exact line, 0.02 °/h per 30 days; no run-to-run scatter.
  const json& ab = h["coefficients"]["b0_deg_per_h"]["aging"];
  EXPECT_NEAR(ab["slope_per_30d"].get<double>(), 0.02, kTol);
  EXPECT_EQ(ab["df"], 4);
  EXPECT_EQ(ab["tau2_residual"].get<double>(), 0.0);
  // slope_se = s/√Σ(x − x̄)², x = 0…5 (months): Σ = 17.5.
  EXPECT_NEAR(ab["slope_per_30d_se"].get<double>(), kSe / std::sqrt(17.5), kTol);
  // t = 0.02/0.00239 = 8.4 on 4 degrees of freedom.
  EXPECT_LT(ab["p"].get<double>(), 0.005);
  EXPECT_EQ(ab["slope_exceeds"], false);  // no limit given
  EXPECT_TRUE(ab["limits"]["slope_per_30d"].is_null());
  EXPECT_EQ(ab["limits"]["slope_source"], "none");  // the model has no profile
  EXPECT_TRUE(h["profile"].is_null());
  EXPECT_TRUE(h["alarms"].empty());
  // The residual std's SE is half its 95 % interval over z_0.975.
  const json& rs = h["coefficients"]["residual_std_inner_arcsec"];
  EXPECT_NEAR(rs["points"][0]["se"].get<double>(), 0.196 / 1.959963984540054, kTol);
  EXPECT_EQ(rs["repeatability"]["tau2"].get<double>(), 0.0);
  EXPECT_EQ(rs["repeatability"]["reading"], "consistent with in-run scatter");
  EXPECT_EQ(h["coefficients"]["omega_d_rad_s"]["points"].size(), 6u);

  // Alarm limits from the query: a0 jumps of 0.06 (0.08 → 0.02) and 0.045
  // exceed 0.04; b0's slope 0.02 exceeds 0.015.
  Response lim = Call("GET",
                      "/api/v1/gyros/ESG-H1/history?slope_limit=b0_deg_per_h:0.015&jump_limit="
                      "a0_deg_per_h:0.04,b0_deg_per_h:1",
                      "", "");
  ASSERT_EQ(lim.status, 200) << lim.body;
  const json l = Body(lim);
  const json& la = l["coefficients"]["a0_deg_per_h"]["aging"];
  EXPECT_EQ(la["jump_exceeds"], true);
  ASSERT_EQ(la["jumps_over_limit"].size(), 2u);
  EXPECT_EQ(la["jumps_over_limit"][0]["from_run"], runs[1]);
  EXPECT_EQ(la["jumps_over_limit"][0]["to_run"], runs[2]);
  EXPECT_EQ(la["jumps_over_limit"][1]["to_run"], runs[3]);
  EXPECT_NEAR(la["max_abs_jump"].get<double>(), 0.06, kTol);
  EXPECT_EQ(la["slope_exceeds"], false);
  EXPECT_EQ(l["coefficients"]["b0_deg_per_h"]["aging"]["slope_exceeds"], true);
  EXPECT_EQ(l["coefficients"]["b0_deg_per_h"]["aging"]["jump_exceeds"], false);

  EXPECT_EQ(Call("GET", "/api/v1/gyros/NOPE/history", "", "").status, 404);
  EXPECT_EQ(Call("GET", "/api/v1/gyros/ESG-H1/history?alpha=2", "", "").status, 400);
  EXPECT_EQ(Call("GET", "/api/v1/gyros/ESG-H1/history?slope_limit=zz:1", "", "").status, 400);
  EXPECT_EQ(Call("GET", "/api/v1/gyros/ESG-H1/history?jump_limit=a0_deg_per_h:x", "", "").status,
            400);
  // In the OpenAPI document, with its query parameters.
  const json doc = Body(Call("GET", "/api/v1/openapi.json", "", ""));
  ASSERT_TRUE(doc["paths"].contains("/api/v1/gyros/{serial}/history"));
}

TEST_F(GyroHistoryTest, FinalFitChoiceAndInRunEstimates) {
  // Campaign result preferred over a newer manual fit; a run with only a
  // manual fit uses it; rolling day-k results are the in-run estimates,
  // and with them the ANOVA F-test decides.
  const std::int64_t r1 = MakeRun("ESG-H2");
  SaveFit(r1, "campaign", kT0, FitJson(0.10, 0.1, 2));
  SaveFit(r1, "", kT0, FitJson(5.0, 0.1, 2));  // newer manual fit: not the final one
  SaveFit(r1, "day-1", kT0, FitJson(0.11, 0.1, 2));
  SaveFit(r1, "day-2", kT0 + kDay, FitJson(0.09, 0.1, 2));
  const std::int64_t r2 = MakeRun("ESG-H2");
  SaveFit(r2, "", kT0 + 30 * kDay, FitJson(0.20, 0.1, 2));
  SaveFit(r2, "day-1", kT0 + 30 * kDay, FitJson(0.21, 0.1, 2));
  SaveFit(r2, "day-2", kT0 + 31 * kDay, FitJson(0.19, 0.1, 2));
  Response res = Call("GET", "/api/v1/gyros/ESG-H2/history", "", "");
  ASSERT_EQ(res.status, 200) << res.body;
  const json h = Body(res);
  const json& ca = h["coefficients"]["a0_deg_per_h"];
  ASSERT_EQ(ca["points"].size(), 2u);
  EXPECT_EQ(ca["points"][0]["run_id"], r1);
  EXPECT_DOUBLE_EQ(ca["points"][0]["value"].get<double>(), 0.10);
  EXPECT_EQ(ca["points"][0]["in_run"], json::array({0.11, 0.09}));
  EXPECT_DOUBLE_EQ(ca["points"][1]["value"].get<double>(), 0.20);
  const json& rep = ca["repeatability"];
  EXPECT_EQ(rep["test"], "anova_f");
  // Groups {0.11, 0.09} and {0.21, 0.19}: MS_b = 2·(0.05² + 0.05²) = 0.01,
  // MS_w = 4·0.01²/2 = 0.0002, F = 50 on (1, 2).
  EXPECT_NEAR(rep["f_test"]["f"].get<double>(), 50.0, 1e-9);
  EXPECT_EQ(rep["f_test"]["df_between"], 1);
  EXPECT_EQ(rep["f_test"]["df_within"], 2);
  // P(F(1,2) ≥ 50) = P(|t_2| ≥ √50) = 1 − √50/√52.
  EXPECT_NEAR(rep["p"].get<double>(), 1 - std::sqrt(50.0 / 52.0), 1e-9);
  // Two campaigns: no aging trend (needs three), said as an error object.
  EXPECT_EQ(ca["aging"]["error"]["code"], "too_few_campaigns");
}

TEST_F(GyroHistoryTest, GyroWithoutFinishedCampaigns) {
  // Only an active run: no points, and each statistic says why it is absent.
  SaveFit(MakeRun("ESG-H3", true), "campaign", kT0, FitJson(0.1, 0.1, 2));
  Response res = Call("GET", "/api/v1/gyros/ESG-H3/history", "", "");
  ASSERT_EQ(res.status, 200) << res.body;
  const json h = Body(res);
  EXPECT_EQ(h["campaigns"], 0);
  for (const std::string& key : GyroHistoryKeys()) {
    const json& c = h["coefficients"][key];
    EXPECT_TRUE(c["points"].empty()) << key;
    EXPECT_EQ(c["repeatability"]["error"]["code"], "too_few_campaigns") << key;
    EXPECT_EQ(c["aging"]["error"]["code"], "too_few_campaigns") << key;
  }
}

// Aging alarms from the gyro model's acceptance profile (limits.aging,
// reports/aging_limits.h): two simulated gyros of one model, 8 monthly
// campaigns with scatter well under the stored SEs; one ages by 0.006 °/h
// per 30 days (over the profile's 0.002), the other by 0.0005 (under it).
// The query's limits replace the profile's, each limit on its own.
TEST_F(GyroHistoryTest, ProfileAgingLimitsRaiseAlarmsAndQueryOverrides) {
  const std::string profile = R"({"limits": {"a0_abs_deg_per_h": 0.5, "aging": {
      "a0_deg_per_h": {"max_slope_per_30d": 0.002},
      "b0_deg_per_h": {"max_slope_per_30d": 0.01, "max_jump": 0.03}}}})";
  ASSERT_EQ(Call("PUT", "/api/v1/profiles/ESG", profile).status, 200);
  std::mt19937_64 rng(20261222);
  std::normal_distribution<double> noise(0.0, 0.002);  // °/h, under kSe
  std::vector<std::int64_t> aging_runs;
  for (int i = 0; i < 8; ++i) {
    const double t = kT0 + 30.0 * kDay * i;
    const std::int64_t a = MakeRun("ESG-AGE");
    aging_runs.push_back(a);
    // b0 steps by 0.05 °/h between the 5th and the 6th campaign.
    SaveFit(a, "campaign", t, FitJson(0.05 + 0.006 * i + noise(rng), i < 5 ? 0.1 : 0.15, 2.0));
    SaveFit(MakeRun("ESG-OK"), "campaign", t,
            FitJson(0.05 + 0.0005 * i + noise(rng), 0.1 + noise(rng), 2.0));
  }

  const json aged = Body(Call("GET", "/api/v1/gyros/ESG-AGE/history", "", ""));
  EXPECT_EQ(aged["profile"], "ESG");
  const json& a0 = aged["coefficients"]["a0_deg_per_h"]["aging"];
  EXPECT_NEAR(a0["slope_per_30d"].get<double>(), 0.006, 0.001);
  EXPECT_EQ(a0["slope_exceeds"], true);
  EXPECT_EQ(a0["limits"]["slope_per_30d"], 0.002);
  EXPECT_EQ(a0["limits"]["slope_source"], "profile");
  EXPECT_TRUE(a0["limits"]["jump"].is_null());
  EXPECT_EQ(a0["limits"]["jump_source"], "none");
  const json& b0 = aged["coefficients"]["b0_deg_per_h"]["aging"];
  EXPECT_EQ(b0["jump_exceeds"], true);
  ASSERT_EQ(b0["jumps_over_limit"].size(), 1u);
  EXPECT_EQ(b0["jumps_over_limit"][0]["to_run"], aging_runs[5]);
  // The alarms list: a0's slope and b0's one jump (b0's step-fitted slope,
  // 0.05·(mean step) per 7 months, stays under its 0.01 limit).
  ASSERT_EQ(aged["alarms"].size(), 2u) << aged["alarms"].dump();
  EXPECT_EQ(aged["alarms"][0]["coefficient"], "a0_deg_per_h");
  EXPECT_EQ(aged["alarms"][0]["kind"], "slope");
  EXPECT_EQ(aged["alarms"][0]["limit_source"], "profile");
  EXPECT_EQ(aged["alarms"][1]["coefficient"], "b0_deg_per_h");
  EXPECT_EQ(aged["alarms"][1]["kind"], "jump");
  EXPECT_NEAR(aged["alarms"][1]["value"].get<double>(), 0.05, kTol);
  EXPECT_EQ(aged["alarms"][1]["from_run"], aging_runs[4]);
  EXPECT_EQ(aged["alarms"][1]["to_run"], aging_runs[5]);

  const json ok = Body(Call("GET", "/api/v1/gyros/ESG-OK/history", "", ""));
  const json& ok_a0 = ok["coefficients"]["a0_deg_per_h"]["aging"];
  EXPECT_LT(std::abs(ok_a0["slope_per_30d"].get<double>()), 0.002);
  EXPECT_EQ(ok_a0["slope_exceeds"], false);
  EXPECT_EQ(ok_a0["limits"]["slope_source"], "profile");
  EXPECT_TRUE(ok["alarms"].empty()) << ok["alarms"].dump();

  // The query overrides the profile limit by limit: a looser a0 slope limit
  // silences the alarm, b0's jump limit still comes from the profile.
  const json loose =
      Body(Call("GET", "/api/v1/gyros/ESG-AGE/history?slope_limit=a0_deg_per_h:0.01", "", ""));
  const json& la0 = loose["coefficients"]["a0_deg_per_h"]["aging"];
  EXPECT_EQ(la0["slope_exceeds"], false);
  EXPECT_EQ(la0["limits"]["slope_per_30d"], 0.01);
  EXPECT_EQ(la0["limits"]["slope_source"], "query");
  EXPECT_EQ(loose["coefficients"]["b0_deg_per_h"]["aging"]["limits"]["jump_source"], "profile");
  ASSERT_EQ(loose["alarms"].size(), 1u);
  EXPECT_EQ(loose["alarms"][0]["kind"], "jump");
  // A stricter one raises it on the gyro under the profile's limit.
  const json strict =
      Body(Call("GET", "/api/v1/gyros/ESG-OK/history?slope_limit=a0_deg_per_h:0.00001", "", ""));
  EXPECT_EQ(strict["coefficients"]["a0_deg_per_h"]["aging"]["slope_exceeds"], true);
  ASSERT_EQ(strict["alarms"].size(), 1u);
  EXPECT_EQ(strict["alarms"][0]["limit_source"], "query");
}

// A profile's unknown aging key is refused with the valid ones, and a run
// cannot carry aging limits of its own (they are the model's).
TEST_F(GyroHistoryTest, UnknownAgingKeysAreRefused) {
  Response bad =
      Call("PUT", "/api/v1/profiles/ESG", R"({"limits": {"aging": {"a0_deg": {"max_jump": 1}}}})");
  ASSERT_EQ(bad.status, 400) << bad.body;
  EXPECT_EQ(Body(bad)["error"]["code"], "invalid_argument");
  EXPECT_NE(Body(bad)["error"]["message"].get<std::string>().find("valid: a0_deg_per_h, a1_per_h"),
            std::string::npos);
  bad = Call("PUT", "/api/v1/profiles/ESG",
             R"({"limits": {"aging": {"a0_deg_per_h": {"slope": 1}}}})");
  ASSERT_EQ(bad.status, 400);
  EXPECT_NE(
      Body(bad)["error"]["message"].get<std::string>().find("valid: max_slope_per_30d, max_jump"),
      std::string::npos);
  Response run =
      Call("POST", "/api/v1/runs", R"({"gyro": "ESG-R", "table": "T1", "limits": {"aging": {}}})");
  ASSERT_EQ(run.status, 400) << run.body;
  EXPECT_NE(Body(run)["error"]["message"].get<std::string>().find("acceptance profile"),
            std::string::npos);
}

}  // namespace
}  // namespace servodrift::server
