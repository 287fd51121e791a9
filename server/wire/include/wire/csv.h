// Sample CSV: the file format of `servodrift simulate` and `servodrift fit`
// (header `t,theta_x,theta_y`; t Unix seconds UTC, angles degrees).
#pragma once

#include <cstddef>
#include <cstdio>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "core/result.h"
#include "core/series.h"
#include "core/warnings.h"
#include "wire/sample.h"

namespace servodrift::server {

// Column positions of t, theta_x, theta_y found in a header line.
struct CsvColumns {
  int t = -1, theta_x = -1, theta_y = -1;
  int count = 0;         // number of columns in the header
  char delimiter = ',';  // field separator of the header and every row
  // Whether the t field may be an ISO-8601 date-time (ParseIsoTime) besides
  // a number of Unix seconds. Off for the wire protocols; on for files read
  // with ReadRecordCsv.
  bool iso_time = false;
};

// The header names read as t, theta_x and theta_y.
struct CsvColumnNames {
  std::string t = "t";
  std::string theta_x = "theta_x";
  std::string theta_y = "theta_y";
};

// Parses a header line (columns by name, extra columns ignored, surrounding
// spaces and a trailing CR tolerated). Error "bad_header" names what is
// missing.
core::Result<CsvColumns> ParseCsvHeader(std::string_view line);

// The same with other column names and a delimiter: ',', ';' or '\t', or 0
// to detect it from the header line (',' if it holds one, else ';' if it
// holds one, else tab if it holds one, else ',').
core::Result<CsvColumns> ParseCsvHeader(std::string_view line, const CsvColumnNames& names,
                                        char delimiter);

// Parses a column mapping "t=time,theta_x=inner,theta_y=outer" (any subset of
// the three keys; the others keep their names). Error "usage" for an unknown
// key, a missing '=' or an empty name.
core::Result<CsvColumnNames> ParseColumnMap(std::string_view spec);

// Parses one data line with std::from_chars. Returns an error message
// (without line number) or nullopt on success.
std::optional<std::string> ParseCsvSample(std::string_view line, const CsvColumns& cols,
                                          Sample& out);

// Parses an ISO-8601 / RFC 3339 date-time to Unix seconds:
// YYYY-MM-DDThh:mm:ss[.fraction][Z|±hh:mm|±hhmm] ('T' or one space between
// date and time; up to 9 fraction digits). Without a zone the time is UTC
// (a servo-table logger's clock is UTC; local time is not guessed). The
// value is the correctly rounded double of the exact decimal seconds, so
// "…T00:00:00.100000Z" reads as the same double as "1767225600.100000".
// Returns nullopt unless the whole field is such a date-time.
std::optional<double> ParseIsoTime(std::string_view field);

// Parses a whole CSV document. Blank lines are skipped; CRLF accepted.
// Errors: "empty_input", "bad_header", "bad_row" (message "line N: ..."),
// "unsorted" (timestamps must strictly increase; message names the line).
core::Result<core::Series> ParseSamplesCsv(std::string_view text);

// Reads a file ("-" for stdin) and parses it. Error "io" when unreadable.
core::Result<core::Series> ReadSamplesCsv(const std::string& path);

// ---- A record file as `servodrift fit` reads it: the input mistakes users
// make are named (an error with its line, or a warning), never guessed.

enum class AngleUnit { kDeg, kRad, kArcsec };

// "deg", "rad", "arcsec"; error "usage" otherwise.
core::Result<AngleUnit> ParseAngleUnit(std::string_view name);
const char* AngleUnitName(AngleUnit u);

struct RecordReadOptions {
  CsvColumnNames columns;
  char delimiter = 0;                      // 0: detected from the header line (ParseCsvHeader)
  AngleUnit angle_unit = AngleUnit::kDeg;  // unit of the file's angle columns
};

// A warning about the input (e.g. code "angle_unit"): the fit's own warning
// type, so that the input's and the fit's warnings form one list.
using InputWarning = core::Warning;

// A warning without times or value.
inline InputWarning MakeInputWarning(std::string code, std::string message) {
  InputWarning w;
  w.code = std::move(code);
  w.message = std::move(message);
  return w;
}

struct RecordRead {
  core::Series series;           // sorted by t, each t (to 1 µs) once; angles in degrees
  std::size_t rows = 0;          // data rows in the file
  std::size_t duplicates = 0;    // rows identical to an earlier one (dropped)
  std::size_t out_of_order = 0;  // rows whose t is before the previous row's
  char delimiter = ',';
  AngleUnit angle_unit = AngleUnit::kDeg;
  std::vector<InputWarning> warnings;
};

// Parses a record: the header (names and delimiter per `options`), rows in
// any order. t is Unix seconds or ISO-8601 (ParseIsoTime). Rows are sorted
// by t; rows with the same t to the microsecond (the service's sample key)
// and the same angles are kept once and counted, as the service stores them.
// Errors (messages name lines): those of ParseSamplesCsv except "unsorted",
// and
//   "timestamp_unit"  t is too large for Unix seconds: milliseconds
//                     (1e11 ≤ t < 1e14, e.g. 1.7e12), microseconds
//                     (< 1e17) or nanoseconds since the epoch; the message
//                     names the unit and the fix;
//   "conflicting_duplicate"  two rows at the same t (to 1 µs) with different
//                     angles; the message names both lines.
// Warnings: "angle_unit" when the angles are read as degrees but look like
// radians (LooksLikeRadians).
core::Result<RecordRead> ParseRecordCsv(std::string_view text, const RecordReadOptions& options);

// Reads a file ("-" for stdin) with ParseRecordCsv. Error "io" when unreadable.
core::Result<RecordRead> ReadRecordCsv(const std::string& path, const RecordReadOptions& options);

// The radian heuristic, on a record read as degrees. A servo test's angles
// in radians read as degrees show three signs, all required:
//   1. every |θx|, |θy| ≤ π (a radian angle lies in [−π, π]);
//   2. day-scale variation: the peak-to-peak range of each axis over the
//      record is ≤ 0.35 (a cone of up to 10° — the paper's is 2° — spans
//      0.35 rad; in degrees it would span up to 20);
//   3. noise: the white noise of the quieter axis, read as degrees, is below
//      0.1″ (rms of the second differences of evenly spaced samples — both
//      intervals within 1.5× the median — divided by √6, the second
//      difference of white noise σ having std σ√6; the servo motion adds
//      ≤ 1e-8° per sample at 1 Hz). Encoders of servo tables show
//      arcseconds (the paper's residuals: 2.01″ / 7.45″), 57.3× smaller when
//      radians are read as degrees.
// Needs at least 100 evenly spaced triplets. A warning, never a conversion.
// Returns the signs' values when all three hold.
struct RadianSigns {
  double max_abs = 0;                             // largest |angle|, as read
  double range_x = 0, range_y = 0;                // peak-to-peak, as read
  double noise_x_arcsec = 0, noise_y_arcsec = 0;  // white noise, as read ×3600
};
std::optional<RadianSigns> LooksLikeRadians(const core::Series& s);

// The "angle_unit" warning when a record read as degrees LooksLikeRadians:
// the signs' values, then `remedy` (what the reader should do, e.g. "pass
// --angle-unit rad"). nullopt when the record does not look like radians.
std::optional<InputWarning> RadiansWarning(const core::Series& s, std::string_view remedy);

// Writes a series as CSV: the header `t,theta_x,theta_y`, then one row per
// sample in fixed notation, t with 6 decimals (1 µs) and angles with 9
// decimals (1e-9° = 3.6 µ″), each correctly rounded (the text of
// std::to_chars(fixed)); so Parse(Format(s)) is within half a unit of the
// last digit of s, and Format(Parse(Format(s))) == Format(s).
// Non-finite values are written as to_chars does ("nan", "inf"), which the
// parser rejects: format only validated series.
std::string FormatSamplesCsv(const core::Series& s);

// The same text written to `f` in 1 MiB blocks (no whole-file buffer) and
// flushed. Returns an error message (strerror) or nullopt.
std::optional<std::string> WriteSamplesCsv(const core::Series& s, std::FILE* f);

}  // namespace servodrift::server
