// The coverage of the random-effects mean's interval (core/METHOD.md §8.3)
// and of its variants on the same simulated gyros: a table, not a timing.
// The simulation is that of tests/core/history_test.cc (Simulate: k
// campaigns, s_i ~ U[0.004, 0.012], u_i ~ N(0, τ²)); the first row is
// core::EstimateRepeatability's interval, the others are recomputed here.
//   servodrift_history_mean_coverage [SEED [GYROS [K [TAU]]]]
// defaults: 20261218 600 12 0.02 (the draws of RecoversTurnOnSpreadOverManySeeds).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include "beta_distribution.h"
#include "core/history.h"

namespace {

using servodrift::core::CampaignEstimate;

constexpr double kDay = 86400;
constexpr double kMu = 0.05;

std::vector<CampaignEstimate> Simulate(int k, double tau, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> se(0.004, 0.012);
  std::uniform_real_distribution<double> when(0.0, 720.0);
  std::normal_distribution<double> z(0.0, 1.0);
  std::vector<CampaignEstimate> c;
  for (int i = 0; i < k; ++i) {
    CampaignEstimate e;
    e.time_s = 1.7e9 + when(rng) * kDay;
    e.se = se(rng);
    const double u = tau * z(rng);
    e.value = kMu + u + e.se * z(rng);
    c.push_back(e);
  }
  return c;
}

// The weighted mean at τ², Σw and Q(τ²).
struct Weighted {
  double mu = 0, sum_w = 0, q = 0;
};
Weighted At(const std::vector<CampaignEstimate>& c, double tau2) {
  Weighted r;
  double swy = 0;
  for (const auto& e : c) {
    const double w = 1 / (e.se * e.se + tau2);
    r.sum_w += w;
    swy += w * e.value;
  }
  r.mu = swy / r.sum_w;
  for (const auto& e : c) r.q += (e.value - r.mu) * (e.value - r.mu) / (e.se * e.se + tau2);
  return r;
}

// DerSimonian–Laird τ² (the moment estimate from Q(0)).
double DerSimonianLaird(const std::vector<CampaignEstimate>& c) {
  const Weighted fe = At(c, 0);
  double sw = 0, sw2 = 0;
  for (const auto& e : c) {
    const double w = 1 / (e.se * e.se);
    sw += w;
    sw2 += w * w;
  }
  return std::max(0.0, (fe.q - static_cast<double>(c.size() - 1)) / (sw - sw2 / sw));
}

// REML τ² by the fixed-point iteration (Viechtbauer 2005), from DL.
double Reml(const std::vector<CampaignEstimate>& c) {
  double t = DerSimonianLaird(c);
  for (int it = 0; it < 1000; ++it) {
    const Weighted f = At(c, t);
    double num = 0, den = 0;
    for (const auto& e : c) {
      const double w = 1 / (e.se * e.se + t);
      num += w * w * ((e.value - f.mu) * (e.value - f.mu) - e.se * e.se);
      den += w * w;
    }
    const double next = std::max(0.0, num / den + 1 / f.sum_w);
    const bool done = std::abs(next - t) <= 1e-14 * std::max(1e-30, t);
    t = next;
    if (done) break;
  }
  return t;
}

}  // namespace

int main(int argc, char** argv) {
  const std::uint64_t seed = argc > 1 ? std::stoull(argv[1]) : 20261218;
  const int gyros = argc > 2 ? std::stoi(argv[2]) : 600;
  const int k = argc > 3 ? std::stoi(argv[3]) : 12;
  const double tau = argc > 4 ? std::stod(argv[4]) : 0.02;
  if (gyros < 1 || k < 3 || !(tau >= 0)) {
    std::fprintf(stderr, "usage: %s [SEED [GYROS>=1 [K>=3 [TAU>=0]]]]\n", argv[0]);
    return 2;
  }
  const char* names[] = {
      "PM, HKSJ max(1,q) (core)", "PM, HKSJ untruncated", "PM, normal z",
      "DL, HKSJ untruncated",     "DL, HKSJ max(1,q)",    "REML, HKSJ untruncated",
      "REML, HKSJ max(1,q)"};
  constexpr int kVariants = 7;
  int covered[kVariants] = {};
  double width[kVariants] = {};
  std::mt19937_64 rng(seed);
  const double tq = servodrift::core::internal::StudentTQuantile(0.975, k - 1);
  for (int g = 0; g < gyros; ++g) {
    const auto c = Simulate(k, tau, rng);
    const auto add = [&](int v, double mu, double half) {
      covered[v] += std::abs(mu - kMu) <= half;
      width[v] += 2 * half;
    };
    auto r = servodrift::core::EstimateRepeatability(c, 0.05);
    if (!r) return 1;
    add(0, r->mean, 0.5 * (r->mean_ci_high - r->mean_ci_low));
    const Weighted pm = At(c, r->tau2);
    add(1, pm.mu, tq * std::sqrt(pm.q / (k - 1) / pm.sum_w));
    add(2, r->mean, 1.959963984540054 * r->mean_se);
    const double other[] = {DerSimonianLaird(c), Reml(c)};
    for (int j = 0; j < 2; ++j) {
      const Weighted w = At(c, other[j]);
      const double q = w.q / (k - 1);
      add(3 + 2 * j, w.mu, tq * std::sqrt(q / w.sum_w));
      add(4 + 2 * j, w.mu, tq * std::sqrt(std::max(1.0, q) / w.sum_w));
    }
  }
  std::printf("seed %llu, %d gyros, k = %d, tau = %g: coverage of the 95 %% interval\n",
              static_cast<unsigned long long>(seed), gyros, k, tau);
  for (int v = 0; v < kVariants; ++v) {
    std::printf("  %-26s %6.2f %%  mean width %.5f\n", names[v], 100.0 * covered[v] / gyros,
                width[v] / gyros);
  }
  return 0;
}
