// The ingest session without a socket (ingest/ingest_session.h): a fake
// transport feeds it bytes, runs its writer jobs against an in-memory store
// and its timers on demand. Hello (valid, invalid, missing, timeout, refused,
// blocked, retried), framing across arbitrary byte splits, line numbers in
// error messages, over-long lines, batching, acks only after the commit,
// storage failures and the gaps hello option.
#include "ingest/ingest_session.h"

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <random>
#include <string>
#include <string_view>
#include <tuple>
#include <vector>

#include "net/auth_limiter.h"
#include "storage/sqlite.h"
#include "wire/ingest_protocol.h"

namespace servodrift::server {
namespace {

using namespace std::chrono_literals;
using Kind = ServerMessage::Kind;

constexpr double kT0 = 1.7e9;  // a sample time
constexpr std::int64_t kRun = 7;

std::string SampleLine(int i, double theta_x = 0.5) {
  return std::to_string(kT0 + i) + "," + std::to_string(theta_x) + ",2.0\n";
}

std::string HelloLine(bool gaps = false) {
  Hello h;
  h.run = kRun;
  h.token = "secret";
  h.gaps = gaps;
  return FormatHello(h) + "\n";
}

HelloCheck Accepted(std::optional<double> last_t = std::nullopt) {
  HelloCheck c;
  c.run = kRun;
  c.last_t = last_t;
  return c;
}

// A transport without a socket. It keeps what the session sent, the timers
// it armed and the jobs it asked for; Feed respects WantsInput like the Asio
// adapter (bytes it cannot give yet stay queued), and Settle runs the jobs
// (hello accepted, batches committed into `stored`) until the session waits
// for input or closes.
class Harness {
 public:
  explicit Harness(IngestSessionOptions o = Options()) : session_(std::move(o)) {
    Take(session_.Start());
  }

  static IngestSessionOptions Options() {
    IngestSessionOptions o;
    o.hello_timeout = 5000ms;
    o.idle_timeout = 60000ms;
    o.max_pending_samples = 8192;
    return o;
  }

  IngestSession& session() { return session_; }

  void Take(IngestActions a) {
    out_ += a.send;
    for (std::size_t i = 0; i < kIngestTimers; ++i) {
      if (a.timers[i].kind == IngestActions::TimerChange::Kind::kArm) armed_[i] = a.timers[i].after;
      if (a.timers[i].kind == IngestActions::TimerChange::Kind::kCancel) armed_[i].reset();
    }
    if (a.check_hello) {
      EXPECT_FALSE(hello_) << "a second hello job while one is pending";
      hello_ = a.check_hello;
    }
    if (a.submit) {
      EXPECT_FALSE(batch_) << "a second batch in flight";
      batch_ = a.submit;
      batch_sizes.push_back(a.submit->size());
    }
    accepted += a.samples_accepted;
    duplicates += a.samples_duplicate;
    rejected += a.samples_rejected;
    if (a.hello_refused) ++hellos_refused;
  }

  // Gives the session bytes as a transport would: one read of `bytes` (a
  // read is started first, as the adapter does).
  void Read(std::string_view bytes) {
    ASSERT_TRUE(session_.WantsInput()) << "read while the session wants no input";
    Take(session_.OnReadStarted());
    Take(session_.OnReceived(bytes));
  }
  void Eof() { Take(session_.OnEof()); }

  std::optional<std::chrono::milliseconds> armed(IngestTimer t) const {
    return armed_[static_cast<std::size_t>(t)];
  }
  void Fire(IngestTimer t) {
    ASSERT_TRUE(armed(t)) << "timer not armed";
    armed_[static_cast<std::size_t>(t)].reset();
    Take(session_.OnTimer(t));
  }

  const std::optional<Hello>& pending_hello() const { return hello_; }
  bool batch_in_flight() const { return batch_ != nullptr; }
  const IngestBatch& batch() const { return *batch_; }

  void AnswerHello(const HelloCheck& check, const Status& commit = OkStatus()) {
    ASSERT_TRUE(hello_);
    hello_.reset();
    Take(session_.OnHelloChecked(check, commit));
  }

  // Stores the batch in flight: a sample at a stored microsecond with the
  // same angles is a duplicate, with other angles a conflict.
  void Commit() {
    ASSERT_TRUE(batch_);
    InsertResult r;
    for (std::size_t i = 0; i < batch_->samples.size(); ++i) {
      const Sample& s = batch_->samples[i];
      const auto key = std::llround(s.t_s * 1e6);
      auto it = stored.find(key);
      if (it == stored.end()) {
        stored.emplace(key, s);
        ++r.accepted;
      } else if (it->second.theta_x_deg == s.theta_x_deg &&
                 it->second.theta_y_deg == s.theta_y_deg) {
        ++r.duplicates;
      } else {
        r.conflicts.push_back({i, s.t_s, "conflict: a different sample is stored at this t"});
        continue;
      }
      if (!r.newest_t_s || s.t_s > *r.newest_t_s) r.newest_t_s = s.t_s;
    }
    batch_.reset();
    Take(session_.OnBatchDone(core::Result<InsertResult>(r), OkStatus()));
  }
  void FailBatch(const core::Error& e) {
    ASSERT_TRUE(batch_);
    batch_.reset();
    Take(session_.OnBatchDone(core::Result<InsertResult>(e), OkStatus()));
  }
  void RefuseSubmit(bool stopping = false) {
    // The writer queue was full for the job just asked for.
    if (batch_) {
      batch_.reset();
    } else {
      hello_.reset();
    }
    Take(session_.OnSubmitRefused(stopping));
  }

  // Feeds `stream` in chunks of the sizes `chunk()` returns, accepting the
  // hello and committing every batch as soon as it is asked for; then EOF
  // and the rest until the session closes.
  template <class Chunk>
  void Stream(std::string_view stream, Chunk chunk) {
    while (!stream.empty()) {
      Settle();
      ASSERT_TRUE(session_.WantsInput());
      const std::size_t n = std::min(stream.size(), std::max<std::size_t>(1, chunk()));
      Read(stream.substr(0, n));
      stream.remove_prefix(n);
    }
    Settle();
    Eof();
    Settle();
    EXPECT_NE(session_.close(), IngestSession::Close::kNo);
  }

  void Settle() {
    while (hello_ || batch_) {
      if (hello_) AnswerHello(Accepted());
      if (batch_) Commit();
    }
  }

  // The server's messages so far, parsed.
  std::vector<ServerMessage> Messages() const {
    std::vector<ServerMessage> m;
    std::string_view rest = out_;
    while (!rest.empty()) {
      const std::size_t nl = rest.find('\n');
      EXPECT_NE(nl, std::string_view::npos) << "unterminated server line";
      if (nl == std::string_view::npos) break;
      auto msg = ParseServerMessage(rest.substr(0, nl));
      EXPECT_TRUE(msg) << rest.substr(0, nl);
      if (msg) m.push_back(*msg);
      rest.remove_prefix(nl + 1);
    }
    return m;
  }
  std::vector<ServerMessage> Of(Kind k) const {
    std::vector<ServerMessage> r;
    for (const auto& m : Messages()) {
      if (m.kind == k) r.push_back(m);
    }
    return r;
  }
  const std::string& output() const { return out_; }

  std::map<long long, Sample> stored;  // by t in µs
  std::vector<std::size_t> batch_sizes;
  std::uint64_t accepted = 0, duplicates = 0, rejected = 0;
  int hellos_refused = 0;

 private:
  IngestSession session_;
  std::string out_;
  std::array<std::optional<std::chrono::milliseconds>, kIngestTimers> armed_{};
  std::optional<Hello> hello_;
  std::shared_ptr<const IngestBatch> batch_;
};

// ------------------------------------------------------------- hello ---

TEST(IngestSession, ValidHelloIsAnsweredOnlyAfterTheCheck) {
  Harness h;
  EXPECT_EQ(h.armed(IngestTimer::kHello), 5000ms);
  EXPECT_TRUE(h.session().AwaitingHello());
  h.Read(HelloLine());
  ASSERT_TRUE(h.pending_hello());
  EXPECT_EQ(h.pending_hello()->run, kRun);
  EXPECT_EQ(h.pending_hello()->token, "secret");
  EXPECT_FALSE(h.session().AwaitingHello());
  EXPECT_FALSE(h.armed(IngestTimer::kHello)) << "the deadline ends with the hello line";
  EXPECT_FALSE(h.session().WantsInput()) << "no reading while the hello is checked";
  EXPECT_TRUE(h.output().empty());
  h.AnswerHello(Accepted(kT0 + 3));
  const auto m = h.Messages();
  ASSERT_EQ(m.size(), 1u);
  EXPECT_EQ(m[0].kind, Kind::kHelloOk);
  EXPECT_EQ(m[0].run, kRun);
  EXPECT_EQ(m[0].t, kT0 + 3);
  EXPECT_FALSE(m[0].hello_gaps);
  EXPECT_TRUE(h.session().streaming());
  EXPECT_TRUE(h.session().WantsInput());
  EXPECT_EQ(h.session().close(), IngestSession::Close::kNo);
}

TEST(IngestSession, InvalidHelloIsRefusedAndCloses) {
  Harness h;
  h.Read("{\"run\": \"seven\"}\n");
  EXPECT_FALSE(h.pending_hello()) << "an invalid hello never reaches the store";
  const auto m = h.Messages();
  ASSERT_EQ(m.size(), 1u);
  EXPECT_EQ(m[0].kind, Kind::kHelloRefused);
  EXPECT_FALSE(m[0].retry_ms) << "a bad hello is final";
  EXPECT_EQ(h.hellos_refused, 1);
  EXPECT_EQ(h.session().close(), IngestSession::Close::kNow);
  EXPECT_TRUE(h.session().InputStopped());
  EXPECT_FALSE(h.session().WantsInput());
}

TEST(IngestSession, SampleLineInsteadOfHelloIsRefused) {
  Harness h;
  h.Read(SampleLine(0) + SampleLine(1));
  EXPECT_FALSE(h.pending_hello());
  ASSERT_EQ(h.Of(Kind::kHelloRefused).size(), 1u);
  EXPECT_EQ(h.session().close(), IngestSession::Close::kNow);
}

TEST(IngestSession, EofBeforeTheHelloClosesSilently) {
  Harness h;
  h.Read("{\"run\": 7, \"tok");  // no newline: the hello never completes
  h.Eof();
  EXPECT_FALSE(h.pending_hello());
  EXPECT_TRUE(h.output().empty());
  EXPECT_EQ(h.session().close(), IngestSession::Close::kNow);
}

TEST(IngestSession, HelloTimeoutRefuses) {
  IngestSessionOptions o = Harness::Options();
  o.hello_timeout = 250ms;
  Harness h(o);
  EXPECT_EQ(h.armed(IngestTimer::kHello), 250ms);
  h.Read("{\"run\": 7,");  // part of a hello: still waiting
  EXPECT_EQ(h.session().close(), IngestSession::Close::kNo);
  h.Fire(IngestTimer::kHello);
  const auto m = h.Messages();
  ASSERT_EQ(m.size(), 1u);
  EXPECT_EQ(m[0].kind, Kind::kHelloRefused);
  EXPECT_EQ(m[0].error, "timeout waiting for the hello");
  EXPECT_EQ(h.session().close(), IngestSession::Close::kNow);
}

TEST(IngestSession, OverlongHelloIsRefused) {
  Harness h;
  h.Read(std::string(kMaxHelloBytes + 1, ' '));  // + the CR allowance: not yet
  EXPECT_TRUE(h.output().empty());
  h.Read("  ");
  const auto m = h.Messages();
  ASSERT_EQ(m.size(), 1u);
  EXPECT_EQ(m[0].error, "hello longer than " + std::to_string(kMaxHelloBytes) + " bytes");
}

TEST(IngestSession, RefusedCheckCountsAgainstTheAddressAndBlocks) {
  AuthLimiterOptions lo;
  lo.max_failures = 1;
  AuthFailureLimiter limiter(lo);
  IngestSessionOptions o = Harness::Options();
  o.auth_limiter = &limiter;
  o.address = "192.0.2.9";
  {
    Harness h(o);
    h.Read(HelloLine());
    HelloCheck bad;
    bad.bad_token = true;
    bad.refused = "unknown run or wrong token";
    h.AnswerHello(bad);
    const auto m = h.Of(Kind::kHelloRefused);
    ASSERT_EQ(m.size(), 1u);
    EXPECT_EQ(m[0].error, "unknown run or wrong token");
    EXPECT_EQ(h.session().close(), IngestSession::Close::kNow);
  }
  // The address is now blocked: the next hello is refused before any check.
  Harness h(o);
  h.Read(HelloLine());
  EXPECT_FALSE(h.pending_hello());
  const auto m = h.Of(Kind::kHelloRefused);
  ASSERT_EQ(m.size(), 1u);
  EXPECT_EQ(m[0].error, "too many failed authentications from this address");
  ASSERT_TRUE(m[0].retry_ms);
  EXPECT_GT(*m[0].retry_ms, 0);
}

TEST(IngestSession, StorageFailureInTheHelloAsksToComeBack) {
  Harness h;
  h.Read(HelloLine());
  h.AnswerHello(HelloCheck{}, Status(core::Error{core::ErrorCode::kSqliteFull, "disk full"}));
  const auto m = h.Of(Kind::kHelloRefused);
  ASSERT_EQ(m.size(), 1u);
  EXPECT_EQ(m[0].error, "storage unavailable: disk full");
  EXPECT_EQ(m[0].retry_ms, kHelloRetryMs);
}

TEST(IngestSession, FullWriterQueueRetriesTheHelloUnlessStopping) {
  Harness h;
  h.Read(HelloLine());
  h.RefuseSubmit();
  EXPECT_EQ(h.armed(IngestTimer::kRetry), kSubmitRetry);
  EXPECT_TRUE(h.output().empty());
  h.Fire(IngestTimer::kRetry);
  ASSERT_TRUE(h.pending_hello()) << "submitted again";
  h.RefuseSubmit(/*stopping=*/true);
  const auto m = h.Of(Kind::kHelloRefused);
  ASSERT_EQ(m.size(), 1u);
  EXPECT_EQ(m[0].error, "server shutting down");
  EXPECT_EQ(m[0].retry_ms, kHelloRetryMs);
}

TEST(IngestSession, EvictionRefusesOnlyWhileAwaitingTheHello) {
  Harness waiting;
  waiting.Take(waiting.session().OnEvict());
  const auto m = waiting.Of(Kind::kHelloRefused);
  ASSERT_EQ(m.size(), 1u);
  EXPECT_EQ(m[0].error, "too many connections");
  EXPECT_EQ(m[0].retry_ms, kHelloRetryMs);

  Harness said_hello;
  said_hello.Read(HelloLine());
  said_hello.Take(said_hello.session().OnEvict());
  EXPECT_TRUE(said_hello.output().empty());
  said_hello.AnswerHello(Accepted());
  EXPECT_EQ(said_hello.Of(Kind::kHelloOk).size(), 1u);
}

TEST(IngestSession, GapsOptionReachesTheCheckAndTheAnswer) {
  Harness h;
  h.Read(HelloLine(/*gaps=*/true));
  ASSERT_TRUE(h.pending_hello());
  EXPECT_TRUE(h.pending_hello()->gaps);
  HelloCheck c = Accepted(kT0 + 100);
  HelloGaps g;
  g.first_t = kT0;
  g.gaps = {{kT0 + 10, kT0 + 20}, {kT0 + 50, kT0 + 60}};
  g.complete = true;
  c.gaps = g;
  h.AnswerHello(c);
  const auto m = h.Of(Kind::kHelloOk);
  ASSERT_EQ(m.size(), 1u);
  ASSERT_TRUE(m[0].hello_gaps);
  EXPECT_EQ(m[0].hello_gaps->first_t, kT0);
  EXPECT_EQ(m[0].hello_gaps->gaps, g.gaps);
  EXPECT_TRUE(m[0].hello_gaps->complete);

  Harness plain;
  plain.Read(HelloLine(/*gaps=*/false));
  ASSERT_TRUE(plain.pending_hello());
  EXPECT_FALSE(plain.pending_hello()->gaps);
}

// ----------------------------------------------------------- framing ---

// A stream with every kind of line: samples (LF and CRLF), a header, blank
// lines, bad lines, a duplicate, a conflict, an over-long line and a last
// line without its newline.
std::string MixedStream() {
  std::string s = HelloLine();
  s += "t,theta_x,theta_y\n";                       // line 2: header, skipped
  s += SampleLine(0);                               // 3
  s += "1700000001.0,0.5,2.0\r\n";                  // 4: CRLF
  s += "\n";                                        // 5: blank
  s += "not,a,sample\n";                            // 6: bad
  s += SampleLine(0);                               // 7: duplicate of line 3
  s += SampleLine(0, 0.75);                         // 8: conflict with line 3
  s += std::string(3000, '9') + "\n";               // 9: over-long
  for (int i = 2; i < 40; ++i) s += SampleLine(i);  // 10..47
  s += "1,2\n";                                     // 48: two fields
  s += SampleLine(40);                              // 49
  s += std::to_string(kT0 + 41) + ",0.5";           // 50: no newline, not stored
  return s;
}

struct StreamResult {
  std::vector<std::pair<std::int64_t, std::string>> errors;  // (line, error)
  ServerMessage last_ack;
  std::map<long long, Sample> stored;
  std::uint64_t accepted = 0, duplicates = 0, rejected = 0;
};

template <class Chunk>
StreamResult RunStream(const std::string& stream, Chunk chunk, std::size_t max_pending = 8192) {
  IngestSessionOptions o = Harness::Options();
  o.max_pending_samples = max_pending;
  Harness h(o);
  h.Stream(stream, chunk);
  StreamResult r;
  for (const auto& m : h.Of(Kind::kLineError)) r.errors.emplace_back(m.line, m.error);
  const auto acks = h.Of(Kind::kAck);
  EXPECT_FALSE(acks.empty());
  if (!acks.empty()) r.last_ack = acks.back();
  EXPECT_EQ(h.Of(Kind::kHelloOk).size(), 1u);
  EXPECT_TRUE(h.Of(Kind::kHelloRefused).empty());
  r.stored = h.stored;
  r.accepted = h.accepted;
  r.duplicates = h.duplicates;
  r.rejected = h.rejected;
  return r;
}

TEST(IngestSession, MixedStreamWholeGivesTheExpectedLinesAndAck) {
  const StreamResult r = RunStream(MixedStream(), [] { return std::size_t{1} << 20; });
  const std::vector<std::int64_t> want_lines = {6, 8, 9, 48};
  ASSERT_EQ(r.errors.size(), want_lines.size());
  for (std::size_t i = 0; i < want_lines.size(); ++i) {
    EXPECT_EQ(r.errors[i].first, want_lines[i]) << r.errors[i].second;
  }
  EXPECT_EQ(r.errors[1].second, "conflict: a different sample is stored at this t");
  EXPECT_EQ(r.errors[2].second,
            "line longer than " + std::to_string(kMaxSampleLineBytes) + " bytes");
  // Lines 3, 4, 10..47 and 49: 41 distinct samples, one duplicate (line 7).
  EXPECT_EQ(r.stored.size(), 41u);
  EXPECT_EQ(r.accepted, 41u);
  EXPECT_EQ(r.duplicates, 1u);
  EXPECT_EQ(r.rejected, 4u);
  EXPECT_EQ(r.last_ack.count, 42);
  EXPECT_EQ(r.last_ack.lines, 49) << "the last line has no newline: never settled";
  EXPECT_EQ(r.last_ack.t, kT0 + 40);
  EXPECT_EQ(r.stored.count(std::llround((kT0 + 41) * 1e6)), 0u);
}

void ExpectSame(const StreamResult& a, const StreamResult& b, const std::string& what) {
  EXPECT_EQ(a.errors, b.errors) << what;
  EXPECT_EQ(a.last_ack.count, b.last_ack.count) << what;
  EXPECT_EQ(a.last_ack.lines, b.last_ack.lines) << what;
  EXPECT_EQ(a.last_ack.t, b.last_ack.t) << what;
  EXPECT_EQ(a.accepted, b.accepted) << what;
  EXPECT_EQ(a.duplicates, b.duplicates) << what;
  EXPECT_EQ(a.rejected, b.rejected) << what;
  ASSERT_EQ(a.stored.size(), b.stored.size()) << what;
  for (auto ia = a.stored.begin(), ib = b.stored.begin(); ia != a.stored.end(); ++ia, ++ib) {
    EXPECT_EQ(ia->first, ib->first) << what;
    EXPECT_EQ(ia->second.theta_x_deg, ib->second.theta_x_deg) << what;
  }
}

TEST(IngestSession, FramingDoesNotDependOnHowBytesAreSplit) {
  const std::string stream = MixedStream();
  const StreamResult whole = RunStream(stream, [] { return std::size_t{1} << 20; });
  ExpectSame(whole, RunStream(stream, [] { return std::size_t{1}; }), "1 byte at a time");
  for (unsigned seed = 1; seed <= 20; ++seed) {
    std::mt19937 rng(seed);
    std::uniform_int_distribution<std::size_t> size(1, 200);
    ExpectSame(whole, RunStream(stream, [&] { return size(rng); }),
               "random chunks, seed " + std::to_string(seed));
  }
  // A small batch limit changes the batches, not the outcome.
  ExpectSame(whole,
             RunStream(
                 stream, [] { return std::size_t{7}; }, 3),
             "7-byte chunks, batch 3");
}

TEST(IngestSession, ErrorLinesNameTheirLineNumbers) {
  Harness h;
  h.Read(HelloLine());
  h.AnswerHello(Accepted());
  h.Read(SampleLine(0) + "1700000001.0,abc,2\n" + SampleLine(2) + "\n" + "x\n");
  // Line 1 is the hello; the bad lines are 3 and 6 (5 is blank).
  ASSERT_TRUE(h.batch_in_flight());
  EXPECT_TRUE(h.Of(Kind::kLineError).empty()) << "errors go out with the batch's ack";
  h.Commit();
  const auto errors = h.Of(Kind::kLineError);
  ASSERT_EQ(errors.size(), 2u);
  EXPECT_EQ(errors[0].line, 3);
  EXPECT_EQ(errors[1].line, 6);
  const auto acks = h.Of(Kind::kAck);
  ASSERT_EQ(acks.size(), 1u);
  EXPECT_EQ(acks[0].count, 2);
  EXPECT_EQ(acks[0].lines, 6);
}

TEST(IngestSession, OverlongLineIsReportedAndSkippedToItsNewline) {
  Harness h;
  h.Read(HelloLine());
  h.AnswerHello(Accepted());
  // Exactly the limit plus a CR is a line (here a bad one), not an over-long one.
  h.Read(std::string(kMaxSampleLineBytes, 'x') + "\r\n");
  // Over the limit, split over reads: never buffered, one error.
  h.Read(std::string(kMaxSampleLineBytes, '1'));
  h.Read(std::string(kMaxSampleLineBytes, '2'));
  h.Read("3\n" + SampleLine(5));
  h.Settle();
  const auto errors = h.Of(Kind::kLineError);
  ASSERT_EQ(errors.size(), 2u);
  EXPECT_EQ(errors[0].line, 2);
  EXPECT_EQ(errors[0].error.find("line longer"), std::string::npos) << errors[0].error;
  EXPECT_EQ(errors[1].line, 3);
  EXPECT_EQ(errors[1].error, "line longer than " + std::to_string(kMaxSampleLineBytes) + " bytes");
  EXPECT_EQ(h.stored.size(), 1u) << "the line after the over-long one is stored";
  EXPECT_EQ(h.Of(Kind::kAck).back().lines, 4);
}

// ---------------------------------------------------------- batching ---

TEST(IngestSession, AcksFollowTheCommitOnly) {
  Harness h;
  h.Read(HelloLine());
  h.AnswerHello(Accepted());
  h.Read(SampleLine(0) + SampleLine(1));
  ASSERT_TRUE(h.batch_in_flight());
  EXPECT_EQ(h.batch().samples.size(), 2u);
  EXPECT_EQ(h.batch().last_line, 3);
  EXPECT_TRUE(h.Of(Kind::kAck).empty()) << "nothing acked before the commit";
  // More lines while the batch is in flight wait for it.
  h.Read(SampleLine(2));
  EXPECT_TRUE(h.Of(Kind::kAck).empty());
  h.Commit();
  auto acks = h.Of(Kind::kAck);
  ASSERT_EQ(acks.size(), 1u);
  EXPECT_EQ(acks[0].count, 2);
  EXPECT_EQ(acks[0].lines, 3);
  ASSERT_TRUE(h.batch_in_flight()) << "the waiting line goes next";
  EXPECT_EQ(h.batch().samples.size(), 1u);
  h.Commit();
  acks = h.Of(Kind::kAck);
  ASSERT_EQ(acks.size(), 2u);
  EXPECT_EQ(acks[1].count, 3);
  EXPECT_EQ(acks[1].lines, 4);
  EXPECT_EQ(acks[1].t, kT0 + 2);
}

TEST(IngestSession, BadLinesAloneAreAnsweredAtOnce) {
  Harness h;
  h.Read(HelloLine());
  h.AnswerHello(Accepted());
  h.Read("bad\n\nworse\n");
  EXPECT_FALSE(h.batch_in_flight()) << "nothing to commit";
  EXPECT_EQ(h.Of(Kind::kLineError).size(), 2u);
  const auto acks = h.Of(Kind::kAck);
  ASSERT_EQ(acks.size(), 1u);
  EXPECT_EQ(acks[0].count, 0);
  EXPECT_EQ(acks[0].lines, 4);
  EXPECT_FALSE(acks[0].t);
}

TEST(IngestSession, PendingBatchIsCappedWhileOneIsInFlight) {
  IngestSessionOptions o = Harness::Options();
  o.max_pending_samples = 4;
  Harness h(o);
  h.Read(HelloLine());
  h.AnswerHello(Accepted());
  h.Read(SampleLine(0));
  ASSERT_TRUE(h.batch_in_flight());
  for (int i = 1; i <= 3; ++i) {
    h.Read(SampleLine(i));
    EXPECT_TRUE(h.session().WantsInput()) << i;
  }
  h.Read("bad\n");  // the 4th pending line: a bad one counts too
  EXPECT_FALSE(h.session().WantsInput()) << "backpressure: the pending batch is full";
  h.Commit();
  EXPECT_TRUE(h.session().WantsInput());
  ASSERT_TRUE(h.batch_in_flight());
  EXPECT_EQ(h.batch().samples.size(), 3u);
  EXPECT_EQ(h.batch().errors.size(), 1u);
  h.Commit();
  EXPECT_EQ(h.batch_sizes, (std::vector<std::size_t>{1, 4}));
  EXPECT_EQ(h.Of(Kind::kAck).back().lines, 6);
}

TEST(IngestSession, FullWriterQueueKeepsTheBatchAndRetries) {
  Harness h;
  h.Read(HelloLine());
  h.AnswerHello(Accepted());
  h.Read(SampleLine(0) + SampleLine(1));
  h.RefuseSubmit();
  EXPECT_FALSE(h.batch_in_flight());
  EXPECT_EQ(h.armed(IngestTimer::kRetry), kSubmitRetry);
  EXPECT_FALSE(h.session().WantsInput());
  h.Fire(IngestTimer::kRetry);
  ASSERT_TRUE(h.batch_in_flight());
  EXPECT_EQ(h.batch().samples.size(), 2u);
  h.Commit();
  EXPECT_EQ(h.Of(Kind::kAck).back().count, 2);
}

TEST(IngestSession, StorageFailureKeepsTheBatchBusyThenAcks) {
  Harness h;
  h.Read(HelloLine());
  h.AnswerHello(Accepted());
  h.Read(SampleLine(0) + SampleLine(1));
  h.Read(SampleLine(2));  // waits behind the batch in flight
  h.FailBatch(core::Error{core::ErrorCode::kSqliteIoerr, "disk I/O error"});
  auto busy = h.Of(Kind::kBusy);
  ASSERT_EQ(busy.size(), 1u);
  EXPECT_EQ(busy[0].retry_ms, kStorageRetryInitial.count());
  EXPECT_TRUE(h.Of(Kind::kAck).empty());
  EXPECT_TRUE(h.Of(Kind::kLineError).empty()) << "no line is rejected for a storage failure";
  EXPECT_FALSE(h.session().WantsInput()) << "nothing more is read while storage fails";
  EXPECT_EQ(h.armed(IngestTimer::kRetry), kStorageRetryInitial);
  h.Fire(IngestTimer::kRetry);
  ASSERT_TRUE(h.batch_in_flight());
  EXPECT_EQ(h.batch().samples.size(), 3u) << "the kept batch and the line behind it";
  h.FailBatch(core::Error{core::ErrorCode::kSqliteIoerr, "disk I/O error"});
  EXPECT_EQ(h.armed(IngestTimer::kRetry), 2 * kStorageRetryInitial) << "backoff doubles";
  h.Fire(IngestTimer::kRetry);
  h.Commit();
  const auto acks = h.Of(Kind::kAck);
  ASSERT_EQ(acks.size(), 1u);
  EXPECT_EQ(acks[0].count, 3);
  EXPECT_EQ(acks[0].lines, 4);
  EXPECT_TRUE(h.session().WantsInput()) << "reading resumes after the commit";
}

TEST(IngestSession, FinalFailureAnswersEveryLineAndCloses) {
  Harness h;
  h.Read(HelloLine());
  h.AnswerHello(Accepted());
  h.Read(SampleLine(0) + "bad\n" + SampleLine(1));
  h.FailBatch(core::Error{core::ErrorCode::kRunNotActive, "run 7 is finished"});
  const auto errors = h.Of(Kind::kLineError);
  ASSERT_EQ(errors.size(), 3u);
  EXPECT_EQ(errors[0].line, 2);
  EXPECT_EQ(errors[0].error, "not stored: run 7 is finished");
  EXPECT_EQ(errors[1].line, 3);
  EXPECT_EQ(errors[2].line, 4);
  EXPECT_TRUE(h.Of(Kind::kAck).empty());
  EXPECT_TRUE(h.session().InputStopped());
  EXPECT_EQ(h.session().close(), IngestSession::Close::kAfterInput);
}

// ---------------------------------------------------- end of a stream ---

TEST(IngestSession, EofCommitsCompleteLinesThenCloses) {
  Harness h;
  h.Read(HelloLine());
  h.AnswerHello(Accepted());
  h.Read(SampleLine(0));
  ASSERT_TRUE(h.batch_in_flight());
  h.Read(SampleLine(1) + std::to_string(kT0 + 2) + ",0.5,2");  // a partial last line
  h.Eof();
  EXPECT_EQ(h.session().close(), IngestSession::Close::kNo) << "a batch is still in flight";
  h.Settle();
  EXPECT_EQ(h.stored.size(), 2u);
  EXPECT_EQ(h.Of(Kind::kAck).back().lines, 3);
  EXPECT_EQ(h.session().close(), IngestSession::Close::kAfterInput);
}

TEST(IngestSession, ShutdownDuringTheHelloCheckStillStoresWhatCame) {
  Harness h;
  h.Read(HelloLine() + SampleLine(0) + SampleLine(1));
  h.Take(h.session().OnShutdown());
  EXPECT_EQ(h.session().close(), IngestSession::Close::kNo) << "the hello is still checked";
  h.AnswerHello(Accepted());
  ASSERT_TRUE(h.batch_in_flight()) << "the lines read with the hello";
  EXPECT_FALSE(h.session().WantsInput());
  h.Commit();
  EXPECT_EQ(h.Of(Kind::kAck).back().count, 2);
  EXPECT_EQ(h.session().close(), IngestSession::Close::kAfterInput);
}

TEST(IngestSession, IdleTimeoutEndsTheStream) {
  IngestSessionOptions o = Harness::Options();
  o.idle_timeout = 1500ms;
  Harness h(o);
  h.Read(HelloLine());
  EXPECT_FALSE(h.armed(IngestTimer::kIdle)) << "the idle timeout is for the data phase";
  h.AnswerHello(Accepted());
  h.Read(SampleLine(0));
  EXPECT_FALSE(h.armed(IngestTimer::kIdle)) << "input cancels it";
  h.Commit();
  h.Take(h.session().OnReadStarted());  // the transport waits for more
  EXPECT_EQ(h.armed(IngestTimer::kIdle), 1500ms);
  h.Fire(IngestTimer::kIdle);
  EXPECT_TRUE(h.session().InputStopped());
  h.Take(h.session().OnReceived(""));  // the cancelled read returns
  EXPECT_EQ(h.session().close(), IngestSession::Close::kAfterInput);
  EXPECT_EQ(h.Of(Kind::kAck).size(), 1u);
}

TEST(IngestSession, StaleTimersAreIgnored) {
  Harness h;
  h.Read(HelloLine());
  // The hello deadline was cancelled by the hello line: a late expiry does nothing.
  h.Take(h.session().OnTimer(IngestTimer::kHello));
  h.Take(h.session().OnTimer(IngestTimer::kIdle));
  EXPECT_TRUE(h.output().empty());
  ASSERT_TRUE(h.pending_hello());
  h.AnswerHello(Accepted());
  EXPECT_EQ(h.Of(Kind::kHelloOk).size(), 1u);
}

}  // namespace
}  // namespace servodrift::server
