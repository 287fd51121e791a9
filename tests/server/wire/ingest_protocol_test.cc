// The ingest wire formats: TCP hello and sample lines, the server's answers,
// and the HTTP CSV / NDJSON body parsers (wire/ingest_protocol.h).
#include "wire/ingest_protocol.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <string_view>

#include "wire/csv.h"  // ParseSamplesCsv, to compare with the file parser

namespace servodrift::server {
namespace {

// A t of today's magnitude with µs digits: a double that a lossy formatter
// (%g, 6 or 15 significant digits) would not reproduce.
constexpr double kT = 1.7e9 + 0.123456;

// The message of a failed ParseHello, after checking its code.
std::string HelloError(std::string_view line) {
  auto r = ParseHello(line);
  EXPECT_FALSE(r.ok()) << "expected a refusal for: " << line;
  if (r.ok()) return {};
  EXPECT_EQ(r.error().name(), "bad_hello");
  return r.error().message;
}

bool Contains(const std::string& haystack, std::string_view needle) {
  return haystack.find(needle) != std::string::npos;
}

// --- ParseHello ---------------------------------------------------------------

TEST(ParseHello, ByRun) {
  auto h = ParseHello(R"({"run": 42, "token": "s3cret"})");
  ASSERT_TRUE(h.ok()) << h.error().message;
  ASSERT_TRUE(h->run.has_value());
  EXPECT_EQ(*h->run, 42);
  EXPECT_EQ(h->token, "s3cret");
  EXPECT_TRUE(h->table.empty());
  EXPECT_TRUE(h->gyro.empty());
}

TEST(ParseHello, ByTableAndGyro) {
  auto h = ParseHello(R"({"table":"T-7","gyro":"G 001","token":"tok"})");
  ASSERT_TRUE(h.ok()) << h.error().message;
  EXPECT_FALSE(h->run.has_value());
  EXPECT_EQ(h->table, "T-7");
  EXPECT_EQ(h->gyro, "G 001");
  EXPECT_EQ(h->token, "tok");
}

TEST(ParseHello, LargestRunId) {
  auto h = ParseHello(R"({"run":9223372036854775807,"token":"t"})");
  ASSERT_TRUE(h.ok()) << h.error().message;
  EXPECT_EQ(*h->run, std::numeric_limits<std::int64_t>::max());
}

TEST(ParseHello, MissingOrEmptyToken) {
  EXPECT_TRUE(Contains(HelloError(R"({"run":1})"), "missing 'token'"));
  EXPECT_TRUE(
      Contains(HelloError(R"({"run":1,"token":""})"), "'token' must be a non-empty string"));
  EXPECT_TRUE(Contains(HelloError(R"({"run":1,"token":7})"), "'token' must be a non-empty string"));
  EXPECT_TRUE(Contains(HelloError(R"({"table":"a","gyro":"b","token":null})"), "'token' must be"));
}

TEST(ParseHello, NeitherRunNorTable) {
  EXPECT_TRUE(Contains(HelloError(R"({"token":"t"})"), "missing 'table' (or 'run')"));
  EXPECT_TRUE(Contains(HelloError(R"({"table":"a","token":"t"})"), "missing 'gyro'"));
  EXPECT_TRUE(Contains(HelloError(R"({"gyro":"g","token":"t"})"), "missing 'table'"));
  EXPECT_TRUE(Contains(HelloError(R"({"table":"","gyro":"g","token":"t"})"),
                       "'table' must be a non-empty string"));
  EXPECT_TRUE(Contains(HelloError(R"({"table":"a","gyro":"","token":"t"})"),
                       "'gyro' must be a non-empty string"));
}

TEST(ParseHello, BothFormsGiven) {
  const std::string both = "give either 'run' or 'table' and 'gyro', not both";
  EXPECT_TRUE(Contains(HelloError(R"({"run":1,"table":"a","gyro":"b","token":"t"})"), both));
  EXPECT_TRUE(Contains(HelloError(R"({"run":1,"table":"a","token":"t"})"), both));
  EXPECT_TRUE(Contains(HelloError(R"({"run":1,"gyro":"b","token":"t"})"), both));
}

TEST(ParseHello, RunMustBeAPositiveInteger) {
  for (const char* line :
       {R"({"run":0,"token":"t"})", R"({"run":-3,"token":"t"})", R"({"run":1.5,"token":"t"})",
        R"({"run":2.0,"token":"t"})", R"({"run":"7","token":"t"})", R"({"run":true,"token":"t"})",
        R"({"run":null,"token":"t"})", R"({"run":[1],"token":"t"})",
        // 2^64 − 1 does not fit an int64 run id.
        R"({"run":18446744073709551615,"token":"t"})"}) {
    EXPECT_TRUE(Contains(HelloError(line), "'run' must be a positive integer")) << line;
  }
}

TEST(ParseHello, NotAJsonObject) {
  for (const char* line : {"", "hello", "[1,2]", "\"run\"", "42", "null", R"({"run":1,"token":"t")",
                           R"({"run":1,"token":"t"} extra)"}) {
    EXPECT_TRUE(Contains(HelloError(line), "hello must be a JSON object")) << line;
  }
}

TEST(ParseHello, Overlong) {
  // Padding inside an ignored key keeps the JSON valid: only the length fails.
  const std::string head = R"({"run":1,"token":"t","pad":")";
  const std::string tail = "\"}";
  std::string exact = head + std::string(kMaxHelloBytes - head.size() - tail.size(), 'x') + tail;
  ASSERT_EQ(exact.size(), kMaxHelloBytes);
  EXPECT_TRUE(ParseHello(exact).ok());
  std::string longer =
      head + std::string(kMaxHelloBytes + 1 - head.size() - tail.size(), 'x') + tail;
  EXPECT_TRUE(Contains(HelloError(longer), "longer than 4096 bytes"));
}

TEST(ParseHello, UnknownKeysIgnored) {
  auto h = ParseHello(R"({"version":2,"client":{"name":"feed"},"run":5,"token":"t","x":[null]})");
  ASSERT_TRUE(h.ok()) << h.error().message;
  EXPECT_EQ(*h->run, 5);
  EXPECT_EQ(h->token, "t");
}

TEST(FormatHello, RoundTripsThroughParseHello) {
  Hello by_run;
  by_run.run = 123456789012;
  by_run.token = "tok \"quoted\" \\ back\tslash é";
  auto r = ParseHello(FormatHello(by_run));
  ASSERT_TRUE(r.ok()) << r.error().message;
  EXPECT_EQ(r->run, by_run.run);
  EXPECT_EQ(r->token, by_run.token);
  EXPECT_TRUE(r->table.empty());

  Hello by_table;
  by_table.table = "table/1";
  by_table.gyro = std::string("g\0y\nro", 7);  // NUL and newline escape in JSON
  by_table.token = "t";
  const std::string line = FormatHello(by_table);
  EXPECT_EQ(line.find('\n'), std::string::npos) << "a hello is one line";
  auto t = ParseHello(line);
  ASSERT_TRUE(t.ok()) << t.error().message;
  EXPECT_FALSE(t->run.has_value());
  EXPECT_EQ(t->table, by_table.table);
  EXPECT_EQ(t->gyro, by_table.gyro);
  EXPECT_EQ(t->token, by_table.token);
}

TEST(FormatHello, AsksForGapsOnlyWhenSet) {
  Hello h;
  h.run = 4;
  h.token = "t";
  EXPECT_FALSE(Contains(FormatHello(h), "gaps"));
  EXPECT_FALSE(ParseHello(FormatHello(h))->gaps);
  h.gaps = true;
  EXPECT_TRUE(Contains(FormatHello(h), "\"gaps\":true"));
  EXPECT_TRUE(ParseHello(FormatHello(h))->gaps);
  Hello by_table;
  by_table.table = "T";
  by_table.gyro = "G";
  by_table.token = "t";
  by_table.gaps = true;
  EXPECT_TRUE(ParseHello(FormatHello(by_table))->gaps);
  auto bad = ParseHello(R"({"run":1,"token":"t","gaps":"yes"})");
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.error().name(), "bad_hello");
}

// --- ParseSampleLine ----------------------------------------------------------

TEST(ParseSampleLine, GoodLine) {
  Sample s;
  auto r = ParseSampleLine("1767225600.125,-0.5,12.25", s);
  ASSERT_EQ(r.kind, LineKind::kSample) << r.error;
  EXPECT_EQ(s.t_s, 1767225600.125);
  EXPECT_EQ(s.theta_x_deg, -0.5);
  EXPECT_EQ(s.theta_y_deg, 12.25);
  EXPECT_TRUE(r.error.empty());
}

TEST(ParseSampleLine, SpacesAndCrlfTolerated) {
  Sample s;
  auto r = ParseSampleLine("  1.5 ,\t+2e1 , -3  \r", s);
  ASSERT_EQ(r.kind, LineKind::kSample) << r.error;
  EXPECT_EQ(s.t_s, 1.5);
  EXPECT_EQ(s.theta_x_deg, 20.0);
  EXPECT_EQ(s.theta_y_deg, -3.0);
  ASSERT_EQ(ParseSampleLine("4,5,6\r", s).kind, LineKind::kSample);
  EXPECT_EQ(s.theta_y_deg, 6.0);
}

TEST(ParseSampleLine, HeaderAndBlankSkipped) {
  Sample s{7, 8, 9};
  for (const char* line : {"t,theta_x,theta_y", " t , theta_x , theta_y \r",
                           "\"t\",\"theta_x\",\"theta_y\"", "", "   ", "\t\r", "\r"}) {
    auto r = ParseSampleLine(line, s);
    EXPECT_EQ(r.kind, LineKind::kSkip) << '"' << line << "\" " << r.error;
  }
  EXPECT_EQ(s.t_s, 7) << "a skipped line leaves the sample alone";
}

TEST(ParseSampleLine, OtherHeadersAreErrors) {
  // Only the exact three-column order is a header on the TCP stream.
  Sample s;
  for (const char* line : {"theta_x,t,theta_y", "t,theta_x,theta_y,temp", "t,theta_x"}) {
    EXPECT_EQ(ParseSampleLine(line, s).kind, LineKind::kError) << line;
  }
}

TEST(ParseSampleLine, WrongFieldCount) {
  Sample s;
  auto few = ParseSampleLine("1,2", s);
  EXPECT_EQ(few.kind, LineKind::kError);
  EXPECT_TRUE(Contains(few.error, "too few fields")) << few.error;
  auto one = ParseSampleLine("1", s);
  EXPECT_EQ(one.kind, LineKind::kError);
  auto many = ParseSampleLine("1,2,3,4", s);
  EXPECT_EQ(many.kind, LineKind::kError);
  EXPECT_TRUE(Contains(many.error, "too many fields")) << many.error;
  EXPECT_EQ(ParseSampleLine("1,2,3,", s).kind, LineKind::kError);
}

TEST(ParseSampleLine, BadNumbers) {
  Sample s;
  for (const char* line :
       {"x,2,3", "1,,3", "1,2,", "1,2,3x", "1,2 5,3", "nan,2,3", "1,inf,3", "1,2,-inf", "1e999,2,3",
        "0x10,2,3", "1,+-2,3", "1,+,3", "1,-,3", "1;2;3", "1,2,3 # note"}) {
    auto r = ParseSampleLine(line, s);
    EXPECT_EQ(r.kind, LineKind::kError) << line;
    EXPECT_FALSE(r.error.empty()) << line;
  }
  auto r = ParseSampleLine("1,2,abc", s);
  EXPECT_TRUE(Contains(r.error, "theta_y")) << "names the column: " << r.error;
}

TEST(ParseSampleLine, Overlong) {
  Sample s;
  // Leading zeros keep the number valid, so only the length decides.
  const std::string tail = "1,2,3";
  std::string exact = std::string(kMaxSampleLineBytes - tail.size(), '0') + tail;
  ASSERT_EQ(exact.size(), kMaxSampleLineBytes);
  EXPECT_EQ(ParseSampleLine(exact, s).kind, LineKind::kSample);
  auto r = ParseSampleLine("0" + exact, s);
  EXPECT_EQ(r.kind, LineKind::kError);
  EXPECT_TRUE(Contains(r.error, "longer than 1024 bytes")) << r.error;
}

// --- server messages ----------------------------------------------------------

ServerMessage Parsed(const std::string& line) {
  auto r = ParseServerMessage(line);
  EXPECT_TRUE(r.ok()) << line << ": " << (r.ok() ? "" : r.error().message);
  return r.ok() ? *r : ServerMessage{};
}

TEST(ServerMessage, HelloOkRoundTrip) {
  auto m = Parsed(FormatHelloOk(17, kT));
  EXPECT_EQ(m.kind, ServerMessage::Kind::kHelloOk);
  EXPECT_EQ(m.run, 17);
  ASSERT_TRUE(m.t.has_value());
  EXPECT_EQ(*m.t, kT) << "t must round-trip exactly";

  auto fresh = Parsed(FormatHelloOk(3, std::nullopt));
  EXPECT_EQ(fresh.kind, ServerMessage::Kind::kHelloOk);
  EXPECT_EQ(fresh.run, 3);
  EXPECT_FALSE(fresh.t.has_value());
  EXPECT_TRUE(Contains(FormatHelloOk(3, std::nullopt), "\"last_t\":null"));
}

TEST(ServerMessage, HelloOkWithGapsRoundTrip) {
  // Without gaps: the old answer, parsed without hello_gaps.
  EXPECT_FALSE(Contains(FormatHelloOk(1, kT), "gaps"));
  EXPECT_FALSE(Parsed(FormatHelloOk(1, kT)).hello_gaps.has_value());

  HelloGaps g;
  g.first_t = kT - 1000;
  g.gaps = {{kT - 900.000001, kT - 800.5}, {std::nextafter(kT - 10, 0.0), kT - 9}};
  auto m = Parsed(FormatHelloOk(7, kT, &g));
  EXPECT_EQ(m.kind, ServerMessage::Kind::kHelloOk);
  EXPECT_EQ(m.run, 7);
  EXPECT_EQ(m.t, kT);
  ASSERT_TRUE(m.hello_gaps.has_value());
  EXPECT_EQ(m.hello_gaps->first_t, g.first_t);
  EXPECT_EQ(m.hello_gaps->gaps, g.gaps) << "times must round-trip exactly";
  EXPECT_TRUE(m.hello_gaps->complete);
  EXPECT_FALSE(m.hello_gaps->through_t);
  EXPECT_TRUE(Contains(FormatHelloOk(7, kT, &g), "\"gaps_complete\":true"));

  g.complete = false;
  g.through_t = kT - 5;
  m = Parsed(FormatHelloOk(7, kT, &g));
  ASSERT_TRUE(m.hello_gaps.has_value());
  EXPECT_FALSE(m.hello_gaps->complete);
  EXPECT_EQ(m.hello_gaps->through_t, kT - 5);

  // An empty run: no first_t, no gaps.
  HelloGaps empty;
  m = Parsed(FormatHelloOk(8, std::nullopt, &empty));
  ASSERT_TRUE(m.hello_gaps.has_value());
  EXPECT_FALSE(m.hello_gaps->first_t);
  EXPECT_TRUE(m.hello_gaps->gaps.empty());

  for (const char* line : {
           R"({"ok":true,"run":1,"last_t":5,"first_t":1,"gaps":{},"gaps_complete":true})",
           R"({"ok":true,"run":1,"last_t":5,"first_t":1,"gaps":[[3,2]],"gaps_complete":true})",
           R"({"ok":true,"run":1,"last_t":5,"first_t":1,"gaps":[[1]],"gaps_complete":true})",
           R"({"ok":true,"run":1,"last_t":5,"first_t":1,"gaps":[["1",2]],"gaps_complete":true})",
           R"({"ok":true,"run":1,"last_t":5,"first_t":1,"gaps":[]})",
           R"({"ok":true,"run":1,"last_t":5,"gaps":[],"gaps_complete":true})",
       }) {
    EXPECT_FALSE(ParseServerMessage(line).ok()) << line;
  }
}

TEST(ServerMessage, HelloRefusedRoundTrip) {
  auto m = Parsed(FormatHelloRefused("bad token \"x\""));
  EXPECT_EQ(m.kind, ServerMessage::Kind::kHelloRefused);
  EXPECT_EQ(m.error, "bad token \"x\"");
  // Invalid UTF-8 is replaced, not thrown: the message still parses.
  auto bad = Parsed(FormatHelloRefused("caf\xC3"));
  EXPECT_EQ(bad.kind, ServerMessage::Kind::kHelloRefused);
  EXPECT_EQ(bad.error.substr(0, 3), "caf");
}

TEST(ServerMessage, LineErrorRoundTrip) {
  auto m = Parsed(FormatLineError("bad number in column t: 'x'", 12345678901));
  EXPECT_EQ(m.kind, ServerMessage::Kind::kLineError);
  EXPECT_EQ(m.error, "bad number in column t: 'x'");
  EXPECT_EQ(m.line, 12345678901);
  EXPECT_EQ(Parsed(FormatLineError("x\xFF", 2)).kind, ServerMessage::Kind::kLineError);
}

TEST(ServerMessage, AckRoundTrip) {
  auto m = Parsed(FormatAck(kT, 1000, 1002));
  EXPECT_EQ(m.kind, ServerMessage::Kind::kAck);
  ASSERT_TRUE(m.t.has_value());
  EXPECT_EQ(*m.t, kT) << "t must round-trip exactly";
  EXPECT_EQ(m.count, 1000);
  EXPECT_EQ(m.lines, 1002);

  auto none = Parsed(FormatAck(std::nullopt, 0, 4));
  EXPECT_EQ(none.kind, ServerMessage::Kind::kAck);
  EXPECT_FALSE(none.t.has_value());
  EXPECT_EQ(none.count, 0);
  EXPECT_EQ(none.lines, 4);
}

TEST(ServerMessage, TimesRoundTripExactly) {
  // Neighbouring doubles around kT and a few awkward magnitudes.
  for (double t : {kT, std::nextafter(kT, 0.0), std::nextafter(kT, 1e10), 0.1, -0.0, 1e-300,
                   1767225600.000001, 4102444800.999999}) {
    auto ack = Parsed(FormatAck(t, 1, 1));
    ASSERT_TRUE(ack.t.has_value());
    EXPECT_EQ(*ack.t, t);
    auto ok = Parsed(FormatHelloOk(1, t));
    ASSERT_TRUE(ok.t.has_value());
    EXPECT_EQ(*ok.t, t);
  }
}

TEST(ServerMessage, RejectsGarbage) {
  for (const char* line :
       {"", "ok", "[]", "null", "{}", R"({"ok":"yes"})",
        R"({"ok":true,"last_t":null})",         // no run
        R"({"ok":true,"run":1})",               // no last_t
        R"({"ok":true,"run":1,"last_t":"x"})",  // last_t not a number
        R"({"ok":true,"run":1.5,"last_t":null})", R"({"ack":1})", R"({"ack":"1","count":1})",
        R"({"ack":1,"count":1.5})", R"({"error":"x"})", R"({"error":"x","line":"3"})",
        R"({"line":3})", R"({"ack":1,"count":1)"}) {
    auto r = ParseServerMessage(line);
    EXPECT_FALSE(r.ok()) << line;
    if (!r.ok()) {
      EXPECT_EQ(r.error().name(), "bad_message") << line;
    }
  }
}

// --- HTTP bodies --------------------------------------------------------------

TEST(ParseCsvBody, HeaderInOtherOrderWithExtraColumns) {
  auto b = ParseCsvBody(
      "temp,theta_y,t,theta_x\n"
      "20.5,2,100.25,1\n"
      "21,4,101.5,3\n");
  EXPECT_TRUE(b.rejects.empty());
  ASSERT_EQ(b.samples.size(), 2u);
  ASSERT_EQ(b.lines.size(), 2u);
  EXPECT_EQ(b.samples[0].t_s, 100.25);
  EXPECT_EQ(b.samples[0].theta_x_deg, 1);
  EXPECT_EQ(b.samples[0].theta_y_deg, 2);
  EXPECT_EQ(b.samples[1].t_s, 101.5);
  EXPECT_EQ(b.lines[0], 2u);
  EXPECT_EQ(b.lines[1], 3u);
}

TEST(ParseCsvBody, MissingHeaderRejectsEverything) {
  auto b = ParseCsvBody("1,2,3\n4,5,6\n");
  EXPECT_TRUE(b.samples.empty());
  EXPECT_TRUE(b.lines.empty());
  ASSERT_EQ(b.rejects.size(), 1u);
  EXPECT_EQ(b.rejects[0].line, 1u);
  EXPECT_TRUE(Contains(b.rejects[0].error, "missing column")) << b.rejects[0].error;

  // The header is the first non-blank line, wherever it is.
  auto late = ParseCsvBody("\n\n  \nbogus\n1,2,3\n");
  ASSERT_EQ(late.rejects.size(), 1u);
  EXPECT_EQ(late.rejects[0].line, 4u);

  EXPECT_TRUE(ParseCsvBody("").rejects.empty());
  EXPECT_TRUE(ParseCsvBody("\n\r\n").samples.empty());
}

TEST(ParseCsvBody, CrlfBlankLinesAndLineNumbers) {
  auto b = ParseCsvBody(
      "\r\n"                   // 1 blank
      "t,theta_x,theta_y\r\n"  // 2 header
      "1,0.5,0.25\r\n"         // 3
      "\r\n"                   // 4 blank
      "2,x,0\r\n"              // 5 reject
      "   \t\r\n"              // 6 blank
      "3,1.5,1.25\r\n"         // 7
      "4,1,2,9\r\n"            // 8 reject: too many fields
      "5,2.5,2.25");           // 9, no final newline
  ASSERT_EQ(b.samples.size(), 3u);
  ASSERT_EQ(b.lines.size(), 3u);
  EXPECT_EQ(b.lines[0], 3u);
  EXPECT_EQ(b.lines[1], 7u);
  EXPECT_EQ(b.lines[2], 9u);
  EXPECT_EQ(b.samples[0].t_s, 1);
  EXPECT_EQ(b.samples[1].theta_x_deg, 1.5);
  EXPECT_EQ(b.samples[2].theta_y_deg, 2.25);
  ASSERT_EQ(b.rejects.size(), 2u);
  EXPECT_EQ(b.rejects[0].line, 5u);
  EXPECT_TRUE(Contains(b.rejects[0].error, "theta_x")) << b.rejects[0].error;
  EXPECT_EQ(b.rejects[1].line, 8u);
  EXPECT_TRUE(Contains(b.rejects[1].error, "too many fields")) << b.rejects[1].error;
}

// Regression (found by tests/fuzz/fuzz_csv): a line of only VT or FF is blank
// to ParseSamplesCsv, so the HTTP body parsers and the TCP line parser skip
// it too instead of rejecting it.
TEST(ParseCsvBody, VerticalTabAndFormFeedLinesAreBlank) {
  const std::string text = "t,theta_x,theta_y\n\f\n1,2,3\r\n \v\t\r\n2,3,4\n";
  auto b = ParseCsvBody(text);
  EXPECT_TRUE(b.rejects.empty()) << b.rejects[0].line << ": " << b.rejects[0].error;
  ASSERT_EQ(b.lines.size(), 2u);
  EXPECT_EQ(b.lines[0], 3u);
  EXPECT_EQ(b.lines[1], 5u);
  auto file = ParseSamplesCsv(text);
  ASSERT_TRUE(file.ok()) << file.error().message;
  EXPECT_EQ(file->size(), b.samples.size());

  auto nd = ParseNdjsonBody("\f\n{\"t\":1,\"theta_x\":2,\"theta_y\":3}\n\v\n");
  EXPECT_TRUE(nd.rejects.empty());
  ASSERT_EQ(nd.lines.size(), 1u);
  EXPECT_EQ(nd.lines[0], 2u);

  Sample s;
  EXPECT_EQ(ParseSampleLine("\f", s).kind, LineKind::kSkip);
  EXPECT_EQ(ParseSampleLine(" \v\r", s).kind, LineKind::kSkip);
  EXPECT_EQ(ParseSampleLine("\ft,theta_x,theta_y", s).kind, LineKind::kSkip);
}

TEST(ParseCsvBody, DuplicateHeaderColumnRejected) {
  auto b = ParseCsvBody("t,theta_x,theta_y,t\n1,2,3,4\n");
  EXPECT_TRUE(b.samples.empty());
  ASSERT_EQ(b.rejects.size(), 1u);
  EXPECT_TRUE(Contains(b.rejects[0].error, "duplicate column")) << b.rejects[0].error;
}

TEST(ParseNdjsonBody, ObjectsExtraKeysCrlfBlankLines) {
  auto b = ParseNdjsonBody(
      "{\"t\":1.5,\"theta_x\":-0.25,\"theta_y\":3,\"temp\":20}\r\n"  // 1
      "\r\n"                                                         // 2 blank
      "{\"theta_y\":6,\"t\":2,\"theta_x\":5}\n"                      // 3
      "\n"                                                           // 4 blank
      "   \n"                                                        // 5 blank
      "{\"t\":1767225600.123456,\"theta_x\":0,\"theta_y\":0}");      // 6
  EXPECT_TRUE(b.rejects.empty());
  ASSERT_EQ(b.samples.size(), 3u);
  ASSERT_EQ(b.lines.size(), 3u);
  EXPECT_EQ(b.lines[0], 1u);
  EXPECT_EQ(b.lines[1], 3u);
  EXPECT_EQ(b.lines[2], 6u);
  EXPECT_EQ(b.samples[0].t_s, 1.5);
  EXPECT_EQ(b.samples[0].theta_x_deg, -0.25);
  EXPECT_EQ(b.samples[0].theta_y_deg, 3);
  EXPECT_EQ(b.samples[1].theta_x_deg, 5);
  EXPECT_EQ(b.samples[2].t_s, 1767225600.123456);
}

TEST(ParseNdjsonBody, RejectsWithLineNumbers) {
  auto b = ParseNdjsonBody(
      "{\"t\":1,\"theta_x\":0,\"theta_y\":0}\n"      // 1 ok
      "not json\n"                                   // 2
      "[1,2,3]\n"                                    // 3
      "{\"t\":1,\"theta_x\":0}\n"                    // 4 no theta_y
      "{\"t\":\"1\",\"theta_x\":0,\"theta_y\":0}\n"  // 5 t a string
      "{\"t\":1e999,\"theta_x\":0,\"theta_y\":0}\n"  // 6 overflow: not JSON we accept
      "{\"t\":4,\"theta_x\":1,\"theta_y\":2}\n");    // 7 ok
  ASSERT_EQ(b.lines.size(), 2u);
  EXPECT_EQ(b.lines[0], 1u);
  EXPECT_EQ(b.lines[1], 7u);
  ASSERT_EQ(b.rejects.size(), 5u);
  EXPECT_EQ(b.rejects[0].line, 2u);
  EXPECT_EQ(b.rejects[0].error, "invalid JSON");
  EXPECT_EQ(b.rejects[1].line, 3u);
  EXPECT_EQ(b.rejects[1].error, "expected a JSON object");
  EXPECT_EQ(b.rejects[2].line, 4u);
  EXPECT_EQ(b.rejects[2].error, "missing or non-numeric 'theta_y'");
  EXPECT_EQ(b.rejects[3].line, 5u);
  EXPECT_EQ(b.rejects[3].error, "missing or non-numeric 't'");
  EXPECT_EQ(b.rejects[4].line, 6u);
  for (const auto& s : b.samples) {
    EXPECT_TRUE(std::isfinite(s.t_s) && std::isfinite(s.theta_x_deg) &&
                std::isfinite(s.theta_y_deg));
  }
}

}  // namespace
}  // namespace servodrift::server
