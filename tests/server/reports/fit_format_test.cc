// The fit JSON contract and the Table-1 report, on a real
// campaign: the paper-like model-form record through core::RunCampaign.
#include "reports/fit_format.h"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <limits>
#include <string>
#include <vector>

#include "core/simulator.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

// Tolerances of the paper record's fit (simulated with the paper's values),
// named for what they bound.
constexpr double kCoverageTol = 1e-3;      // a complete window's coverage
constexpr double kOmegaRatioTol = 3e-5;    // identified ωd / sidereal rate − 1
constexpr double kAmplitudeTolDeg = 1e-3;  // α2, β2 against the paper's values, °
constexpr double kNoiseStdRelTol = 0.03;   // residual std / simulated encoder noise − 1

// One simulated 3-day campaign shared by the tests (it takes ~0.1 s).
class FitReportTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    core::SamplingOptions sampling;
    sampling.days = 3;
    sampling.rate_hz = 1;
    sampling.noise_x_arcsec = 2.01;
    sampling.noise_y_arcsec = 7.45;
    sampling.seed = 42;
    core::ModelFormOptions model;  // the paper's α, β; ωd = ωe
    model.t0_unix_s = sampling.start_unix_s + 86400.0;
    auto record = core::SimulateModelForm(sampling, model);
    ASSERT_TRUE(record.ok()) << record.error().message;
    options_ = new core::CampaignOptions();
    auto result = core::RunCampaign(*record, *options_);
    ASSERT_TRUE(result.ok()) << result.error().name() << ": " << result.error().message;
    result_ = new core::CampaignResult(std::move(result).value());
  }
  static void TearDownTestSuite() {
    delete result_;
    delete options_;
    result_ = nullptr;
    options_ = nullptr;
  }
  void SetUp() override { ASSERT_NE(result_, nullptr) << "campaign failed in SetUpTestSuite"; }

  static core::CampaignResult* result_;
  static core::CampaignOptions* options_;
};
core::CampaignResult* FitReportTest::result_ = nullptr;
core::CampaignOptions* FitReportTest::options_ = nullptr;

// Every number anywhere in j is finite, and no value is null; `path` names
// the offender.
void ExpectAllFiniteAndNonNull(const json& j, const std::string& path = "$") {
  if (j.is_object()) {
    for (auto it = j.begin(); it != j.end(); ++it)
      ExpectAllFiniteAndNonNull(*it, path + "." + it.key());
  } else if (j.is_array()) {
    for (std::size_t i = 0; i < j.size(); ++i) {
      ExpectAllFiniteAndNonNull(j[i], path + "[" + std::to_string(i) + "]");
    }
  } else if (j.is_null()) {
    ADD_FAILURE() << path << " is null";
  } else if (j.is_number_float()) {
    EXPECT_TRUE(std::isfinite(j.get<double>())) << path;
  }
}

// j[key] and j[key + "_se"] are finite numbers, the SE non-negative.
void ExpectEstimate(const json& j, const std::string& key, const std::string& where) {
  ASSERT_TRUE(j.contains(key)) << where << "." << key << " missing";
  ASSERT_TRUE(j.contains(key + "_se")) << where << "." << key << "_se missing";
  ASSERT_TRUE(j[key].is_number()) << where << "." << key << " = " << j[key];
  ASSERT_TRUE(j[key + "_se"].is_number()) << where << "." << key << "_se = " << j[key + "_se"];
  EXPECT_TRUE(std::isfinite(j[key].get<double>()));
  EXPECT_GE(j[key + "_se"].get<double>(), 0.0) << where << "." << key << "_se";
}

void ExpectNumbers(const json& j, const std::vector<std::string>& keys, const std::string& where) {
  for (const std::string& k : keys) {
    ASSERT_TRUE(j.contains(k)) << where << "." << k << " missing";
    EXPECT_TRUE(j[k].is_number()) << where << "." << k << " = " << j[k];
  }
}

TEST_F(FitReportTest, ContractKeysPresentAndFinite) {
  const json j = CampaignToJson(*result_, *options_);
  // Only the Allan noise terms may be null (checked below).
  json rest = j;
  rest.erase("allan");
  ExpectAllFiniteAndNonNull(rest);

  EXPECT_EQ(j["method"], "refined");
  for (const char* w : {"fit", "eval"}) {
    ExpectNumbers(j["windows"][w], {"from", "to", "samples", "coverage", "longest_gap_s"},
                  std::string("windows.") + w);
    EXPECT_TRUE(j["windows"][w]["gaps"].is_array());
    EXPECT_GT(j["windows"][w]["samples"].get<double>(), 80000);
    EXPECT_NEAR(j["windows"][w]["coverage"].get<double>(), 1.0, kCoverageTol);
  }
  EXPECT_DOUBLE_EQ(j["windows"]["eval"]["from"].get<double>(),
                   j["windows"]["fit"]["to"].get<double>());

  const json& m = j["model"];
  for (const char* k :
       {"omega_d_rad_s", "zeta", "sigma_per_s", "omega_rad_s", "omega_d_over_sidereal"}) {
    ExpectEstimate(m, k, "model");
  }
  EXPECT_NEAR(m["omega_d_over_sidereal"].get<double>(), 1.0, kOmegaRatioTol);
  for (const char* k : {"alpha0_deg", "alpha1_deg_per_h", "alpha2_deg", "phi_rad"}) {
    ExpectEstimate(m["inner"], k, "model.inner");
  }
  for (const char* k : {"beta0_deg", "beta1_deg_per_h", "beta2_deg", "phi_rad"}) {
    ExpectEstimate(m["outer"], k, "model.outer");
  }
  ExpectNumbers(m["inner"], {"sigma_per_s"}, "model.inner");
  ExpectNumbers(m["outer"], {"sigma_per_s"}, "model.outer");
  // The paper's amplitudes come back (t0 = the fit-window start).
  EXPECT_NEAR(m["inner"]["alpha2_deg"].get<double>(), 1.9897, kAmplitudeTolDeg);
  EXPECT_NEAR(m["outer"]["beta2_deg"].get<double>(), 1.8576, kAmplitudeTolDeg);

  for (const char* k :
       {"a0_deg_per_h", "a1_per_h", "a2_per_h", "b0_deg_per_h", "b1_per_h", "b2_per_h"}) {
    ExpectEstimate(j["drift"], k, "drift");
  }

  for (const char* axis : {"inner", "outer"}) {
    ExpectNumbers(j["residuals"][axis],
                  {"mean_arcsec", "std_arcsec", "max_abs_arcsec", "n", "std_ci_low_arcsec",
                   "std_ci_high_arcsec"},
                  std::string("residuals.") + axis);
  }
  EXPECT_NEAR(j["residuals"]["inner"]["std_arcsec"].get<double>(), 2.01, kNoiseStdRelTol * 2.01);
  EXPECT_NEAR(j["residuals"]["outer"]["std_arcsec"].get<double>(), 7.45, kNoiseStdRelTol * 7.45);

  // The identified noise models (core/noise_model.h): of the curve fit, of
  // the drift fit's equations and of each axis's residuals. The white term
  // of the residuals is the injected encoder noise.
  const std::vector<std::string> kNoiseKeys = {"white_arcsec", "arw_arcsec_per_sqrt_h",
                                               "gm_sigma_arcsec_per_h", "gm_tau_s"};
  for (const char* axis : {"inner", "outer"}) {
    ExpectNumbers(m["noise"][axis], kNoiseKeys, std::string("model.noise.") + axis);
    ExpectNumbers(j["drift"]["noise"][axis], kNoiseKeys, std::string("drift.noise.") + axis);
    ExpectNumbers(j["residuals"][axis]["noise"], kNoiseKeys,
                  std::string("residuals.noise.") + axis);
  }
  EXPECT_NEAR(j["residuals"]["inner"]["noise"]["white_arcsec"].get<double>(), 2.01,
              kNoiseStdRelTol * 2.01);
  EXPECT_NEAR(m["noise"]["outer"]["white_arcsec"].get<double>(), 7.45, kNoiseStdRelTol * 7.45);

  for (const char* axis : {"inner", "outer"}) {
    const json& a = j["allan"][axis];
    ASSERT_TRUE(a.is_object()) << "allan." << axis << " = " << a;
    const std::string where = std::string("allan.") + axis;
    EXPECT_DOUBLE_EQ(a["confidence"].get<double>(), 0.95);
    // Each noise term: a number with its SE and a null reason, or null with
    // a reason.
    for (const char* k : {"quantisation_arcsec", "arw_deg_per_sqrt_h", "bias_instability_deg_per_h",
                          "rrw_deg_per_h_per_sqrt_h", "rate_ramp_deg_per_h2"}) {
      const std::string key = k;
      ASSERT_TRUE(a.contains(key) && a.contains(key + "_se") && a.contains(key + "_reason"))
          << where << "." << key;
      if (a[key].is_null()) {
        EXPECT_TRUE(a[key + "_se"].is_null()) << where << "." << key;
        ASSERT_TRUE(a[key + "_reason"].is_string()) << where << "." << key;
        EXPECT_FALSE(a[key + "_reason"].get<std::string>().empty());
      } else {
        ExpectEstimate(a, key, where);
        EXPECT_TRUE(a[key + "_reason"].is_null()) << where << "." << key;
      }
    }
    EXPECT_TRUE(a["bias_instability_tau_s"].is_null() || a["bias_instability_tau_s"].is_number());
    ExpectNumbers(a["noise_fit"], {"points", "terms", "chi2", "iterations"}, where);
    // White encoder noise (2.01″ / 7.45″) differentiated is white angle
    // noise in the drift rate: the Allan fit reports a Q.
    EXPECT_TRUE(a["quantisation_arcsec"].is_number()) << a["quantisation_arcsec_reason"];
    ASSERT_FALSE(a["points"].empty());
    for (const json& p : a["points"]) {
      ExpectAllFiniteAndNonNull(p, where + ".points");
      ExpectNumbers(p, {"tau_s", "adev_deg_per_h", "ci_low", "ci_high", "clusters", "edf", "alpha"},
                    "allan.points");
      EXPECT_TRUE(p["noise_id"] == "lag1_acf" || p["noise_id"] == "fitted_model");
      EXPECT_LE(p["ci_low"].get<double>(), p["adev_deg_per_h"].get<double>());
      EXPECT_GE(p["ci_high"].get<double>(), p["adev_deg_per_h"].get<double>());
    }
  }

  ExpectNumbers(j["diagnostics"],
                {"samples", "condition_number", "iterations", "fft_omega_d_rad_s",
                 "rms_inner_arcsec", "rms_outer_arcsec", "hac_bandwidth_s"},
                "diagnostics");
  EXPECT_TRUE(j["diagnostics"]["converged"].get<bool>());
  EXPECT_TRUE(j["diagnostics"]["initialisation"].is_string());

  EXPECT_EQ(j["verdict"]["result"], "pass");
  EXPECT_DOUBLE_EQ(j["verdict"]["limits"]["residual_std_inner_arcsec"].get<double>(), 8.64);
  EXPECT_DOUBLE_EQ(j["verdict"]["limits"]["residual_std_outer_arcsec"].get<double>(), 8.64);
  EXPECT_FALSE(j["verdict"]["limits"].contains("trend_inner_abs_deg_per_h"));  // not set
  ASSERT_GE(j["verdict"]["checks"].size(), 2u);
  for (const json& c : j["verdict"]["checks"]) {
    EXPECT_TRUE(c["name"].is_string());
    ExpectNumbers(c, {"value", "low", "high", "limit"}, "verdict.checks");
    EXPECT_TRUE(c["verdict"] == "pass" || c["verdict"] == "marginal" || c["verdict"] == "fail");
  }

  EXPECT_DOUBLE_EQ(j["options"]["warmup_h"].get<double>(), 24);
  EXPECT_DOUBLE_EQ(j["options"]["fit_h"].get<double>(), 24);
  EXPECT_DOUBLE_EQ(j["options"]["eval_h"].get<double>(), 24);
  EXPECT_EQ(j["software"]["name"], "servodrift");
  EXPECT_EQ(j["software"]["version"], SERVODRIFT_VERSION);
}

// Every key ending in _se sits beside its estimate, and vice versa for the
// model, drift blocks.
TEST_F(FitReportTest, EverySeHasItsEstimate) {
  const json j = CampaignToJson(*result_, *options_);
  int count = 0;
  std::function<void(const json&)> walk = [&](const json& o) {
    if (!o.is_object()) return;
    for (auto it = o.begin(); it != o.end(); ++it) {
      const std::string& k = it.key();
      if (k.size() > 3 && k.compare(k.size() - 3, 3, "_se") == 0) {
        EXPECT_TRUE(o.contains(k.substr(0, k.size() - 3))) << k;
        ++count;
      }
      walk(*it);
    }
  };
  walk(j);
  // model, inner, outer (with σ), drift; 5 noise terms per Allan curve (4).
  EXPECT_EQ(count, 5 + 5 + 5 + 6 + 4 * 5);
}

TEST_F(FitReportTest, LimitsThatAreSetAreEmitted) {
  core::CampaignOptions opt = *options_;
  opt.limits.trend_inner_abs_deg_per_h = 0.01;
  opt.limits.b0_abs_deg_per_h = 0.5;
  const json j = CampaignToJson(*result_, opt);
  EXPECT_DOUBLE_EQ(j["verdict"]["limits"]["trend_inner_abs_deg_per_h"].get<double>(), 0.01);
  EXPECT_DOUBLE_EQ(j["verdict"]["limits"]["b0_abs_deg_per_h"].get<double>(), 0.5);
  EXPECT_FALSE(j["verdict"]["limits"].contains("trend_outer_abs_deg_per_h"));
}

// A non-finite value in the result becomes null, never NaN in the text.
TEST_F(FitReportTest, NonFiniteBecomesNull) {
  core::CampaignResult r = *result_;
  r.model.zeta.se = std::numeric_limits<double>::quiet_NaN();
  r.drift.a0_deg_per_h.value = std::numeric_limits<double>::infinity();
  r.evaluation.outer.std_arcsec = -std::numeric_limits<double>::infinity();
  const json j = CampaignToJson(r, *options_);
  EXPECT_TRUE(j["model"]["zeta_se"].is_null());
  EXPECT_TRUE(j["drift"]["a0_deg_per_h"].is_null());
  EXPECT_TRUE(j["residuals"]["outer"]["std_arcsec"].is_null());
  const std::string text = j.dump();
  EXPECT_EQ(text.find("nan"), std::string::npos);
  EXPECT_EQ(text.find("inf"), std::string::npos);
  // And it is valid JSON that reads back.
  const json back = json::parse(text);
  EXPECT_TRUE(back["model"]["zeta_se"].is_null());
}

TEST_F(FitReportTest, AllanAbsentIsNull) {
  core::CampaignResult r = *result_;
  r.allan_inner.reset();
  const json j = CampaignToJson(r, *options_);
  EXPECT_TRUE(j["allan"]["inner"].is_null());
  EXPECT_TRUE(j["allan"]["outer"].is_object());
}

// The exact-kinematics block (core/METHOD.md §5.4) and whose residuals the
// verdict judged; on this model-form record the paper-form curve decides.
TEST_F(FitReportTest, ExactBlockAndResidualsFrom) {
  const json j = CampaignToJson(*result_, *options_);
  ASSERT_TRUE(j.contains("exact") && j["exact"].is_object()) << j.dump();
  const json& e = j["exact"];
  ExpectNumbers(e,
                {"t0_unix_s", "theta_x0_deg", "theta_y0_deg", "a0_deg_per_h", "a1_per_h",
                 "a2_per_h", "b0_deg_per_h", "b1_per_h", "b2_per_h", "iterations", "bins", "bin_s",
                 "step_s", "bin_rms_arcsec"},
                "exact");
  EXPECT_TRUE(e["converged"].is_boolean());
  for (const char* block : {"fit_residuals", "residuals"}) {
    for (const char* axis : {"inner", "outer"}) {
      ExpectNumbers(e[block][axis], {"mean_arcsec", "std_arcsec", "max_abs_arcsec", "n"},
                    std::string("exact.") + block + "." + axis);
    }
  }
  EXPECT_EQ(j["verdict"]["residuals_from"], result_->verdict_from_exact ? "exact" : "model");
  EXPECT_EQ(j["verdict"]["residuals_from"], "model");

  core::CampaignResult r = *result_;
  r.exact.reset();
  r.exact_error = core::Error{core::ErrorCode::kDegenerate, "exact fit: singular normal matrix"};
  const json failed = CampaignToJson(r, *options_);
  EXPECT_EQ(failed["exact"]["error"]["code"], "degenerate");
  EXPECT_NE(CampaignToTable(r, *options_).find("error degenerate"), std::string::npos);
  r.verdict_from_exact = true;
  EXPECT_EQ(CampaignToJson(r, *options_)["verdict"]["residuals_from"], "exact");
}

TEST_F(FitReportTest, TableHasTable1RowsParametersAndVerdict) {
  const std::string t = CampaignToTable(*result_, *options_);
  for (const char* s : {"inner axis",
                        "outer axis",
                        "mean (″)",
                        "std (″)",
                        "α0",
                        "α1",
                        "α2",
                        "φ1",
                        "β0",
                        "β1",
                        "β2",
                        "φ2",
                        "ωd",
                        "ωd/ωe",
                        "ppm",
                        "a0",
                        "a1",
                        "a2",
                        "b0",
                        "b1",
                        "b2",
                        "°/h",
                        "1/h",
                        "rad/s",
                        "coverage",
                        "±",
                        "Verdict",
                        "=> refined: PASS",
                        "Exact-kinematics prediction",
                        "verdict residuals from"}) {
    EXPECT_NE(t.find(s), std::string::npos) << "missing '" << s << "' in\n" << t;
  }
  EXPECT_EQ(t.find("nan"), std::string::npos) << t;
}

TEST_F(FitReportTest, ComparisonTableHasBothColumnsAndErrors) {
  core::CampaignOptions opt = *options_;
  const std::string t = ComparisonTable(
      {TableColumn{"paper", nullptr,
                   core::Error{core::ErrorCode::kNoConvergence, "did not converge"}},
       TableColumn{"refined", result_, std::nullopt}},
      opt);
  EXPECT_NE(t.find("paper vs refined"), std::string::npos) << t;
  EXPECT_NE(t.find("paper: error no_convergence: did not converge"), std::string::npos) << t;
  EXPECT_NE(t.find("refined mean (″)"), std::string::npos) << t;
  EXPECT_NE(t.find("=> refined: PASS"), std::string::npos) << t;
}

// Quantities equal in every column are printed once, under their heading,
// in the "equal for every method" section; nothing is lost.
TEST_F(FitReportTest, ComparisonTablePrintsSharedQuantitiesOnce) {
  const std::string t = ComparisonTable(
      {TableColumn{"a", result_, std::nullopt}, TableColumn{"b", result_, std::nullopt}},
      *options_);
  const auto count = [&](const std::string& s) {
    std::size_t n = 0;
    for (std::size_t at = t.find(s); at != std::string::npos; at = t.find(s, at + 1)) ++n;
    return n;
  };
  EXPECT_EQ(count("Equal for every method (a vs b), shown once:"), 1u) << t;
  for (const char* row : {"angle random walk, inner / outer", "white angle noise Q, inner / outer",
                          "eval residual std inner / outer", "Random drift (Allan deviation"}) {
    EXPECT_EQ(count(row), 1u) << "'" << row << "' in\n" << t;
  }
  // The shared section comes after the per-method table and before the verdict.
  EXPECT_LT(t.find("parameter"), t.find("Equal for every method"));
  EXPECT_LT(t.find("Equal for every method"), t.find("Verdict"));
}

}  // namespace
}  // namespace servodrift::server

namespace servodrift::server {
namespace {

// A clean campaign has an empty `warnings` list; one glitch in day 3 gives
// an `outliers` entry in the JSON and in the table, with the raw std beside
// the clean one.
TEST_F(FitReportTest, WarningsInJsonAndTable) {
  const json clean = CampaignToJson(*result_, *options_);
  ASSERT_TRUE(clean["warnings"].is_array());
  EXPECT_TRUE(clean["warnings"].empty());
  EXPECT_TRUE(clean["verdict"]["reasons"].empty());
  EXPECT_EQ(clean["robustness"]["glitches"]["count"], 0);
  EXPECT_EQ(CampaignToTable(*result_, *options_).find("Warnings:"), std::string::npos);

  core::SamplingOptions sampling;
  sampling.days = 3;
  sampling.noise_x_arcsec = 2.01;
  sampling.noise_y_arcsec = 7.45;
  sampling.seed = 42;
  core::ModelFormOptions model;
  model.t0_unix_s = sampling.start_unix_s + 86400.0;
  core::Series record = core::SimulateModelForm(sampling, model).value();
  record.theta_x_deg[2 * 86400 + 777] += 0.3;
  const core::CampaignResult r = core::RunCampaign(record, *options_).value();
  const json j = CampaignToJson(r, *options_);
  ASSERT_EQ(j["warnings"].size(), 1u);
  EXPECT_EQ(j["warnings"][0]["code"], "outliers");
  EXPECT_EQ(j["warnings"][0]["value"], 1.0);
  EXPECT_DOUBLE_EQ(j["warnings"][0]["from"].get<double>(), record.t_s[2 * 86400 + 777]);
  EXPECT_EQ(j["robustness"]["glitches"]["list"][0]["axis"], "inner");
  EXPECT_GT(j["robustness"]["raw_residuals"]["inner"]["std_arcsec"].get<double>(),
            1.5 * j["residuals"]["inner"]["std_arcsec"].get<double>());
  const std::string table = CampaignToTable(r, *options_);
  EXPECT_NE(table.find("Warnings:"), std::string::npos);
  EXPECT_NE(table.find("! outliers: 1 isolated glitch"), std::string::npos);
  EXPECT_NE(table.find("inner, raw"), std::string::npos);
}

}  // namespace
}  // namespace servodrift::server
