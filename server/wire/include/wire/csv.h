// Sample CSV: the file format of `servodrift simulate` and `servodrift fit`
// (header `t,theta_x,theta_y`; t Unix seconds UTC, angles degrees).
#pragma once

#include <cstdio>
#include <optional>
#include <string>
#include <string_view>

#include "core/result.h"
#include "core/series.h"
#include "wire/sample.h"

namespace servodrift::server {

// Column positions of t, theta_x, theta_y found in a header line.
struct CsvColumns {
  int t = -1, theta_x = -1, theta_y = -1;
  int count = 0;  // number of columns in the header
};

// Parses a header line (columns by name, extra columns ignored, surrounding
// spaces and a trailing CR tolerated). Error "bad_header" names what is
// missing.
core::Result<CsvColumns> ParseCsvHeader(std::string_view line);

// Parses one data line with std::from_chars. Returns an error message
// (without line number) or nullopt on success.
std::optional<std::string> ParseCsvSample(std::string_view line, const CsvColumns& cols,
                                          Sample& out);

// Parses a whole CSV document. Blank lines are skipped; CRLF accepted.
// Errors: "empty_input", "bad_header", "bad_row" (message "line N: ..."),
// "unsorted" (timestamps must strictly increase; message names the line).
core::Result<core::Series> ParseSamplesCsv(std::string_view text);

// Reads a file ("-" for stdin) and parses it. Error "io" when unreadable.
core::Result<core::Series> ReadSamplesCsv(const std::string& path);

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
