// The stored fit JSON read back typed (reports/stored_fit.h): a real fit
// parses without error, and a missing or mistyped field the report shows is
// an error naming it, not a silent blank.
#include "reports/stored_fit.h"

#include <gtest/gtest.h>

#include <string>

#include "core/campaign.h"
#include "core/simulator.h"
#include "reports/fit_format.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

constexpr double kExactTol = 1e-12;

// The stored JSON of one simulated 3-day, 1 Hz campaign (~0.1 s).
const json& RealFit() {
  static const json fit = [] {
    core::SamplingOptions sampling;
    sampling.days = 3;
    sampling.rate_hz = 1;
    sampling.seed = 11;
    core::ModelFormOptions model;
    model.t0_unix_s = sampling.start_unix_s + 86400.0;
    auto record = core::SimulateModelForm(sampling, model);
    if (!record.ok()) return json();
    const core::CampaignOptions options;
    auto result = core::RunCampaign(*record, options);
    if (!result.ok()) return json();
    return CampaignToJson(*result, options);
  }();
  return fit;
}

TEST(StoredFit, RealFitParsesWithEveryShownField) {
  const json& j = RealFit();
  ASSERT_TRUE(j.is_object()) << "simulated campaign failed";
  const StoredFit f = ParseStoredFit(j.dump());
  ASSERT_FALSE(f.error.has_value()) << f.error->message;
  EXPECT_EQ(f.method, j["method"].get<std::string>());
  EXPECT_EQ(f.verdict, j["verdict"]["result"].get<std::string>());
  ASSERT_TRUE(f.residual_std_inner_arcsec.value.has_value());
  EXPECT_NEAR(*f.residual_std_inner_arcsec.value,
              j["residuals"]["inner"]["std_arcsec"].get<double>(), kExactTol);
  ASSERT_TRUE(f.residual_mean_outer_arcsec.value.has_value());
  EXPECT_NEAR(*f.residual_mean_outer_arcsec.value,
              j["residuals"]["outer"]["mean_arcsec"].get<double>(), kExactTol);
  ASSERT_TRUE(f.a0_deg_per_h.value && f.a0_deg_per_h.se);
  EXPECT_NEAR(*f.a0_deg_per_h.value, j["drift"]["a0_deg_per_h"].get<double>(), kExactTol);
  EXPECT_NEAR(*f.a0_deg_per_h.se, j["drift"]["a0_deg_per_h_se"].get<double>(), kExactTol);
  ASSERT_TRUE(f.omega_d_over_sidereal.value.has_value());
  EXPECT_NEAR(*f.omega_d_over_sidereal.value, j["model"]["omega_d_over_sidereal"].get<double>(),
              kExactTol);
  ASSERT_TRUE(f.alpha1_deg_per_h.value.has_value());
  ASSERT_TRUE(f.beta1_deg_per_h.value.has_value());
  ASSERT_TRUE(f.fit_window && f.eval_window);
  EXPECT_NEAR(*f.eval_window->to, j["windows"]["eval"]["to"].get<double>(), kExactTol);
  EXPECT_EQ(f.residuals_inner, j["residuals"]["inner"]);
  EXPECT_EQ(f.model, j["model"]);
  EXPECT_EQ(f.allan, j["allan"]);
  EXPECT_TRUE(f.warnings.is_array());
}

TEST(StoredFit, MissingRequiredFieldIsAnErrorNamingIt) {
  json j = RealFit();
  ASSERT_TRUE(j.is_object());
  j["residuals"]["inner"].erase("std_arcsec");
  const StoredFit f = ParseStoredFit(j.dump());
  ASSERT_TRUE(f.error.has_value());
  EXPECT_EQ(f.error->code, core::ErrorCode::kBadStoredFit);
  EXPECT_NE(f.error->message.find("residuals.inner.std_arcsec: missing"), std::string::npos)
      << f.error->message;
  EXPECT_FALSE(f.residual_std_inner_arcsec.value.has_value());
  // What did parse is kept.
  EXPECT_TRUE(f.residual_std_outer_arcsec.value.has_value());
  EXPECT_TRUE(f.a0_deg_per_h.value.has_value());
}

TEST(StoredFit, RenamedBlockIsAnErrorForEachRequiredField) {
  json j = RealFit();
  ASSERT_TRUE(j.is_object());
  j["residual"] = j["residuals"];  // a rename of the key
  j.erase("residuals");
  const StoredFit f = ParseStoredFit(j.dump());
  ASSERT_TRUE(f.error.has_value());
  EXPECT_NE(f.error->message.find("residuals: missing"), std::string::npos) << f.error->message;
  EXPECT_NE(f.error->message.find("residuals.outer.mean_arcsec: missing"), std::string::npos)
      << f.error->message;
}

TEST(StoredFit, WrongTypeIsAnErrorNamingItAndTheType) {
  json j = RealFit();
  ASSERT_TRUE(j.is_object());
  j["drift"]["b0_deg_per_h"] = "0.01";
  j["verdict"]["result"] = 1;
  const StoredFit f = ParseStoredFit(j.dump());
  ASSERT_TRUE(f.error.has_value());
  EXPECT_NE(f.error->message.find("drift.b0_deg_per_h: expected a number or null, got string"),
            std::string::npos)
      << f.error->message;
  EXPECT_NE(f.error->message.find("verdict.result: expected a string, got number"),
            std::string::npos)
      << f.error->message;
  EXPECT_FALSE(f.b0_deg_per_h.value.has_value());
  EXPECT_FALSE(f.verdict.has_value());
}

TEST(StoredFit, NullNumbersAndAbsentOptionalBlocksAreNotErrors) {
  // The format writes non-finite numbers as null; old fits lack warnings,
  // windows, figures and whole blocks of quantities.
  const json j = {{"method", "paper"},
                  {"verdict", {{"result", "fail"}}},
                  {"residuals",
                   {{"inner", {{"mean_arcsec", nullptr}, {"std_arcsec", 1.5}}},
                    {"outer", {{"mean_arcsec", 0.5}, {"std_arcsec", nullptr}}}}}};
  const StoredFit f = ParseStoredFit(j.dump());
  EXPECT_FALSE(f.error.has_value()) << f.error->message;
  EXPECT_FALSE(f.residual_mean_inner_arcsec.value.has_value());
  EXPECT_EQ(f.residual_std_inner_arcsec.value, 1.5);
  EXPECT_FALSE(f.a0_deg_per_h.value.has_value());
  EXPECT_FALSE(f.fit_window.has_value());
  EXPECT_TRUE(f.warnings.is_null());
  EXPECT_TRUE(f.raw_series.is_null());
}

TEST(StoredFit, NotAJsonObjectIsAnError) {
  for (const char* text : {"{not json", "[1, 2]", ""}) {
    const StoredFit f = ParseStoredFit(text);
    ASSERT_TRUE(f.error.has_value()) << text;
    EXPECT_EQ(f.error->name(), "bad_stored_fit");
    EXPECT_FALSE(f.method.has_value());
  }
}

}  // namespace
}  // namespace servodrift::server
