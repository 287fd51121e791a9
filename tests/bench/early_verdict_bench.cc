// Cost of one early-verdict refresh (core/early_verdict.h, what the
// scheduler's early thread computes per run at most every early_refresh_s):
// residuals of the evaluation samples so far against the fitted curve, their
// statistics and noise model, the Kalman filter and 2000 Monte-Carlo draws.
// 1 Hz, the fit window 24 h, `hours` of the evaluation window seen (the
// argument); items are the samples so far. The load of those samples from
// the store is BM_LoadSeries-like and not included.
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <iostream>

#include "core/early_verdict.h"
#include "core/identification.h"
#include "core/simulator.h"

namespace {

using namespace servodrift::core;

struct Fixture {
  ModelFit fit;
  Series eval;
  double t_fit_end = 0;
};

const Fixture& Data() {
  static const Fixture f = [] {
    SamplingOptions s;
    s.days = 2;
    s.rate_hz = 1;
    s.noise_x_arcsec = 2;
    s.noise_y_arcsec = 7.45;
    ModelFormOptions m;
    m.t0_unix_s = s.start_unix_s;
    auto rec = SimulateModelForm(s, m);
    if (!rec) std::abort();
    Fixture out;
    out.t_fit_end = s.start_unix_s + 86400;
    Series fit;
    for (std::size_t i = 0; i < rec->size(); ++i) {
      (rec->t_s[i] < out.t_fit_end ? fit : out.eval)
          .push_back(rec->t_s[i], rec->theta_x_deg[i], rec->theta_y_deg[i]);
    }
    auto model = FitModel(fit, s.start_unix_s);
    if (!model) std::abort();
    out.fit = *model;
    return out;
  }();
  return f;
}

void BM_EarlyVerdictRefresh(benchmark::State& state) {
  const Fixture& f = Data();
  const double hours = static_cast<double>(state.range(0));
  Series so_far;
  for (std::size_t i = 0; i < f.eval.size() && f.eval.t_s[i] < f.t_fit_end + hours * 3600; ++i) {
    so_far.push_back(f.eval.t_s[i], f.eval.theta_x_deg[i], f.eval.theta_y_deg[i]);
  }
  EarlyPrediction pred;
  pred.model = &f.fit;
  Limits limits;
  for (auto _ : state) {
    auto v = ComputeEarlyVerdict(pred, so_far, f.t_fit_end, f.t_fit_end + 86400, 1, limits);
    if (!v) {
      state.SkipWithError(v.error().message.c_str());
      break;
    }
    benchmark::DoNotOptimize(v->p_fail);
  }
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(so_far.size()));
}
BENCHMARK(BM_EarlyVerdictRefresh)->Arg(1)->Arg(6)->Arg(12)->Arg(23)->Unit(benchmark::kMillisecond);

}  // namespace
