// Min/max decimation of a three-column series (time and two axes) for plots:
// the stored residual series of a fit, the report figures and the samples
// the API lists. Pure; thread-safe.
#pragma once

#include <span>
#include <vector>

namespace servodrift::server {

// Min/max decimation of (t, a, b) to at most max_points points: buckets of
// consecutive samples, each giving its first and last time with per axis the
// bucket's min and max in the order they occur (spikes survive).
struct Decimated3 {
  std::vector<double> t, a, b;
};
Decimated3 MinMaxDecimate(std::span<const double> t, std::span<const double> a,
                          std::span<const double> b, int max_points);

}  // namespace servodrift::server
