// libFuzzer target: the sample CSV file parser (ParseSamplesCsv, csv.h) and
// the HTTP text/csv body parser (ParseCsvBody, ingest_protocol.h) on the same
// input. Besides memory and UB errors it checks:
//   - a parsed series is well formed (equal lengths, t strictly increasing,
//     all finite), FormatSamplesCsv writes exactly std::to_chars(fixed) text,
//     and Format(Parse(Format(s))) == Format(s);
//   - ParseCsvBody accounts for every non-blank line exactly once, in order;
//   - the two parsers agree: the file parser accepts the input iff the body
//     parser rejects nothing and finds a strictly increasing, non-empty series,
//     and then both hold the same samples.
#include <charconv>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "fuzz_check.h"
#include "wire/csv.h"
#include "wire/ingest_protocol.h"

namespace servodrift::fuzz {
namespace {

void AppendFixed(std::string& out, double v, int decimals) {
  char buf[400];
  auto r = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::fixed, decimals);
  FUZZ_CHECK(r.ec == std::errc());
  out.append(buf, r.ptr);
}

void CheckSeries(const core::Series& s) {
  FUZZ_CHECK(!s.empty());
  FUZZ_CHECK(s.theta_x_deg.size() == s.size() && s.theta_y_deg.size() == s.size());
  for (std::size_t i = 0; i < s.size(); ++i) {
    FUZZ_CHECK(std::isfinite(s.t_s[i]) && std::isfinite(s.theta_x_deg[i]) &&
               std::isfinite(s.theta_y_deg[i]));
    if (i > 0) FUZZ_CHECK(s.t_s[i] > s.t_s[i - 1]);
  }
  // The writer's fast fixed-point path must equal std::to_chars(fixed).
  std::string expected = "t,theta_x,theta_y\n";
  for (std::size_t i = 0; i < s.size(); ++i) {
    AppendFixed(expected, s.t_s[i], 6);
    expected += ',';
    AppendFixed(expected, s.theta_x_deg[i], 9);
    expected += ',';
    AppendFixed(expected, s.theta_y_deg[i], 9);
    expected += '\n';
  }
  const std::string text = server::FormatSamplesCsv(s);
  FUZZ_CHECK(text == expected);
  // Rounding t to 1 µs may merge neighbours: then the re-parse must say so.
  auto again = server::ParseSamplesCsv(text);
  if (!again.ok()) {
    FUZZ_CHECK(again.error().name() == "unsorted");
    return;
  }
  FUZZ_CHECK(again->size() == s.size());
  FUZZ_CHECK(server::FormatSamplesCsv(*again) == text);
}

void CheckBody(std::string_view text, const server::ParsedBody& b) {
  FUZZ_CHECK(b.samples.size() == b.lines.size());
  std::size_t total_lines = 0, nonblank = 0, first_nonblank = 0;
  std::string_view header;
  ForEachRawLine(text, [&](std::size_t no, std::string_view line) {
    total_lines = no;
    if (BlankLine(line)) return;
    if (nonblank++ == 0) {
      first_nonblank = no;
      header = line;
    }
  });
  for (std::size_t i = 0; i < b.lines.size(); ++i) {
    FUZZ_CHECK(b.lines[i] > first_nonblank && b.lines[i] <= total_lines);
    if (i > 0) FUZZ_CHECK(b.lines[i] > b.lines[i - 1]);
    FUZZ_CHECK(Finite(b.samples[i]));
  }
  for (std::size_t i = 0; i < b.rejects.size(); ++i) {
    FUZZ_CHECK(b.rejects[i].line >= first_nonblank && b.rejects[i].line <= total_lines);
    FUZZ_CHECK(!b.rejects[i].error.empty());
    if (i > 0) FUZZ_CHECK(b.rejects[i].line > b.rejects[i - 1].line);
  }
  if (nonblank == 0) {
    FUZZ_CHECK(b.samples.empty() && b.rejects.empty());
    return;
  }
  // The first non-blank line is the header: refused, it is the only reject.
  const bool header_refused = !b.rejects.empty() && b.rejects[0].line == first_nonblank;
  FUZZ_CHECK(header_refused == !server::ParseCsvHeader(header).ok());
  if (header_refused) {
    FUZZ_CHECK(b.rejects.size() == 1 && b.samples.empty());
    return;
  }
  // Every other non-blank line is a sample or a reject, never both.
  FUZZ_CHECK(b.samples.size() + b.rejects.size() == nonblank - 1);
  std::size_t i = 0, j = 0;
  while (i < b.lines.size() && j < b.rejects.size()) {
    FUZZ_CHECK(b.lines[i] != b.rejects[j].line);
    if (b.lines[i] < b.rejects[j].line) {
      ++i;
    } else {
      ++j;
    }
  }
}

// The file parser and the body parser read the same format.
void CheckAgreement(const core::Result<core::Series>& file, const server::ParsedBody& body) {
  bool body_series = body.rejects.empty() && !body.samples.empty();
  for (std::size_t i = 1; body_series && i < body.samples.size(); ++i) {
    body_series = body.samples[i].t_s > body.samples[i - 1].t_s;
  }
  FUZZ_CHECK(file.ok() == body_series);
  if (!file.ok()) return;
  FUZZ_CHECK(file->size() == body.samples.size());
  for (std::size_t i = 0; i < file->size(); ++i) {
    FUZZ_CHECK(file->t_s[i] == body.samples[i].t_s);
    FUZZ_CHECK(file->theta_x_deg[i] == body.samples[i].theta_x_deg);
    FUZZ_CHECK(file->theta_y_deg[i] == body.samples[i].theta_y_deg);
  }
}

}  // namespace
}  // namespace servodrift::fuzz

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  namespace server = servodrift::server;
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  const auto file = server::ParseSamplesCsv(text);
  if (file.ok()) servodrift::fuzz::CheckSeries(*file);
  const auto body = server::ParseCsvBody(text);
  servodrift::fuzz::CheckBody(text, body);
  servodrift::fuzz::CheckAgreement(file, body);
  return 0;
}
