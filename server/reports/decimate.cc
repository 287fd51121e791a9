// Min/max decimation (see reports/decimate.h).
#include "reports/decimate.h"

#include <algorithm>
#include <cstddef>

namespace servodrift::server {

Decimated3 MinMaxDecimate(std::span<const double> t, std::span<const double> a,
                          std::span<const double> b, int max_points) {
  Decimated3 out;
  const std::size_t n = t.size();
  const std::size_t cap = static_cast<std::size_t>(std::max(2, max_points));
  if (n <= cap) {
    out.t.assign(t.begin(), t.end());
    out.a.assign(a.begin(), a.end());
    out.b.assign(b.begin(), b.end());
    return out;
  }
  const std::size_t buckets = cap / 2;
  const auto put = [&](double tt, double aa, double bb) {
    out.t.push_back(tt);
    out.a.push_back(aa);
    out.b.push_back(bb);
  };
  for (std::size_t k = 0; k < buckets; ++k) {
    const std::size_t lo = k * n / buckets, hi = (k + 1) * n / buckets;
    if (lo >= hi) continue;
    std::size_t amin = lo, amax = lo, bmin = lo, bmax = lo;
    for (std::size_t i = lo; i < hi; ++i) {
      if (a[i] < a[amin]) amin = i;
      if (a[i] > a[amax]) amax = i;
      if (b[i] < b[bmin]) bmin = i;
      if (b[i] > b[bmax]) bmax = i;
    }
    if (hi - lo == 1) {
      put(t[lo], a[lo], b[lo]);
      continue;
    }
    put(t[lo], a[std::min(amin, amax)], b[std::min(bmin, bmax)]);
    put(t[hi - 1], a[std::max(amin, amax)], b[std::max(bmin, bmax)]);
  }
  return out;
}

}  // namespace servodrift::server
