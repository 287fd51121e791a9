// Benchmarks of the identification: a refined fit of a 24 h
// window must take ≤ 10 ms at 1 Hz and ≤ 100 ms at 10 Hz on one core.
//
// Data: the paper's model form (the paper's Table 1 parameters, ωd = sidereal rate)
// with 2″ / 7.45″ white encoder noise, generated once outside the timing
// loop. Items are samples of the window.
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <iostream>
#include <map>

#include "core/campaign.h"
#include "core/identification.h"
#include "core/series.h"
#include "core/simulator.h"

namespace {

using servodrift::core::FitModel;
using servodrift::core::FitOptions;
using servodrift::core::Method;
using servodrift::core::ModelFormOptions;
using servodrift::core::SamplingOptions;
using servodrift::core::Series;
using servodrift::core::SimulateModelForm;

// A paper-like record of `days` at `rate_hz`, cached per (days, rate).
const Series& PaperRecord(double days, double rate_hz) {
  static std::map<std::pair<double, double>, Series> cache;
  auto it = cache.find({days, rate_hz});
  if (it != cache.end()) return it->second;
  SamplingOptions sampling;
  sampling.days = days;
  sampling.rate_hz = rate_hz;
  sampling.noise_x_arcsec = 2.0;
  sampling.noise_y_arcsec = 7.45;
  sampling.seed = 1;
  ModelFormOptions model;  // the paper's α, β; ωd = ωe
  model.t0_unix_s = sampling.start_unix_s;
  auto series = SimulateModelForm(sampling, model);
  if (!series.ok()) {
    std::cerr << "SimulateModelForm: " << series.error().message << "\n";
    std::abort();
  }
  return cache.emplace(std::make_pair(days, rate_hz), std::move(series).value()).first->second;
}

void FitBench(benchmark::State& state, Method method, double rate_hz) {
  const Series& window = PaperRecord(1.0, rate_hz);
  FitOptions options;
  options.method = method;
  for (auto _ : state) {
    auto fit = FitModel(window, window.t_s.front(), options);
    if (!fit.ok()) {
      state.SkipWithError(fit.error().message.c_str());
      break;
    }
    benchmark::DoNotOptimize(fit.value().omega_d_rad_s.value);
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()) *
                          static_cast<int64_t>(window.size()));
  state.counters["samples"] = static_cast<double>(window.size());
}

void BM_FitRefined24h_1Hz(benchmark::State& state) { FitBench(state, Method::kRefined, 1.0); }
void BM_FitRefined24h_10Hz(benchmark::State& state) { FitBench(state, Method::kRefined, 10.0); }
void BM_FitPaper24h_1Hz(benchmark::State& state) { FitBench(state, Method::kPaper, 1.0); }

// The whole procedure of `servodrift fit` minus the CSV: 3 days at
// `rate_hz`, warm-up day, fit day (refined), evaluation day, drift, Allan,
// verdict.
void CampaignBench(benchmark::State& state, double rate_hz) {
  const Series& record = PaperRecord(3.0, rate_hz);
  servodrift::core::CampaignOptions options;
  for (auto _ : state) {
    auto result = servodrift::core::RunCampaign(record, options);
    if (!result.ok()) {
      state.SkipWithError(result.error().message.c_str());
      break;
    }
    benchmark::DoNotOptimize(result.value().evaluation.inner.std_arcsec);
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()) *
                          static_cast<int64_t>(record.size()));
}

void BM_Campaign3d_10Hz(benchmark::State& state) { CampaignBench(state, 10.0); }
void BM_Campaign3d_1Hz(benchmark::State& state) { CampaignBench(state, 1.0); }

BENCHMARK(BM_FitRefined24h_1Hz)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_FitRefined24h_10Hz)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_FitPaper24h_1Hz)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Campaign3d_10Hz)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Campaign3d_1Hz)->Unit(benchmark::kMillisecond);

}  // namespace
