// GET /api/v1/models and /api/v1/models/{model}/spc (reports/model_spc.cc,
// the statistics core/spc.h) on constructed fleets: a planted out-of-control
// campaign is named by rule, serial and run; capability follows the model's
// profile; and the gyro history carries warmup_h where the plan detected
// settling (api/gyro_history.h).
#include "reports/model_spc.h"

#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <numeric>
#include <string>
#include <vector>

#include "core/spc.h"
#include "support/api_fixture.h"

namespace servodrift::server {
namespace {

using nlohmann::json;
using test_support::ApiFixture;

constexpr double kTol = 1e-12;
constexpr double kDay = 86400.0;
constexpr double kT0 = 1.75e9;

json FitJson(double a0, double b0, double std_inner) {
  return {{"drift",
           {{"a0_deg_per_h", a0},
            {"a0_deg_per_h_se", 0.001},
            {"b0_deg_per_h", b0},
            {"b0_deg_per_h_se", 0.001}}},
          {"residuals",
           {{"inner",
             {{"std_arcsec", std_inner},
              {"std_ci_low_arcsec", std_inner - 0.196},
              {"std_ci_high_arcsec", std_inner + 0.196}}},
            {"outer",
             {{"std_arcsec", 7.45}, {"std_ci_low_arcsec", 7.0}, {"std_ci_high_arcsec", 7.9}}}}},
          {"verdict", {{"result", "pass"}}}};
}

class ModelSpcTest : public ApiFixture {
 protected:
  void SetUp() override {
    ApiFixture::SetUp();
    writer_->WithStore([](Store& s) { ASSERT_TRUE(s.CreateTable("T1", 40.0).ok()); });
  }

  std::int64_t MakeRun(const std::string& serial, const std::string& model, bool active = false) {
    std::int64_t id = 0;
    writer_->WithStore([&](Store& s) {
      RunSpec spec;
      spec.gyro_serial = serial;
      spec.gyro_model = model;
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

  void SaveCampaign(std::int64_t run, double t, const json& result) {
    writer_->WithStore([&](Store& s) {
      WindowResultSpec w;
      w.fit.run_id = run;
      w.fit.method = "refined";
      w.fit.trigger = "schedule";
      w.fit.fit_from = t;
      w.fit.fit_to = t + kDay;
      w.fit.eval_from = t + kDay;
      w.fit.eval_to = t + 2 * kDay;
      w.fit.result_json = result.dump();
      w.window_key = "campaign";
      w.status = "ok";
      auto saved = s.SaveWindowResult(w);
      ASSERT_TRUE(saved.ok()) << saved.error().message;
    });
  }
};

// The in-control pattern of tests/core/spc_test.cc, scaled.
double Pattern(int i) {
  static constexpr double kPeriod[] = {0.3, -0.4, -0.2, 0.6, -1.2, 0.1};
  return kPeriod[i % 6];
}

TEST_F(ModelSpcTest, PlantedOutlierIsNamedWithRuleSerialAndRun) {
  // 30 campaigns of two gyros of model M1, alternating, a day apart; a0 of
  // campaign 20 (gyro A) is 5 pattern units off.
  constexpr int kN = 30;
  std::vector<double> a0(kN);
  std::vector<std::int64_t> runs;
  for (int i = 0; i < kN; ++i) {
    a0[static_cast<std::size_t>(i)] = 0.05 + 0.01 * (Pattern(i) + (i == 20 ? 5.0 : 0.0));
    const std::string serial = i % 2 == 0 ? "M1-A" : "M1-B";
    runs.push_back(MakeRun(serial, "M1"));
    SaveCampaign(runs.back(), kT0 + kDay * i,
                 FitJson(a0[static_cast<std::size_t>(i)], 0.1 + 0.001 * Pattern(i + 2), 2.0));
  }
  // Not campaigns: an active run, another model's run.
  SaveCampaign(MakeRun("M1-A", "M1", true), kT0 + 99 * kDay, FitJson(9, 9, 9));
  SaveCampaign(MakeRun("M2-A", "M2"), kT0, FitJson(9, 9, 9));
  writer_->WithStore(
      [](Store& s) { ASSERT_TRUE(s.SetProfile("M1", R"({"a0_abs_deg_per_h": 0.2})").ok()); });

  Response res = Call("GET", "/api/v1/models/M1/spc", "", "");
  ASSERT_EQ(res.status, 200) << res.body;
  const json j = Body(res);
  EXPECT_EQ(j["campaigns"], kN);
  EXPECT_EQ(j["gyros"], 2);
  EXPECT_TRUE(j["out_of_control"].get<bool>());
  EXPECT_EQ(j["analysis"]["inputs_sha256"].get<std::string>().size(), 64u);

  const json& ma = j["metrics"]["a0"];
  ASSERT_EQ(ma["points"].size(), static_cast<std::size_t>(kN));
  EXPECT_EQ(ma["points"][20]["serial"], "M1-A");  // campaign 20: even, gyro A
  EXPECT_EQ(ma["points"][20]["run"], runs[20]);
  const double mean = std::accumulate(a0.begin(), a0.end(), 0.0) / kN;
  EXPECT_NEAR(ma["chart"]["centre"].get<double>(), mean, kTol);
  auto chart = core::ComputeImrChart(a0);
  ASSERT_TRUE(chart.ok());
  EXPECT_NEAR(ma["chart"]["ucl"].get<double>(), chart->ucl, kTol);
  ASSERT_EQ(ma["violations"].size(), 1u) << ma["violations"].dump();
  const json& v = ma["violations"][0];
  EXPECT_EQ(v["rule"], 1);
  EXPECT_EQ(v["indices"], json::array({20}));
  EXPECT_EQ(v["serials"], json::array({"M1-A"}));
  EXPECT_EQ(v["runs"], json::array({runs[20]}));
  EXPECT_EQ(ma["mr"]["values"].size(), static_cast<std::size_t>(kN));
  EXPECT_TRUE(ma["mr"]["values"][0].is_null());
  // The profile's |a0| ≤ 0.2: two-sided capability.
  ASSERT_TRUE(ma["capability"].is_object()) << ma["capability_reason"];
  EXPECT_NEAR(ma["capability"]["cpk"].get<double>(),
              std::min(0.2 - mean, mean + 0.2) / (3 * chart->sigma_within), 1e-9);
  EXPECT_EQ(ma["limit"]["source"], "profile");
  // b0: the profile sets no limit, so no capability, with the reason.
  const json& mb = j["metrics"]["b0"];
  EXPECT_TRUE(mb["capability"].is_null());
  EXPECT_EQ(mb["capability_reason"], "the profile sets no b0_abs_deg_per_h");
  EXPECT_TRUE(mb["violations"].empty()) << mb["violations"].dump();
  // std_x: the default limit 8.64″, one-sided.
  EXPECT_EQ(j["metrics"]["std_x"]["limit"]["source"], "default");
  EXPECT_TRUE(j["metrics"]["std_x"]["capability"].is_null());  // constant: no σ̂

  // Only the rules asked; only the metrics asked; a range of campaigns.
  const json we = Body(Call("GET", "/api/v1/models/M1/spc?metrics=a0&rules=2,3", "", ""));
  EXPECT_EQ(we["metrics"].size(), 1u);
  EXPECT_TRUE(we["metrics"]["a0"]["violations"].empty());
  const json part = Body(Call("GET",
                              "/api/v1/models/M1/spc?since=" + std::to_string(kT0 + 10 * kDay) +
                                  "&until=" + std::to_string(kT0 + 20 * kDay),
                              "", ""));
  EXPECT_EQ(part["campaigns"], 10);

  const json models = Body(Call("GET", "/api/v1/models", "", ""));
  ASSERT_EQ(models["models"].size(), 2u);
  EXPECT_EQ(models["models"][0]["model"], "M1");
  EXPECT_EQ(models["models"][0]["campaigns"], kN);
  EXPECT_EQ(models["models"][0]["gyros"], 2);
  EXPECT_TRUE(models["models"][0]["has_profile"].get<bool>());
  EXPECT_EQ(models["models"][1]["campaigns"], 1);

  // The SVG of the chart: two panels, the fired point in red.
  const std::string svg = ModelSpcSvg(ma, "M1 a0");
  EXPECT_NE(svg.find("<svg"), std::string::npos);
  EXPECT_NE(svg.find("#c0262d"), std::string::npos);
}

TEST_F(ModelSpcTest, BadRequestsAndOpenApi) {
  SaveCampaign(MakeRun("M3-A", "M3"), kT0, FitJson(0.1, 0.1, 2));
  EXPECT_EQ(Call("GET", "/api/v1/models/NOPE/spc", "", "").status, 404);
  EXPECT_EQ(Call("GET", "/api/v1/models/M3/spc?metrics=zz", "", "").status, 400);
  EXPECT_EQ(Call("GET", "/api/v1/models/M3/spc?rules=9", "", "").status, 400);
  EXPECT_EQ(Call("GET", "/api/v1/models/M3/spc?since=x", "", "").status, 400);
  EXPECT_EQ(Call("GET", "/api/v1/models/M3/spc?since=5&until=1", "", "").status, 400);
  EXPECT_EQ(Call("GET", "/api/v1/models/M3/spc?alpha=1", "", "").status, 400);
  // One campaign: no chart, said why.
  const json one = Body(Call("GET", "/api/v1/models/M3/spc", "", ""));
  EXPECT_TRUE(one["metrics"]["a0"]["chart"].is_null());
  EXPECT_EQ(one["metrics"]["a0"]["error"]["code"], "too_few_campaigns");
  const json doc = Body(Call("GET", "/api/v1/openapi.json", "", ""));
  EXPECT_TRUE(doc["paths"].contains("/api/v1/models"));
  EXPECT_TRUE(doc["paths"].contains("/api/v1/models/{model}/spc"));
}

TEST_F(ModelSpcTest, WarmupSettlingTimeInTheHistory) {
  // Three warmup_h "auto" campaigns that settled, one that did not (start at
  // the maximum: censored) and one with a fixed warm-up: warmup_h has the
  // three settled values with SE 0.6 h.
  const double used[] = {3.5, 4.0, 5.5, 36.0};
  for (int i = 0; i < 4; ++i) {
    json f = FitJson(0.1, 0.1, 2);
    f["options"] = {{"warmup_h", "auto"}, {"warmup_max_h", 36.0}};
    f["robustness"] = {{"warmup_used_h", used[i]}};
    SaveCampaign(MakeRun("W-1", "W"), kT0 + 30 * kDay * i, f);
  }
  json fixed = FitJson(0.1, 0.1, 2);
  fixed["options"] = {{"warmup_h", 24.0}};
  fixed["robustness"] = {{"warmup_used_h", 24.0}};
  SaveCampaign(MakeRun("W-1", "W"), kT0 + 200 * kDay, fixed);
  const json h = Body(Call("GET", "/api/v1/gyros/W-1/history", "", ""));
  const json& w = h["coefficients"]["warmup_h"];
  EXPECT_EQ(w["unit"], "h");
  ASSERT_EQ(w["points"].size(), 3u) << w.dump();
  EXPECT_DOUBLE_EQ(w["points"][2]["value"].get<double>(), 5.5);
  EXPECT_DOUBLE_EQ(w["points"][0]["se"].get<double>(), 0.6);
  EXPECT_EQ(w["repeatability"]["campaigns"], 3);
  // And as a fleet metric.
  const json spc = Body(Call("GET", "/api/v1/models/W/spc?metrics=warmup_h", "", ""));
  EXPECT_EQ(spc["metrics"]["warmup_h"]["points"].size(), 3u);
}

}  // namespace
}  // namespace servodrift::server
