// libFuzzer target: the HTTP application/x-ndjson body parser
// (ParseNdjsonBody, ingest_protocol.h). Besides memory and UB errors it
// checks that every non-blank line is exactly one sample or one reject, in
// line order; that samples are finite; and that each sample, written as a
// TCP data line with the shortest round-trip text, parses back to the same
// doubles (nlohmann's number parser and std::from_chars agree).
#include <charconv>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "fuzz_check.h"
#include "wire/ingest_protocol.h"

namespace servodrift::fuzz {
namespace {

void AppendShortest(std::string& out, double v) {
  char buf[64];
  auto r = std::to_chars(buf, buf + sizeof buf, v);
  FUZZ_CHECK(r.ec == std::errc());
  out.append(buf, r.ptr);
}

void Check(std::string_view text, const server::ParsedBody& b) {
  FUZZ_CHECK(b.samples.size() == b.lines.size());
  std::size_t total_lines = 0, nonblank = 0;
  ForEachRawLine(text, [&](std::size_t no, std::string_view line) {
    total_lines = no;
    if (!BlankLine(line)) ++nonblank;
  });
  FUZZ_CHECK(b.samples.size() + b.rejects.size() == nonblank);
  for (std::size_t i = 0; i < b.rejects.size(); ++i) {
    FUZZ_CHECK(b.rejects[i].line >= 1 && b.rejects[i].line <= total_lines);
    FUZZ_CHECK(!b.rejects[i].error.empty());
    if (i > 0) FUZZ_CHECK(b.rejects[i].line > b.rejects[i - 1].line);
  }
  std::size_t j = 0;
  for (std::size_t i = 0; i < b.lines.size(); ++i) {
    FUZZ_CHECK(b.lines[i] >= 1 && b.lines[i] <= total_lines);
    if (i > 0) FUZZ_CHECK(b.lines[i] > b.lines[i - 1]);
    while (j < b.rejects.size() && b.rejects[j].line < b.lines[i]) ++j;
    FUZZ_CHECK(j == b.rejects.size() || b.rejects[j].line != b.lines[i]);

    const server::Sample& s = b.samples[i];
    FUZZ_CHECK(Finite(s));
    std::string line;
    AppendShortest(line, s.t_s);
    line += ',';
    AppendShortest(line, s.theta_x_deg);
    line += ',';
    AppendShortest(line, s.theta_y_deg);
    server::Sample back;
    FUZZ_CHECK(server::ParseSampleLine(line, back).kind == server::LineKind::kSample);
    FUZZ_CHECK(back.t_s == s.t_s && back.theta_x_deg == s.theta_x_deg &&
               back.theta_y_deg == s.theta_y_deg);
  }
}

}  // namespace
}  // namespace servodrift::fuzz

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  servodrift::fuzz::Check(text, servodrift::server::ParseNdjsonBody(text));
  return 0;
}
