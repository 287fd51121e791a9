// Benchmark of the sample CSV parser (`servodrift fit` on a
// 3-day 10 Hz CSV, 2.6 M rows, ≤ 1.5 s end to end). The CSV is generated and
// held in memory once, outside the timing loop; items are rows.
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <iostream>
#include <string>

#include "core/series.h"
#include "core/simulator.h"
#include "wire/csv.h"

namespace {

// 3 days at 10 Hz of the paper's model form with 2″ / 7.45″ noise, as CSV.
const std::string& ThreeDayCsv() {
  static const std::string text = [] {
    servodrift::core::SamplingOptions sampling;
    sampling.days = 3.0;
    sampling.rate_hz = 10.0;
    sampling.noise_x_arcsec = 2.0;
    sampling.noise_y_arcsec = 7.45;
    sampling.seed = 1;
    servodrift::core::ModelFormOptions model;
    model.t0_unix_s = sampling.start_unix_s;
    auto series = servodrift::core::SimulateModelForm(sampling, model);
    if (!series.ok()) {
      std::cerr << "SimulateModelForm: " << series.error().message << "\n";
      std::abort();
    }
    return servodrift::server::FormatSamplesCsv(series.value());
  }();
  return text;
}

void BM_ParseSamplesCsv3d_10Hz(benchmark::State& state) {
  const std::string& text = ThreeDayCsv();
  std::size_t rows = 0;
  for (auto _ : state) {
    auto series = servodrift::server::ParseSamplesCsv(text);
    if (!series.ok()) {
      state.SkipWithError(series.error().message.c_str());
      break;
    }
    rows = series.value().size();
    benchmark::DoNotOptimize(series.value().t_s.data());
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()) * static_cast<int64_t>(rows));
  state.SetBytesProcessed(static_cast<int64_t>(state.iterations()) *
                          static_cast<int64_t>(text.size()));
  state.counters["rows"] = static_cast<double>(rows);
}

BENCHMARK(BM_ParseSamplesCsv3d_10Hz)->Unit(benchmark::kMillisecond);

}  // namespace
