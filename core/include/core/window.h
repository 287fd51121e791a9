// Window selection and coverage (core/METHOD.md §2: real records have gaps and
// jitter; a fit window must report its coverage).
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include "core/result.h"
#include "core/series.h"

namespace servodrift::core {

// A gap: a sample interval longer than kGapFactor × the nominal interval.
struct Gap {
  double from_s = 0;  // time of the last sample before the gap (Unix s)
  double to_s = 0;    // time of the first sample after it (Unix s)
};

// What a window of a record holds.
struct WindowInfo {
  double from_s = 0;               // requested start (Unix s, inclusive)
  double to_s = 0;                 // requested end (Unix s, exclusive)
  std::size_t begin = 0, end = 0;  // index range [begin, end) into the series
  std::size_t samples = 0;
  double nominal_interval_s = 0;  // median sample interval of the whole record
  // samples / expected samples, expected = (to − from) / nominal interval;
  // clamped to [0, 1].
  double coverage = 0;
  std::vector<Gap> gaps;  // gaps inside the window (and at its edges)
  double longest_gap_s = 0;
};

inline constexpr double kGapFactor = 3.0;

// Checks the Series invariants: equal lengths, finite values, strictly
// increasing t. Returns an Error naming the first offending index.
Result<bool> ValidateSeries(const Series& s);

// Median interval between consecutive samples; 0 for fewer than 2 samples.
double NominalInterval(const Series& s);

// Describes [from_s, to_s) of a validated series. nominal_interval_s may be
// passed in (> 0) to use the whole record's rate; otherwise it is computed
// from the series.
WindowInfo DescribeWindow(const Series& s, double from_s, double to_s,
                          double nominal_interval_s = 0);

// Copies the samples of a window into a new series.
Series Slice(const Series& s, const WindowInfo& w);

}  // namespace servodrift::core
