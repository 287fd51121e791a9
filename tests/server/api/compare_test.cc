// GET /api/v1/compare (server/api/compare.cc): runs and gyros side by side.
// Stored fit fixtures with known coefficients and SEs, so the deltas, their
// combined SE and z are closed forms (core/METHOD.md §11); samples at known
// times, so the hours-since-start axes are exact.
#include "api/compare.h"

#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "support/api_fixture.h"

namespace servodrift::server {
namespace {

using nlohmann::json;
using test_support::ApiFixture;

constexpr double kTol = 1e-12;
constexpr double kDay = 86400.0;
constexpr double kZ975 = 1.959963984540054;
constexpr double kT0 = 1.77e9;      // the first run's first sample
constexpr double kStepS = 60.0;     // sample spacing of the fixtures
constexpr int kSamples = 3 * 1440;  // three days at one sample a minute

// The drift coefficients of one fixture: values and SEs in the fit JSON's
// order a0, a1, a2, b0, b1, b2.
struct Drift {
  double v[6];
  double se[6];
};

// A stored fit's JSON: drift with SEs, ωd, paper-form residuals and the
// exact prediction's (which the verdict judged when `exact`), an Allan curve.
json FitJson(const Drift& d, double omega, double omega_se, double std_x, double std_y, bool exact,
             const std::string& verdict = "pass") {
  const char* keys[6] = {"a0_deg_per_h", "a1_per_h", "a2_per_h",
                         "b0_deg_per_h", "b1_per_h", "b2_per_h"};
  json drift = json::object();
  for (int i = 0; i < 6; ++i) {
    drift[keys[i]] = d.v[i];
    drift[std::string(keys[i]) + "_se"] = d.se[i];
  }
  const auto stats = [](double s) {
    return json{
        {"std_arcsec", s}, {"std_ci_low_arcsec", s - 0.392}, {"std_ci_high_arcsec", s + 0.392}};
  };
  // The paper-form residuals differ from the exact ones by 1″, so the test
  // sees which the comparison takes.
  json j = {
      {"drift", drift},
      {"model", {{"omega_d_rad_s", omega}, {"omega_d_rad_s_se", omega_se}}},
      {"residuals", {{"inner", stats(std_x + 1)}, {"outer", stats(std_y + 1)}}},
      {"exact", {{"residuals", {{"inner", stats(std_x)}, {"outer", stats(std_y)}}}}},
      {"verdict", {{"result", verdict}, {"residuals_from", exact ? "exact" : "model"}}},
      {"allan",
       {{"inner",
         {{"confidence", 0.95},
          {"points",
           {{{"tau_s", 60.0}, {"adev_deg_per_h", 0.01}, {"ci_low", 0.008}, {"ci_high", 0.012}},
            {{"tau_s", 120.0},
             {"adev_deg_per_h", 0.007},
             {"ci_low", 0.005},
             {"ci_high", 0.009}}}}}},
        {"outer", nullptr}}}};
  if (!exact) j["residuals"] = {{"inner", stats(std_x)}, {"outer", stats(std_y)}};
  return j;
}

// Day-3 residuals (hours 48–72 of a run starting at t0) as stored with a fit.
json SeriesJson(double t0, int n) {
  json t = json::array(), a = json::array(), b = json::array();
  for (int i = 0; i < n; ++i) {
    t.push_back(t0 + 2 * kDay + i * (kDay / n));
    a.push_back(std::sin(i * 0.1));
    b.push_back(std::cos(i * 0.1));
  }
  return {{"residual_series", {{"t", t}, {"inner_arcsec", a}, {"outer_arcsec", b}}}};
}

class CompareTest : public ApiFixture {
 protected:
  void SetUp() override {
    ApiFixture::SetUp();
    writer_->WithStore([](Store& s) { ASSERT_TRUE(s.CreateTable("T1", 40.0).ok()); });
  }

  // A run of `serial` with three days of samples from t0 (none when
  // t0 is 0); finished unless `active`.
  std::int64_t MakeRun(const std::string& serial, double t0, bool active = false) {
    std::int64_t id = 0;
    writer_->WithStore([&](Store& s) {
      RunSpec spec;
      spec.gyro_serial = serial;
      spec.gyro_model = "ESG";
      spec.table_name = "T1";
      auto run = s.CreateRun(spec);
      ASSERT_TRUE(run.ok()) << run.error().message;
      id = run->id;
      if (t0 > 0) {
        std::vector<Sample> batch;
        for (int i = 0; i < kSamples; ++i) {
          batch.push_back({t0 + i * kStepS, 0.5 + 1e-4 * i, 2.0 - 1e-4 * i});
        }
        auto in = s.InsertSamples(id, batch);
        ASSERT_TRUE(in.ok()) << in.error().message;
      }
      if (!active) {
        ASSERT_TRUE(s.FinishRun(id).ok());
      }
    });
    return id;
  }

  // A scheduled "campaign" result (status `status`) or, with `manual`, a
  // manual fit; windows days 2 and 3 of a run starting at t0. The fit id.
  std::int64_t SaveFit(std::int64_t run, double t0, const json& result, bool manual = false,
                       const std::string& status = "ok") {
    std::int64_t fid = 0;
    writer_->WithStore([&](Store& s) {
      FitSpec f;
      f.run_id = run;
      f.method = "refined";
      f.fit_from = t0 + kDay;
      f.fit_to = t0 + 2 * kDay;
      f.eval_from = f.fit_to;
      f.eval_to = t0 + 3 * kDay;
      f.result_json = result.dump();
      f.series_json = SeriesJson(t0, 3000).dump();
      if (manual) {
        auto id = s.SaveFit(f);
        ASSERT_TRUE(id.ok()) << id.error().message;
        fid = *id;
        return;
      }
      f.trigger = "schedule";
      WindowResultSpec w;
      w.fit = f;
      w.window_key = "campaign";
      w.status = status;
      auto saved = s.SaveWindowResult(w);
      ASSERT_TRUE(saved.ok()) << saved.error().message;
      fid = saved->fit_id;
    });
    return fid;
  }

  Response Get(const std::string& query) { return Call("GET", "/api/v1/compare?" + query, "", ""); }

  // The table row of `key`.
  static const json& Row(const json& c, const std::string& key) {
    for (const json& r : c["table"]) {
      if (r["key"] == key) return r;
    }
    static const json kNone;
    ADD_FAILURE() << "no row " << key;
    return kNone;
  }
};

const Drift kDriftA = {{0.05, 0.010, 0.020, -0.10, 0.030, 0.040},
                       {0.03, 0.001, 0.002, 0.030, 0.003, 0.004}};
const Drift kDriftB = {{0.09, 0.013, 0.016, -0.05, 0.030, 0.041},
                       {0.04, 0.004, 0.0015, 0.040, 0.004, 0.003}};

TEST_F(CompareTest, DeltasAreTheDifferencesOfTheStoredCoefficients) {
  const double t1 = kT0 + 10 * kDay;  // the second run starts ten days later
  const std::int64_t a = MakeRun("ESG-A", kT0);
  const std::int64_t b = MakeRun("ESG-B", t1);
  const std::int64_t fa = SaveFit(a, kT0, FitJson(kDriftA, 7.29e-5, 3e-9, 2.0, 7.5, true));
  SaveFit(b, t1, FitJson(kDriftB, 7.31e-5, 4e-9, 2.5, 9.0, false, "fail"));

  Response res =
      Get(std::string("runs=") + std::to_string(a) + std::string(",") + std::to_string(b));
  ASSERT_EQ(res.status, 200) << res.body;
  const json c = Body(res);
  EXPECT_EQ(c["reference_run_id"], a);
  ASSERT_EQ(c["members"].size(), 2u);
  const json& ma = c["members"][0];
  const json& mb = c["members"][1];
  EXPECT_EQ(ma["run_id"], a);
  EXPECT_EQ(mb["run_id"], b);
  EXPECT_EQ(ma["selected_by"], "run");
  EXPECT_EQ(ma["gyro"]["serial"], "ESG-A");
  EXPECT_EQ(ma["table"], "T1");
  EXPECT_EQ(ma["status"], "finished");
  EXPECT_EQ(ma["verdict"], "pass");
  EXPECT_EQ(mb["verdict"], "fail");
  EXPECT_EQ(ma["fit"]["id"], fa);
  EXPECT_EQ(ma["fit"]["source"], "campaign");
  EXPECT_EQ(ma["fit"]["residuals_from"], "exact");
  EXPECT_TRUE(ma["fit_reason"].is_null());

  // Every drift coefficient: delta = b − a, SE = √(se_a² + se_b²), z = delta / SE.
  const char* keys[6] = {"a0_deg_per_h", "a1_per_h", "a2_per_h",
                         "b0_deg_per_h", "b1_per_h", "b2_per_h"};
  ASSERT_EQ(c["table"].size(), CompareCoefficientKeys().size());
  for (int i = 0; i < 6; ++i) {
    SCOPED_TRACE(keys[i]);
    const json& row = Row(c, keys[i]);
    const json& ref = row["members"][0];
    const json& cell = row["members"][1];
    EXPECT_DOUBLE_EQ(ref["value"].get<double>(), kDriftA.v[i]);
    EXPECT_DOUBLE_EQ(ref["se"].get<double>(), kDriftA.se[i]);
    EXPECT_TRUE(ref["delta"].is_null());  // the reference has none
    EXPECT_TRUE(ref["z"].is_null());
    EXPECT_DOUBLE_EQ(cell["value"].get<double>(), kDriftB.v[i]);
    const double delta = kDriftB.v[i] - kDriftA.v[i];
    const double se = std::sqrt(kDriftA.se[i] * kDriftA.se[i] + kDriftB.se[i] * kDriftB.se[i]);
    EXPECT_NEAR(cell["delta"].get<double>(), delta, kTol);
    EXPECT_NEAR(cell["delta_se"].get<double>(), se, kTol);
    EXPECT_NEAR(cell["z"].get<double>(), delta / se, 1e-9);
    EXPECT_NEAR(cell["p"].get<double>(), std::erfc(std::abs(delta / se) / std::sqrt(2.0)), 1e-9);
    // The member's own coefficients are the same numbers.
    EXPECT_DOUBLE_EQ(mb["coefficients"][keys[i]]["value"].get<double>(), kDriftB.v[i]);
    EXPECT_DOUBLE_EQ(mb["coefficients"][keys[i]]["se"].get<double>(), kDriftB.se[i]);
  }
  // a0: 0.09 − 0.05 = 0.04, SE √(0.03² + 0.04²) = 0.05, z = 0.8.
  EXPECT_NEAR(Row(c, "a0_deg_per_h")["members"][1]["z"].get<double>(), 0.8, 1e-9);
  const json& omega = Row(c, "omega_d_rad_s")["members"][1];
  EXPECT_NEAR(omega["delta"].get<double>(), 2e-7, 1e-18);
  EXPECT_NEAR(omega["delta_se"].get<double>(), 5e-9, 1e-20);
  EXPECT_NEAR(omega["z"].get<double>(), 40.0, 1e-6);
  // Residual stds: those the verdict judged (run a: the exact prediction's
  // 2.0″, not the paper-form 3.0″; run b: the paper-form 9.0″), SE from the
  // 95 % interval's half-width 0.392″.
  const json& sx = Row(c, "residual_std_inner_arcsec")["members"];
  EXPECT_DOUBLE_EQ(sx[0]["value"].get<double>(), 2.0);
  EXPECT_NEAR(sx[0]["se"].get<double>(), 0.392 / kZ975, kTol);
  EXPECT_NEAR(sx[1]["delta"].get<double>(), 0.5, kTol);
  EXPECT_NEAR(sx[1]["delta_se"].get<double>(), std::sqrt(2.0) * 0.392 / kZ975, kTol);
  EXPECT_NEAR(Row(c, "residual_std_outer_arcsec")["members"][1]["delta"].get<double>(), 1.5, kTol);

  // Allan curves pass through, with their interval; an axis without one is null.
  const json& allan = ma["allan"]["inner"];
  EXPECT_EQ(allan["confidence"], 0.95);
  ASSERT_EQ(allan["points"].size(), 2u);
  EXPECT_EQ(
      allan["points"][1],
      json({{"tau_s", 120.0}, {"adev_deg_per_h", 0.007}, {"ci_low", 0.005}, {"ci_high", 0.009}}));
  EXPECT_TRUE(ma["allan"]["outer"].is_null());
}

TEST_F(CompareTest, TimesAreHoursSinceEachRunsStartAndSeriesAreBounded) {
  const double t1 = kT0 + 40 * kDay;
  const std::int64_t a = MakeRun("ESG-A", kT0);
  const std::int64_t b = MakeRun("ESG-B", t1);
  SaveFit(a, kT0, FitJson(kDriftA, 7.29e-5, 3e-9, 2.0, 7.5, true));
  SaveFit(b, t1, FitJson(kDriftB, 7.31e-5, 4e-9, 2.5, 9.0, true));
  Response res = Get(std::string("runs=") + std::to_string(b) + std::string(",") +
                     std::to_string(a) + "&max_points=500");
  ASSERT_EQ(res.status, 200) << res.body;
  const json c = Body(res);
  EXPECT_EQ(c["reference_run_id"], b);  // the order asked for
  EXPECT_EQ(c["max_points"], 500);
  const double span_h = (kSamples - 1) * kStepS / 3600.0;
  for (const json& m : c["members"]) {
    SCOPED_TRACE(m["run_id"].dump());
    const double t0 = m["run_id"] == a ? kT0 : t1;
    EXPECT_DOUBLE_EQ(m["t0"].get<double>(), t0);
    const json& ang = m["angles"];
    EXPECT_EQ(ang["source_count"], kSamples);
    EXPECT_TRUE(ang["decimated"].get<bool>());
    ASSERT_GE(ang["t_h"].size(), 2u);
    EXPECT_LE(ang["t_h"].size(), 500u);
    EXPECT_EQ(ang["theta_x"].size(), ang["t_h"].size());
    // Both runs start at t_h = 0 and span 72 h less one step, whatever their dates.
    EXPECT_NEAR(ang["t_h"].front().get<double>(), 0.0, 1e-9);
    EXPECT_NEAR(ang["t_h"].back().get<double>(), span_h, 1e-9);
    EXPECT_NEAR(ang["theta_x"].front().get<double>(), 0.5, 1e-9);
    // Day-3 residuals: hours 48 to 72 of the run, decimated from 3000 stored points.
    const json& r = m["residuals"];
    EXPECT_EQ(r["source_count"], 3000);
    EXPECT_TRUE(r["decimated"].get<bool>());
    EXPECT_LE(r["t_h"].size(), 500u);
    EXPECT_EQ(r["inner_arcsec"].size(), r["t_h"].size());
    EXPECT_NEAR(r["t_h"].front().get<double>(), 48.0, 1e-9);
    EXPECT_GT(r["t_h"].back().get<double>(), 71.9);
    EXPECT_LT(r["t_h"].back().get<double>(), 72.0);
  }
  // max_points beyond the bound is capped, not refused.
  Response big = Get(std::string("runs=") + std::to_string(a) + std::string(",") +
                     std::to_string(b) + "&max_points=900000");
  ASSERT_EQ(big.status, 200) << big.body;
  EXPECT_EQ(Body(big)["max_points"], kCompareMaxPoints);
  EXPECT_EQ(Body(big)["members"][0]["angles"]["t_h"].size(), static_cast<std::size_t>(kSamples));
}

TEST_F(CompareTest, AGyroIsItsNewestRunWithADecisiveFit) {
  const std::int64_t old_run = MakeRun("ESG-G", kT0);
  SaveFit(old_run, kT0, FitJson(kDriftA, 7.29e-5, 3e-9, 2.0, 7.5, true));
  // Newer: only a manual fit (its campaign result is insufficient_data).
  const double t1 = kT0 + 5 * kDay;
  const std::int64_t manual_run = MakeRun("ESG-G", t1);
  SaveFit(manual_run, t1, json::object(), false, "insufficient_data");
  const std::int64_t manual_fit =
      SaveFit(manual_run, t1, FitJson(kDriftB, 7.31e-5, 4e-9, 2.5, 9.0, true), true);
  // Newer still: no fit at all; and a deleted run with a fit.
  MakeRun("ESG-G", kT0 + 10 * kDay);
  const std::int64_t deleted = MakeRun("ESG-G", kT0 + 15 * kDay);
  SaveFit(deleted, kT0 + 15 * kDay, FitJson(kDriftA, 7.29e-5, 3e-9, 2.0, 7.5, true));
  writer_->WithStore([&](Store& s) {
    ASSERT_TRUE(s.DeleteRun(deleted, RunChange{"admin", "", std::nullopt}).ok());
  });
  // A serial differing only in case is another gyro.
  const std::int64_t other = MakeRun("esg-g", kT0 + 20 * kDay);
  SaveFit(other, kT0 + 20 * kDay, FitJson(kDriftA, 7.29e-5, 3e-9, 2.0, 7.5, true));

  Response res = Get(std::string("runs=") + std::to_string(old_run) + "&gyros=ESG-G");
  ASSERT_EQ(res.status, 200) << res.body;
  const json c = Body(res);
  ASSERT_EQ(c["members"].size(), 2u);
  const json& g = c["members"][1];
  EXPECT_EQ(g["selected_by"], "gyro");
  EXPECT_EQ(g["run_id"], manual_run);
  EXPECT_EQ(g["gyro"]["serial"], "ESG-G");
  EXPECT_EQ(g["fit"]["id"], manual_fit);
  EXPECT_EQ(g["fit"]["source"], "manual");
  EXPECT_NEAR(Row(c, "a0_deg_per_h")["members"][1]["delta"].get<double>(), 0.04, kTol);
  // The gyro's run named again by id: refused, naming both.
  Response twice = Get(std::string("runs=") + std::to_string(manual_run) + "&gyros=ESG-G");
  ASSERT_EQ(twice.status, 400) << twice.body;
  const std::string msg = Body(twice)["error"]["message"];
  EXPECT_NE(msg.find(std::string("run ") + std::to_string(manual_run) + " is named twice"),
            std::string::npos)
      << msg;
  EXPECT_NE(msg.find("gyro ESG-G"), std::string::npos) << msg;
  // Two gyros: the case-twin is its own gyro with its own run.
  Response both = Get("gyros=ESG-G,esg-g");
  ASSERT_EQ(both.status, 200) << both.body;
  EXPECT_EQ(Body(both)["members"][1]["run_id"], other);
}

TEST_F(CompareTest, ARunWithoutAFitIsShownWithoutCoefficients) {
  const std::int64_t a = MakeRun("ESG-A", kT0);
  SaveFit(a, kT0, FitJson(kDriftA, 7.29e-5, 3e-9, 2.0, 7.5, true));
  const std::int64_t b = MakeRun("ESG-B", kT0 + kDay, true);  // active, no fit yet
  const std::int64_t c = MakeRun("ESG-C", kT0 + 2 * kDay);
  SaveFit(c, kT0 + 2 * kDay, json::object(), false, "insufficient_data");
  Response res = Get(std::string("runs=") + std::to_string(b) + std::string(",") +
                     std::to_string(a) + "," + std::to_string(c));
  ASSERT_EQ(res.status, 200) << res.body;
  const json j = Body(res);
  const json& mb = j["members"][0];
  EXPECT_EQ(mb["status"], "active");
  EXPECT_TRUE(mb["fit"].is_null());
  EXPECT_TRUE(mb["verdict"].is_null());
  EXPECT_EQ(mb["fit_reason"], "no fit yet");
  EXPECT_TRUE(mb["residuals"].is_null());
  EXPECT_TRUE(mb["allan"].is_null());
  EXPECT_TRUE(mb["coefficients"]["a0_deg_per_h"]["value"].is_null());
  EXPECT_EQ(mb["angles"]["source_count"], kSamples);  // its angles are still there
  EXPECT_NE(j["members"][2]["fit_reason"].get<std::string>().find("insufficient_data"),
            std::string::npos);
  // The reference has no value: no member has a delta; the others keep theirs.
  const json& row = Row(j, "a0_deg_per_h")["members"];
  EXPECT_DOUBLE_EQ(row[1]["value"].get<double>(), kDriftA.v[0]);
  for (const json& cell : row) EXPECT_TRUE(cell["delta"].is_null());
}

TEST_F(CompareTest, LimitsAndErrorsAreNamed) {
  std::vector<std::int64_t> ids;
  for (int i = 0; i < 9; ++i) ids.push_back(MakeRun("ESG-L", 0));
  const auto list = [&](std::size_t n) {
    std::string s;
    for (std::size_t i = 0; i < n; ++i) s += std::string(i ? "," : "") + std::to_string(ids[i]);
    return s;
  };
  EXPECT_EQ(Get(std::string("runs=") + list(8)).status, 200);
  struct Case {
    std::string query;
    int status;
    std::string says;
  };
  const std::string id0 = std::to_string(ids[0]);
  const std::vector<Case> cases = {
      {"", 400, "runs or gyros"},
      {"runs=" + id0, 400, "2 to 8 members in all, got 1"},
      {std::string("runs=") + list(9), 400, "got more than 8"},
      {std::string("runs=") + list(5) + "&gyros=A,B,C,D", 400, "got more than 8"},
      {"runs=" + id0 + "," + id0, 400, "given twice"},
      {"runs=" + id0 + ",x7", 400, "\"x7\""},
      {"runs=" + id0 + ",,2", 400, "got \"\""},
      {"runs=" + id0 + ",-3", 400, "positive integers"},
      {"runs=" + id0 + "&max_points=1", 400, "max_points"},
      {"gyros=ESG-L,", 400, "empty serial"},
      {"gyros=ESG-L,ESG-L", 400, "given twice"},
      {"runs=" + id0 + ",999999", 404, "no run 999999"},
      {"runs=" + id0 + "&gyros=NOPE", 404, "unknown gyro serial \"NOPE\""},
      {"runs=" + id0 + "&gyros=ESG-L", 404, "has no run with a fit (9 runs looked at)"},
  };
  for (const Case& k : cases) {
    SCOPED_TRACE(k.query);
    Response r = Get(k.query);
    ASSERT_EQ(r.status, k.status) << r.body;
    const json e = Body(r)["error"];
    EXPECT_EQ(e["code"], k.status == 404 ? "not_found" : "bad_param");
    EXPECT_NE(e["message"].get<std::string>().find(k.says), std::string::npos) << e["message"];
  }
  // A deleted run is not found.
  writer_->WithStore([&](Store& s) {
    ASSERT_TRUE(s.DeleteRun(ids[1], RunChange{"admin", "", std::nullopt}).ok());
  });
  Response del = Get(std::string("runs=") + list(2));
  ASSERT_EQ(del.status, 404) << del.body;
  EXPECT_NE(Body(del)["error"]["message"].get<std::string>().find("is deleted"), std::string::npos);
}

}  // namespace
}  // namespace servodrift::server
