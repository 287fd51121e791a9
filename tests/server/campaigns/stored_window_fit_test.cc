// The window fit of a stored run (server/campaigns/stored_window_fit.cc):
// the stored limits parsed or refused by name, loading on a reader, and the
// outcomes that are not fits. The fit itself is RunWindowFit's (its numbers
// are compared with the manual fit route in scheduler_test.cc).
#include "campaigns/stored_window_fit.h"

#include <gtest/gtest.h>

#include <memory>
#include <string>
#include <vector>

#include "storage/store.h"

namespace servodrift::server {
namespace {

RunInfo RunWithId(std::int64_t id, std::string model = "") {
  RunInfo r;
  r.id = id;
  r.gyro_model = std::move(model);
  return r;
}

TEST(StoredWindowFit, StoredLimitsParseOrFailNamingTheRunTheSourceAndTheText) {
  auto ok = ParseStoredLimits(RunWithId(3),
                              EffectiveLimits{R"({"residual_std_inner_arcsec": 4.5})", "run"});
  ASSERT_TRUE(ok.ok()) << ok.error().message;
  EXPECT_EQ(ok->residual_std_inner_arcsec, 4.5);
  EXPECT_EQ(ok->residual_std_outer_arcsec, core::Limits{}.residual_std_outer_arcsec);
  EXPECT_TRUE(ParseStoredLimits(RunWithId(3), EffectiveLimits{"{}", "default"}).ok());

  auto bad =
      ParseStoredLimits(RunWithId(7), EffectiveLimits{R"({"residual_std_inner_arcsec":)", "run"});
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.error().code, servodrift::core::ErrorCode::kCorruptLimits);
  EXPECT_EQ(
      bad.error().message,
      R"(run 7: its stored limits_json is unusable (not JSON): '{"residual_std_inner_arcsec":')");
  bad = ParseStoredLimits(RunWithId(8, "FOG-X"), EffectiveLimits{R"({"a0": 1})", "profile"});
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.error().message,
            "run 8: the acceptance profile of its gyro model 'FOG-X' is unusable (unknown limit "
            "'a0'; valid: residual_std_inner_arcsec, residual_std_outer_arcsec, "
            "trend_inner_abs_deg_per_h, trend_outer_abs_deg_per_h, a0_abs_deg_per_h, "
            "b0_abs_deg_per_h, aging): '{\"a0\": 1}'");
  bad = ParseStoredLimits(RunWithId(9), EffectiveLimits{"[1]", "run"});
  EXPECT_EQ(bad.error().code, servodrift::core::ErrorCode::kCorruptLimits);

  // A long or binary row is quoted cut to 200 bytes, printable ASCII only.
  const std::string junk = "\x01\xff" + std::string(300, 'x');
  bad = ParseStoredLimits(RunWithId(4), EffectiveLimits{junk, "run"});
  ASSERT_FALSE(bad.ok());
  const std::string& m = bad.error().message;
  EXPECT_NE(m.find("'??" + std::string(198, 'x') + "'... (302 bytes)"), std::string::npos) << m;
  EXPECT_EQ(m.find(std::string(199, 'x')), std::string::npos);
}

TEST(StoredWindowFit, LoadsTheRunItsLimitsAndTheWindowOnAReader) {
  auto store = Store::Open(":memory:");
  ASSERT_TRUE(store.ok());
  ASSERT_TRUE((*store)->CreateTable("T1", 45).ok());
  RunSpec spec;
  spec.gyro_serial = "G-1";
  spec.table_name = "T1";
  spec.limits_json = "not json";
  auto run = (*store)->CreateRun(spec);
  ASSERT_TRUE(run.ok());
  const double t0 = 1.7e9;
  std::vector<Sample> samples;
  for (int i = 0; i < 10; ++i) samples.push_back(Sample{t0 + i, 0.1, 0.2});
  ASSERT_TRUE((*store)->InsertSamples(run->id, samples, t0 + 100).ok());
  StoreReader& r = (*store)->reader();

  const WindowSpec w{t0 + 2, t0 + 5, t0 + 7};
  int calls = 0;
  auto loaded = LoadStoredWindow(r, run->id, [&](const RunInfo& info) -> core::Result<WindowSpec> {
    ++calls;
    EXPECT_EQ(info.id, run->id);
    return w;
  });
  ASSERT_TRUE(loaded.ok()) << loaded.error().message;
  EXPECT_EQ(calls, 1);
  EXPECT_EQ(loaded->run.id, run->id);
  EXPECT_EQ(loaded->limits.source, "run");  // corrupt, passed on
  EXPECT_EQ(loaded->series.size(), 6u);     // t0+2 … t0+7, inclusive
  EXPECT_EQ(loaded->window.fit_to, w.fit_to);

  // The window's error and an unknown run are load errors.
  auto refused = LoadStoredWindow(r, run->id, [](const RunInfo&) -> core::Result<WindowSpec> {
    return core::Error{core::ErrorCode::kBadWindow, "no"};
  });
  EXPECT_EQ(refused.error().code, servodrift::core::ErrorCode::kBadWindow);
  EXPECT_EQ(LoadStoredWindow(r, run->id + 1,
                             [&](const RunInfo&) -> core::Result<WindowSpec> { return w; })
                .error()
                .code,
            servodrift::core::ErrorCode::kNotFound);

  // Judged: coverage first when asked (6 s of 1 Hz samples in a 5 s window
  // are covered), then the corrupt limits fail it; nothing is fitted.
  StoredWindowFitOptions o;
  StoredWindowFit fit = FitStoredWindow(*loaded, o);
  EXPECT_EQ(fit.status, "failed");
  EXPECT_FALSE(fit.coverage.has_value());
  ASSERT_TRUE(fit.error.has_value());
  EXPECT_EQ(fit.error->code, servodrift::core::ErrorCode::kCorruptLimits);
  EXPECT_FALSE(fit.outcome.has_value());
  EXPECT_EQ(fit.limits_source, "run");
  o.min_coverage = 0.9;
  fit = FitStoredWindow(*loaded, o);
  ASSERT_TRUE(fit.coverage.has_value());
  EXPECT_TRUE(fit.coverage->sufficient);
  EXPECT_EQ(fit.error->code, servodrift::core::ErrorCode::kCorruptLimits);
  // A window with a hole is insufficient_data before its limits are looked at.
  StoredWindow holed = *loaded;
  holed.window = WindowSpec{t0 + 2, t0 + 5, t0 + 30};
  fit = FitStoredWindow(holed, o);
  EXPECT_EQ(fit.status, "insufficient_data");
  EXPECT_FALSE(fit.error.has_value());
}

}  // namespace
}  // namespace servodrift::server
