// Benchmark of the Allan analysis (core/METHOD.md §7) on the record length
// the campaign analyses: days 2–3 of a 3-day record at 10 Hz (1.728 M rate
// samples) and at 1 Hz, white angle noise plus angle random walk, generated
// once outside the timing loop. RunCampaign calls it four times per fit (two
// axes, drift rate and residual rate).
#include <benchmark/benchmark.h>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <map>
#include <random>
#include <vector>

#include "core/allan.h"

namespace {

// Rate (°/h) of a gyro with 2″ white angle noise and 0.01 °/√h ARW.
const std::vector<double>& Rate(double rate_hz) {
  static std::map<double, std::vector<double>> cache;
  auto it = cache.find(rate_hz);
  if (it != cache.end()) return it->second;
  const double tau0_h = 1.0 / rate_hz / 3600.0;
  const auto n = static_cast<std::size_t>(2 * 86400 * rate_hz);
  std::mt19937_64 rng(7);
  std::normal_distribution<double> g(0.0, 1.0);
  std::vector<double> y(n);
  double prev = 2.0 / 3600.0 * g(rng);
  for (double& v : y) {
    const double next = 2.0 / 3600.0 * g(rng);
    v = (next - prev) / tau0_h + 0.01 / std::sqrt(tau0_h) * g(rng);
    prev = next;
  }
  return cache.emplace(rate_hz, std::move(y)).first->second;
}

void AllanBench(benchmark::State& state, double rate_hz) {
  const std::vector<double>& y = Rate(rate_hz);
  for (auto _ : state) {
    auto r = servodrift::core::OverlappingAllan(y, 1.0 / rate_hz);
    if (!r.ok()) {
      state.SkipWithError(r.error().message.c_str());
      break;
    }
    benchmark::DoNotOptimize(r.value().points.back().adev_deg_per_h);
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()) *
                          static_cast<int64_t>(y.size()));
}

void BM_Allan2d_10Hz(benchmark::State& state) { AllanBench(state, 10.0); }
void BM_Allan2d_1Hz(benchmark::State& state) { AllanBench(state, 1.0); }

BENCHMARK(BM_Allan2d_10Hz)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Allan2d_1Hz)->Unit(benchmark::kMillisecond);

}  // namespace
