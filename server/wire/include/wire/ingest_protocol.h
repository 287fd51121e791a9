// The two ingest wire formats as pure functions on text, shared
// by the servers (HTTP POST …/samples, the TCP listener), the `servodrift
// feed` client and the fuzz targets. No I/O here.
//
// TCP line protocol (one message per line, LF or CRLF; lines are numbered
// from 1 per connection, the hello being line 1):
//   client → server  line 1: hello, a JSON object, either
//                      {"run": ID, "token": "..."}               a run's token
//                      {"table": NAME, "gyro": SERIAL, "token": "..."}
//                                         the table's token; opens or resumes
//                                         that table's active run of the gyro
//                    either may add "gaps": true to learn the run's holes in
//                    the answer (servers that predate it ignore the key)
//                    then one sample per line `t,theta_x,theta_y` (Unix
//                    seconds UTC, degrees). A header line
//                    `t,theta_x,theta_y` and blank lines are skipped.
//   server → client  {"ok":true,"run":ID,"last_t":T|null}   hello accepted
//                    {"ok":true,"run":ID,"last_t":T|null,"first_t":F|null,
//                     "gaps":[[A,B],...],"gaps_complete":true|false
//                     [,"gaps_through":C]}
//                      hello accepted, answering "gaps": true: F and T the
//                      oldest and newest stored t; each [A, B] a hole, A the
//                      last held t before it and B the first held t after it
//                      (both held; nothing in the open interval (A, B) is),
//                      in time order: consecutive stored samples more than
//                      1.5 × the run's typical interval apart (storage
//                      StoreReader::ListGaps). At most kMaxHelloGaps holes:
//                      beyond them gaps_complete is false and gaps_through C
//                      says how far the listing is exact — the client must
//                      treat every t > C as not held (a client that gets
//                      false without C: every t after the last listed B).
//                      So the samples held are those in [F, T] (or [F, C])
//                      outside every (A, B) — in the threshold's sense: a
//                      hole narrower than the threshold is not listed.
//                      Finding them reads the whole run on the server's
//                      writer; clients ask on their first hello only.
//                    {"ok":false,"error":"..."}              hello refused;
//                                                            then close
//                    {"ok":false,"error":"...","retry_ms":N}  refused for
//                                         now (connection cap, storage
//                                         failing, shutting down): the client
//                                         may reconnect after N ms
//                    {"busy":"...","retry_ms":N}   the server could not store
//                      what it received (a full disk, an I/O error): it keeps
//                      the unacknowledged lines, stops reading and retries
//                      them itself, the next attempt in about N ms. No line
//                      is rejected for a storage failure: the ack follows once
//                      they are committed. Sent again at each failed retry,
//                      so a client can tell a waiting server from a dead one.
//                    {"error":"...","line":K}   line K was not stored (bad
//                                               line, invalid or conflicting
//                                               sample); the stream goes on
//                    {"ack":T|null,"count":N,"lines":K}
//                      after each commit: T the newest t committed on this
//                      connection (null before any), N the samples stored on
//                      this connection (new + duplicates), K the last line
//                      number whose fate is final (stored, or reported in an
//                      error line sent before this ack). `lines` is an
//                      addition to the issue's {"ack","count"}: it lets a
//                      client drop exactly the lines that are settled, even
//                      for out-of-order data.
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "core/result.h"
#include "wire/sample.h"

namespace servodrift::server {

// Longest hello line and sample line the TCP listener accepts (bytes, without
// the newline). A longer sample line is reported as an error and skipped; a
// longer hello closes the connection.
inline constexpr std::size_t kMaxHelloBytes = 4096;
inline constexpr std::size_t kMaxSampleLineBytes = 1024;

// ---------------------------------------------------------------------------
// Hello

struct Hello {
  std::optional<std::int64_t> run;  // set: by run id
  std::string table;                // set (with gyro) when run is not
  std::string gyro;
  std::string token;
  bool gaps = false;  // "gaps": true — ask for the run's holes in the answer
  // "new_gyro": true (or 1) — by table: the gyro serial may be one the store
  // has never seen (a new gyro is registered). Without it an unknown serial
  // is refused, so a typo does not open a run of a gyro that does not exist.
  bool new_gyro = false;
};

// Most holes a hello answer lists (about 40 bytes each).
inline constexpr std::size_t kMaxHelloGaps = 256;

// The holes of a hello answer to "gaps": true (Unix seconds; see the top
// comment).
struct HelloGaps {
  std::optional<double> first_t;
  std::vector<std::pair<double, double>> gaps;  // held ends (A, B) of each hole
  bool complete = true;
  std::optional<double> through_t;  // when not complete: the listing is exact up to it
};

// Parses a hello line. Exactly one of `run` (a positive integer) or
// `table` + `gyro` (non-empty strings) must be given, and `token` (non-empty
// string). Unknown keys are ignored. Error "bad_hello" with a reason.
core::Result<Hello> ParseHello(std::string_view line);

// The hello as one JSON line, without the newline.
std::string FormatHello(const Hello& hello);

// ---------------------------------------------------------------------------
// Sample lines (TCP)

enum class LineKind {
  kSample,  // `out` holds the sample
  kSkip,    // blank or a `t,theta_x,theta_y` header
  kError,   // `error` says why
};

struct ParsedLine {
  LineKind kind = LineKind::kSkip;
  std::string error;
};

// Parses one TCP data line `t,theta_x,theta_y` (spaces around fields and a
// trailing CR tolerated; exactly three fields). Only the syntax is checked
// here; ValidateSample (store.h) judges the values when stored.
ParsedLine ParseSampleLine(std::string_view line, Sample& out);

// ---------------------------------------------------------------------------
// Server messages (TCP)

// Without `gaps`, the answer of servers that predate "gaps" (and to hellos
// that do not ask).
std::string FormatHelloOk(std::int64_t run, std::optional<double> last_t,
                          const HelloGaps* gaps = nullptr);
std::string FormatHelloRefused(std::string_view error,
                               std::optional<std::int64_t> retry_ms = std::nullopt);
std::string FormatBusy(std::string_view reason, std::int64_t retry_ms);
std::string FormatLineError(std::string_view error, std::int64_t line);
std::string FormatAck(std::optional<double> newest_t, std::int64_t count, std::int64_t lines);

struct ServerMessage {
  enum class Kind { kHelloOk, kHelloRefused, kLineError, kAck, kBusy };
  Kind kind = Kind::kAck;
  std::int64_t run = 0;     // kHelloOk
  std::optional<double> t;  // kHelloOk: last_t; kAck: newest committed t
  std::int64_t count = 0;   // kAck
  std::int64_t lines = 0;   // kAck
  std::int64_t line = 0;    // kLineError
  std::string error;        // kHelloRefused, kLineError; kBusy: the reason
  // kBusy; kHelloRefused when the refusal is temporary (else nullopt).
  std::optional<std::int64_t> retry_ms;
  // kHelloOk answering "gaps": true (nullopt from servers that do not send
  // them). A malformed "gaps" is a bad message.
  std::optional<HelloGaps> hello_gaps;
};

// Parses one line sent by the server. Error "bad_message" for anything else.
core::Result<ServerMessage> ParseServerMessage(std::string_view line);

// ---------------------------------------------------------------------------
// HTTP bodies (POST /api/v1/runs/{id}/samples)

struct ParsedBody {
  std::vector<Sample> samples;
  std::vector<std::size_t> lines;  // 1-based line of each sample
  struct Reject {
    std::size_t line;
    std::string error;
  };
  std::vector<Reject> rejects;  // syntax errors, in line order
};

// text/csv: a header naming t, theta_x, theta_y (any order, extra columns
// ignored), then data lines. Blank lines are skipped. Without a valid header
// nothing parses: one reject for the header line.
ParsedBody ParseCsvBody(std::string_view body);

// application/x-ndjson: one {"t":…,"theta_x":…,"theta_y":…} object per line
// (numbers; other keys ignored). Blank lines are skipped.
ParsedBody ParseNdjsonBody(std::string_view body);

}  // namespace servodrift::server
