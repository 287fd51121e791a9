// libFuzzer target: the TCP line protocol (ingest_protocol.h). The input is
// read as a connection's lines: each goes to ParseHello (line 1, and the
// whole input as one hello), ParseSampleLine (lines 2…) and
// ParseServerMessage (every line). Besides memory and UB errors it checks:
//   - an accepted hello has a token and exactly one of run (> 0) or
//     table + gyro, and FormatHello writes one line that parses back to the
//     same fields;
//   - a sample line's values are finite, and ParseSampleLine agrees with
//     ParseCsvBody on the same line under a `t,theta_x,theta_y` header
//     (same samples, same error text);
//   - a parsed server message, formatted again with its Format* function,
//     parses back to the same fields (a hello answer's gaps included).
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "fuzz_check.h"
#include "wire/ingest_protocol.h"

namespace servodrift::fuzz {
namespace {

using server::LineKind;
using server::ServerMessage;

void CheckHello(std::string_view line) {
  const auto hello = server::ParseHello(line);
  if (!hello.ok()) {
    FUZZ_CHECK(hello.error().name() == "bad_hello" && !hello.error().message.empty());
    return;
  }
  FUZZ_CHECK(line.size() <= server::kMaxHelloBytes);
  FUZZ_CHECK(!hello->token.empty());
  if (hello->run) {
    FUZZ_CHECK(*hello->run > 0 && hello->table.empty() && hello->gyro.empty());
  } else {
    FUZZ_CHECK(!hello->table.empty() && !hello->gyro.empty());
  }
  const std::string formatted = server::FormatHello(*hello);
  FUZZ_CHECK(formatted.find('\n') == std::string::npos);
  const auto again = server::ParseHello(formatted);
  FUZZ_CHECK(again.ok());
  FUZZ_CHECK(again->run == hello->run && again->table == hello->table &&
             again->gyro == hello->gyro && again->token == hello->token &&
             again->gaps == hello->gaps);
}

void CheckSampleLine(std::string_view line) {
  server::Sample s;
  const server::ParsedLine parsed = server::ParseSampleLine(line, s);
  // The same line as the one data row of an HTTP CSV body.
  const auto body = server::ParseCsvBody("t,theta_x,theta_y\n" + std::string(line));
  switch (parsed.kind) {
    case LineKind::kSample:
      FUZZ_CHECK(Finite(s));
      FUZZ_CHECK(line.size() <= server::kMaxSampleLineBytes);
      FUZZ_CHECK(body.rejects.empty() && body.samples.size() == 1);
      FUZZ_CHECK(body.samples[0].t_s == s.t_s && body.samples[0].theta_x_deg == s.theta_x_deg &&
                 body.samples[0].theta_y_deg == s.theta_y_deg);
      break;
    case LineKind::kSkip:
      FUZZ_CHECK(body.samples.empty());
      break;
    case LineKind::kError:
      FUZZ_CHECK(!parsed.error.empty());
      if (line.size() <= server::kMaxSampleLineBytes) {
        FUZZ_CHECK(body.samples.empty() && body.rejects.size() == 1);
        FUZZ_CHECK(body.rejects[0].line == 2 && body.rejects[0].error == parsed.error);
      }
      break;
  }
}

bool SameGaps(const std::optional<server::HelloGaps>& a,
              const std::optional<server::HelloGaps>& b) {
  if (a.has_value() != b.has_value()) return false;
  if (!a) return true;
  // gaps_through is sent only with gaps_complete false.
  return a->first_t == b->first_t && a->gaps == b->gaps && a->complete == b->complete &&
         (a->complete || a->through_t == b->through_t);
}

bool SameMessage(const ServerMessage& a, const ServerMessage& b) {
  return a.kind == b.kind && a.run == b.run && a.t == b.t && a.count == b.count &&
         a.lines == b.lines && a.line == b.line && a.error == b.error &&
         SameGaps(a.hello_gaps, b.hello_gaps);
}

void CheckServerMessage(std::string_view line) {
  const auto m = server::ParseServerMessage(line);
  if (!m.ok()) {
    FUZZ_CHECK(m.error().name() == "bad_message");
    return;
  }
  if (m->t) FUZZ_CHECK(std::isfinite(*m->t));
  std::string formatted;
  switch (m->kind) {
    case ServerMessage::Kind::kHelloOk:
      formatted = server::FormatHelloOk(m->run, m->t, m->hello_gaps ? &*m->hello_gaps : nullptr);
      break;
    case ServerMessage::Kind::kHelloRefused:
      formatted = server::FormatHelloRefused(m->error);
      break;
    case ServerMessage::Kind::kLineError:
      formatted = server::FormatLineError(m->error, m->line);
      break;
    case ServerMessage::Kind::kAck:
      formatted = server::FormatAck(m->t, m->count, m->lines);
      break;
    case ServerMessage::Kind::kBusy:
      formatted = server::FormatBusy(m->error, m->retry_ms.value_or(0));
      break;
  }
  FUZZ_CHECK(formatted.find('\n') == std::string::npos);
  const auto again = server::ParseServerMessage(formatted);
  FUZZ_CHECK(again.ok());
  FUZZ_CHECK(SameMessage(*again, *m));
}

}  // namespace
}  // namespace servodrift::fuzz

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  namespace fuzz = servodrift::fuzz;
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  fuzz::CheckHello(text);
  fuzz::ForEachRawLine(text, [](std::size_t line_no, std::string_view line) {
    if (line_no == 1) {
      fuzz::CheckHello(line);
    } else {
      fuzz::CheckSampleLine(line);
    }
    fuzz::CheckServerMessage(line);
  });
  return 0;
}
