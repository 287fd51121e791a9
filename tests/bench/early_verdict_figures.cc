// The early-verdict figures (core/early_verdict.h, core/METHOD.md §10) on
// held-out simulated campaigns: for failing gyros the median and 90th
// percentile of the time to "stop recommended" (hours into the evaluation
// window), for passing gyros the false-alarm rate (stop recommended at any
// checkpoint although the final std passes), with its 95 % Wilson interval,
// for each threshold; plus the borderline gyros (final std 0.9–1.1× limit).
//
//   build/release/tests/bench/servodrift_early_verdict_figures [campaigns_per_group] [step_h]
//
// Seeds 95001… (passing), 96001… (failing), 97001… (borderline): not used
// while developing the method. 60 s samples (0.1 Hz simulated, decimated).
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <string>
#include <vector>

#include "support/early_campaigns.h"

namespace {

using servodrift::testing::CalledAt;
using servodrift::testing::EarlyCampaignOptions;
using servodrift::testing::EarlyGyro;
using servodrift::testing::EarlyOutcome;
using servodrift::testing::RunEarlyCampaign;
using servodrift::testing::WilsonUpper;

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return -1;
  std::sort(v.begin(), v.end());
  const auto i = static_cast<std::size_t>(q * static_cast<double>(v.size() - 1) + 0.5);
  return v[std::min(i, v.size() - 1)];
}

}  // namespace

int main(int argc, char** argv) {
  const int per_group = argc > 1 ? std::atoi(argv[1]) : 60;
  const double step_h = argc > 2 ? std::atof(argv[2]) : 1.0;
  const double thresholds[] = {0.9, 0.95, 0.99, 0.999};
  std::printf("campaigns per group %d, checkpoints every %.2f h of a 24 h evaluation window\n",
              per_group, step_h);
  std::printf("%-9s %-10s %5s %6s %8s %8s %8s %10s %10s\n", "threshold", "group", "n", "called",
              "median_h", "p90_h", "rate", "wilson_lo", "wilson_hi");
  EarlyCampaignOptions o;
  o.step_h = step_h;
  std::mt19937_64 rng(20261222);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<EarlyOutcome> outcomes[3];
  int intervals[3] = {0, 0, 0}, covered[3] = {0, 0, 0};
  for (int gi = 0; gi < 3; ++gi) {
    for (int i = 0; i < per_group; ++i) {
      EarlyGyro g;
      g.seed = static_cast<std::uint64_t>(95001 + 1000 * gi + i);
      g.arw_arcsec_per_sqrt_h = 0.5 * u(rng);
      g.white_y_arcsec = 2 + 3 * u(rng);
      if (gi == 0) {
        g.white_x_arcsec = 2 + 3 * u(rng);
      } else if (gi == 1) {
        g.white_x_arcsec = o.limit_arcsec * (1.2 + 0.8 * u(rng));
      } else {
        g.white_x_arcsec = o.limit_arcsec * (0.9 + 0.2 * u(rng));
      }
      EarlyOutcome r = RunEarlyCampaign(g, o);
      if (!r.ok) {
        std::printf("seed %llu: the fit failed\n", static_cast<unsigned long long>(g.seed));
        continue;
      }
      intervals[gi] += r.intervals;
      covered[gi] += r.intervals_covered;
      outcomes[gi].push_back(std::move(r));
    }
  }
  const char* names[3] = {"passing", "failing", "borderline"};
  for (double thr : thresholds) {
    for (int gi = 0; gi < 3; ++gi) {
      int n = 0, called = 0;
      std::vector<double> h;
      for (const EarlyOutcome& r : outcomes[gi]) {
        // Each gyro is scored against its own final std: a "passing" or
        // "failing" draw that ended on the other side is left out of its
        // group; a borderline gyro counts when it was called wrongly.
        if (gi == 0 && r.truly_fails) continue;
        if (gi == 1 && !r.truly_fails) continue;
        ++n;
        const auto c = CalledAt(r, thr, o.verdict.min_fraction);
        if (gi == 2) {
          if (c && !r.truly_fails) ++called;
          continue;
        }
        if (c) {
          ++called;
          h.push_back(*c);
        }
      }
      const double rate = n ? static_cast<double>(called) / n : 0;
      const double lo = 1 - WilsonUpper(n - called, n);
      const double hi = WilsonUpper(called, n);
      std::printf("%-9.3f %-10s %5d %6d %8.1f %8.1f %8.3f %10.3f %10.3f   PI coverage %.3f\n", thr,
                  names[gi], n, called, Percentile(h, 0.5), Percentile(h, 0.9), rate, lo, hi,
                  intervals[gi] ? static_cast<double>(covered[gi]) / intervals[gi] : 0.0);
    }
  }
  std::printf(
      "passing/failing: rate = share called (stop recommended at any checkpoint); "
      "borderline: rate = share wrongly called (final std within the limit)\n");
  return 0;
}
