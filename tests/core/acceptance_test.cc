// Tests of core/acceptance.h: pass / marginal / fail against limits.
#include "core/acceptance.h"

#include <gtest/gtest.h>

#include <cstddef>
#include <random>
#include <string>
#include <vector>

#include "core/evaluation.h"
#include "core/identification.h"
#include "core/units.h"

namespace servodrift::core {
namespace {

ResidualStats Stats(double std, double low, double high, std::size_t n = 1000) {
  ResidualStats s;
  s.n = n;
  s.std_arcsec = std;
  s.std_ci_low_arcsec = low;
  s.std_ci_high_arcsec = high;
  s.n_effective = static_cast<double>(n);
  return s;
}

Evaluation Eval(const ResidualStats& inner, const ResidualStats& outer) {
  Evaluation e;
  e.inner = inner;
  e.outer = outer;
  return e;
}

const Check* Find(const Acceptance& a, const std::string& name) {
  for (const Check& c : a.checks) {
    if (c.name == name) return &c;
  }
  return nullptr;
}

TEST(VerdictName, Strings) {
  EXPECT_STREQ(VerdictName(Verdict::kPass), "pass");
  EXPECT_STREQ(VerdictName(Verdict::kMarginal), "marginal");
  EXPECT_STREQ(VerdictName(Verdict::kFail), "fail");
}

TEST(Judge, DefaultLimitsCheckBothResidualStds) {
  const Acceptance a =
      Judge(Limits{}, Eval(Stats(2.0, 1.9, 2.1), Stats(7.4, 7.2, 7.6)), ModelFit{}, nullptr);
  ASSERT_EQ(a.checks.size(), 2u);
  EXPECT_EQ(a.verdict, Verdict::kPass);
  const Check* inner = Find(a, "residual_std_inner_arcsec");
  ASSERT_NE(inner, nullptr);
  EXPECT_EQ(inner->value, 2.0);
  EXPECT_EQ(inner->low, 1.9);
  EXPECT_EQ(inner->high, 2.1);
  EXPECT_EQ(inner->limit, kDefaultResidualStdLimitArcsec);
  EXPECT_NE(Find(a, "residual_std_outer_arcsec"), nullptr);
}

TEST(Judge, ResidualStdPassMarginalFail) {
  const Limits limits;  // 8.64″ on each axis
  const ResidualStats pass = Stats(8.0, 7.5, 8.5);
  const ResidualStats marginal = Stats(8.6, 8.2, 9.0);
  const ResidualStats fail = Stats(9.5, 9.0, 10.0);
  EXPECT_EQ(Judge(limits, Eval(pass, pass), ModelFit{}, nullptr).verdict, Verdict::kPass);
  EXPECT_EQ(Judge(limits, Eval(pass, marginal), ModelFit{}, nullptr).verdict, Verdict::kMarginal);
  EXPECT_EQ(Judge(limits, Eval(fail, marginal), ModelFit{}, nullptr).verdict, Verdict::kFail);
  const Acceptance a = Judge(limits, Eval(marginal, fail), ModelFit{}, nullptr);
  EXPECT_EQ(Find(a, "residual_std_inner_arcsec")->verdict, Verdict::kMarginal);
  EXPECT_EQ(Find(a, "residual_std_outer_arcsec")->verdict, Verdict::kFail);
  EXPECT_EQ(a.verdict, Verdict::kFail);
}

TEST(Judge, BoundariesAndPerAxisLimits) {
  Limits limits;
  limits.residual_std_inner_arcsec = 2.5;
  limits.residual_std_outer_arcsec = 10.0;
  // high == limit passes; low == limit is marginal (not wholly above).
  const Acceptance a =
      Judge(limits, Eval(Stats(2.4, 2.3, 2.5), Stats(11, 10.0, 12)), ModelFit{}, nullptr);
  EXPECT_EQ(Find(a, "residual_std_inner_arcsec")->verdict, Verdict::kPass);
  EXPECT_EQ(Find(a, "residual_std_outer_arcsec")->verdict, Verdict::kMarginal);
  EXPECT_EQ(Find(a, "residual_std_outer_arcsec")->limit, 10.0);
}

TEST(Judge, TooFewResidualsIsMarginal) {
  const Acceptance a =
      Judge(Limits{}, Eval(Stats(0, 0, 0, 1), Stats(1, 0.9, 1.1)), ModelFit{}, nullptr);
  EXPECT_EQ(Find(a, "residual_std_inner_arcsec")->verdict, Verdict::kMarginal);
  EXPECT_EQ(a.verdict, Verdict::kMarginal);
}

TEST(Judge, TrendLimitsUseTwoStandardErrorsOfAbsoluteValue) {
  ModelFit fit;
  fit.inner.trend_deg_per_h = {-0.0082, 0.001};  // |α1| ∈ [0.0062, 0.0102]
  fit.outer.trend_deg_per_h = {0.001, 0.001};    // interval spans 0: [0, 0.003]
  const Evaluation ok = Eval(Stats(2, 1.9, 2.1), Stats(2, 1.9, 2.1));
  constexpr double kTol = 1e-15;

  Limits limits;
  limits.trend_inner_abs_deg_per_h = 0.02;
  limits.trend_outer_abs_deg_per_h = 0.0025;
  Acceptance a = Judge(limits, ok, fit, nullptr);
  ASSERT_EQ(a.checks.size(), 4u);
  const Check* in = Find(a, "trend_inner_abs_deg_per_h");
  ASSERT_NE(in, nullptr);
  EXPECT_NEAR(in->value, 0.0082, kTol);
  EXPECT_NEAR(in->low, 0.0062, kTol);
  EXPECT_NEAR(in->high, 0.0102, kTol);
  EXPECT_EQ(in->verdict, Verdict::kPass);
  const Check* out = Find(a, "trend_outer_abs_deg_per_h");
  ASSERT_NE(out, nullptr);
  EXPECT_EQ(out->low, 0.0);
  EXPECT_NEAR(out->high, 0.003, kTol);
  EXPECT_EQ(out->verdict, Verdict::kMarginal);
  EXPECT_EQ(a.verdict, Verdict::kMarginal);

  limits.trend_inner_abs_deg_per_h = 0.005;  // below 0.0062: fail
  limits.trend_outer_abs_deg_per_h = 0.01;
  a = Judge(limits, ok, fit, nullptr);
  EXPECT_EQ(Find(a, "trend_inner_abs_deg_per_h")->verdict, Verdict::kFail);
  EXPECT_EQ(Find(a, "trend_outer_abs_deg_per_h")->verdict, Verdict::kPass);
  EXPECT_EQ(a.verdict, Verdict::kFail);
}

TEST(Judge, DriftConstantLimits) {
  DriftFit drift;
  drift.a0_deg_per_h = {0.05, 0.01};  // |a0| ∈ [0.03, 0.07]
  drift.b0_deg_per_h = {-0.2, 0.01};  // |b0| ∈ [0.18, 0.22]
  const Evaluation ok = Eval(Stats(2, 1.9, 2.1), Stats(2, 1.9, 2.1));
  Limits limits;
  limits.a0_abs_deg_per_h = 0.1;
  limits.b0_abs_deg_per_h = 0.2;
  Acceptance a = Judge(limits, ok, ModelFit{}, &drift);
  ASSERT_EQ(a.checks.size(), 4u);
  EXPECT_EQ(Find(a, "a0_abs_deg_per_h")->verdict, Verdict::kPass);
  EXPECT_EQ(Find(a, "b0_abs_deg_per_h")->verdict, Verdict::kMarginal);
  EXPECT_EQ(a.verdict, Verdict::kMarginal);
  limits.a0_abs_deg_per_h = 0.02;
  a = Judge(limits, ok, ModelFit{}, &drift);
  EXPECT_EQ(Find(a, "a0_abs_deg_per_h")->verdict, Verdict::kFail);
  EXPECT_EQ(a.verdict, Verdict::kFail);

  // A drift limit without a drift fit cannot be confirmed: marginal.
  a = Judge(limits, ok, ModelFit{}, nullptr);
  ASSERT_NE(Find(a, "a0_abs_deg_per_h"), nullptr);
  EXPECT_EQ(Find(a, "a0_abs_deg_per_h")->verdict, Verdict::kMarginal);
  EXPECT_EQ(a.verdict, Verdict::kMarginal);
}

TEST(Judge, PaperResidualsPassTheDefaultBar) {
  // Day 3 at 1 Hz with the paper's residual stds (2.01″ / 7.45″, white):
  // both intervals lie below 8.64″. An axis at the limit is marginal, 9.5″ fails.
  constexpr std::size_t kN = 86400;
  std::mt19937_64 rng(2007);
  const auto white = [&](double sigma) {
    std::normal_distribution<double> d(0.0, sigma);
    std::vector<double> r(kN);
    for (double& v : r) v = d(rng);
    return ComputeResidualStats(r);
  };
  // Named, so the draws happen in a fixed order.
  const ResidualStats paper_inner = white(2.01);
  const ResidualStats paper_outer = white(7.45);
  // White residuals rescaled to a sample std of exactly the limit: the
  // limit then lies inside the interval whatever the draw.
  std::normal_distribution<double> unit(0.0, 1.0);
  std::vector<double> r(kN);
  for (double& v : r) v = unit(rng);
  const double scale = kDefaultResidualStdLimitArcsec / ComputeResidualStats(r).std_arcsec;
  for (double& v : r) v *= scale;
  const ResidualStats at_limit = ComputeResidualStats(r);
  const ResidualStats above = white(9.5);
  EXPECT_EQ(Judge(Limits{}, Eval(paper_inner, paper_outer), ModelFit{}, nullptr).verdict,
            Verdict::kPass);
  EXPECT_EQ(Judge(Limits{}, Eval(paper_inner, at_limit), ModelFit{}, nullptr).verdict,
            Verdict::kMarginal);
  EXPECT_EQ(Judge(Limits{}, Eval(above, paper_outer), ModelFit{}, nullptr).verdict, Verdict::kFail);
}

}  // namespace
}  // namespace servodrift::core
