// The ingest protocol of one connection, without a socket (see
// ingest/ingest_session.h).
#include "ingest/ingest_session.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <iterator>
#include <utility>

#include "net/auth_limiter.h"

namespace servodrift::server {
namespace {

std::string OverlongLineError() {
  return "line longer than " + std::to_string(kMaxSampleLineBytes) + " bytes";
}

std::string_view StripCr(std::string_view line) {
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  return line;
}

void SortByLine(std::vector<LineError>& errors) {
  std::sort(errors.begin(), errors.end(),
            [](const LineError& x, const LineError& y) { return x.line < y.line; });
}

}  // namespace

std::size_t EditDistance(std::string_view a, std::string_view b, std::size_t cap) {
  const std::size_t diff = a.size() > b.size() ? a.size() - b.size() : b.size() - a.size();
  if (diff > cap) return cap + 1;
  std::vector<std::size_t> row(b.size() + 1);
  for (std::size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    std::size_t diag = row[0];
    row[0] = i;
    std::size_t best = row[0];
    for (std::size_t j = 1; j <= b.size(); ++j) {
      const std::size_t up = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diag + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diag = up;
      best = std::min(best, row[j]);
    }
    if (best > cap) return cap + 1;
  }
  return std::min(row[b.size()], cap + 1);
}

HelloCheck CheckHello(Store& store, const Hello& h, bool auto_create_gyros) {
  HelloCheck out;
  StoreReader& reader = store.reader();
  std::int64_t run_id = 0;
  if (h.run) {
    auto ok = reader.CheckRunToken(*h.run, h.token);
    if (!ok) {
      out.failed = ok.error();
      return out;
    }
    // One message for a wrong token and an unknown run: ids cannot be probed.
    if (!*ok) {
      out.bad_token = true;
      out.refused = "unknown run or wrong token";
      return out;
    }
    auto run = reader.GetRun(*h.run);
    if (!run) {
      out.failed = run.error();
      return out;
    }
    if (run->status != RunStatus::kActive) {
      out.refused = "run " + std::to_string(*h.run) + " is " +
                    std::string(RunStatusName(run->status)) + ", not active";
      return out;
    }
    run_id = *h.run;
  } else {
    auto ok = reader.CheckTableToken(h.table, h.token);
    if (!ok) {
      out.failed = ok.error();
      return out;
    }
    if (!*ok) {
      out.bad_token = true;
      out.refused = "unknown table or wrong token";
      return out;
    }
    if (!h.new_gyro && !auto_create_gyros) {
      auto gyro = reader.GetGyro(h.gyro);
      if (!gyro && gyro.error().code != core::ErrorCode::kNotFound) {
        out.failed = gyro.error();
        return out;
      }
      if (!gyro) {
        auto serials = reader.ListGyroSerials();
        if (!serials) {
          out.failed = serials.error();
          return out;
        }
        constexpr std::size_t kMaxTypo = 2, kMaxShown = 5;
        std::vector<std::pair<std::size_t, std::string>> close;
        for (const std::string& s : *serials) {
          const std::size_t d = EditDistance(h.gyro, s, kMaxTypo);
          if (d <= kMaxTypo) close.emplace_back(d, s);
        }
        std::stable_sort(close.begin(), close.end(),
                         [](const auto& x, const auto& y) { return x.first < y.first; });
        std::string msg = std::string("unknown gyro serial '") + h.gyro.substr(0, 128) + "'";
        if (!close.empty()) {
          msg += " (known serials close to it: ";
          for (std::size_t i = 0; i < close.size() && i < kMaxShown; ++i) {
            msg += (i == 0 ? "" : ", ") + close[i].second;
          }
          msg += ")";
        }
        msg += "; a new gyro needs \"new_gyro\": true in the hello (feed --new-gyro)";
        out.refused = std::move(msg);
        return out;
      }
    }
    auto id = store.OpenOrResumeRun(h.table, h.gyro, &out.created);
    if (!id) {
      out.failed = id.error();
      return out;
    }
    run_id = *id;
  }
  auto last = reader.LastSampleTime(run_id);
  if (!last) {
    out.failed = last.error();
    return out;
  }
  out.last_t = *last;
  if (h.gaps) {
    auto g = reader.ListGaps(run_id, kMaxHelloGaps);
    if (!g) {
      out.failed = g.error();
      return out;
    }
    HelloGaps hg;
    hg.first_t = g->first_t;
    for (const Gap& x : g->gaps) hg.gaps.emplace_back(x.from_s, x.to_s);
    hg.complete = !g->truncated;
    if (g->truncated) hg.through_t = g->complete_through_t;
    out.gaps = std::move(hg);
  }
  out.run = run_id;
  return out;
}

IngestSession::IngestSession(IngestSessionOptions options) : options_(std::move(options)) {}

// ------------------------------------------------------------ helpers ---

void IngestSession::Send(IngestActions& a, std::string_view text) {
  a.send += text;
  a.send.push_back('\n');
}

void IngestSession::Arm(IngestActions& a, IngestTimer t, std::chrono::milliseconds after) {
  const auto i = static_cast<std::size_t>(t);
  armed_[i] = true;
  a.timers[i] = {IngestActions::TimerChange::Kind::kArm, after};
}

void IngestSession::Cancel(IngestActions& a, IngestTimer t) {
  const auto i = static_cast<std::size_t>(t);
  if (!armed_[i] && a.timers[i].kind == IngestActions::TimerChange::Kind::kNone) return;
  armed_[i] = false;
  a.timers[i] = {IngestActions::TimerChange::Kind::kCancel, {}};
}

// ------------------------------------------------------------- events ---

IngestActions IngestSession::Start() {
  IngestActions a;
  Arm(a, IngestTimer::kHello, options_.hello_timeout);
  return a;
}

IngestActions IngestSession::OnReadStarted() {
  IngestActions a;
  if (phase_ == Phase::kData && !refused_) Arm(a, IngestTimer::kIdle, options_.idle_timeout);
  return a;
}

IngestActions IngestSession::OnReceived(std::string_view bytes) {
  IngestActions a;
  if (refused_) return a;  // closing: input is ignored
  if (phase_ == Phase::kData) Cancel(a, IngestTimer::kIdle);
  if (!bytes.empty()) {
    switch (phase_) {
      case Phase::kHello:
        ConsumeHello(a, bytes);
        break;
      case Phase::kHelloPending:  // the transport does not read then; kept for the data phase
        carry_.append(bytes);
        break;
      case Phase::kData:
        ConsumeData(bytes);
        break;
    }
  }
  Pump(a);
  return a;
}

IngestActions IngestSession::OnEof() {
  IngestActions a;
  if (phase_ == Phase::kData) Cancel(a, IngestTimer::kIdle);
  eof_ = true;
  partial_.clear();
  Pump(a);
  return a;
}

IngestActions IngestSession::OnTimer(IngestTimer timer) {
  IngestActions a;
  const auto i = static_cast<std::size_t>(timer);
  if (!armed_[i]) return a;
  armed_[i] = false;
  switch (timer) {
    case IngestTimer::kHello:
      if (phase_ == Phase::kHello && !refused_) {
        spdlog::info("ingest {}: no hello within {} ms; closing", options_.peer,
                     options_.hello_timeout.count());
        RefuseHello(a, "timeout", "timeout waiting for the hello");
      }
      break;
    case IngestTimer::kIdle:
      if (phase_ == Phase::kData) {
        spdlog::info("ingest {}: run {}: idle for {} ms; closing", options_.peer, run_id_,
                     options_.idle_timeout.count());
        StopInput();
      }
      break;
    case IngestTimer::kRetry:
      if (phase_ == Phase::kHelloPending && hello_) {
        a.check_hello = hello_;  // the writer queue was full: once more
        return a;
      }
      retry_armed_ = false;
      break;
  }
  Pump(a);
  return a;
}

IngestActions IngestSession::OnShutdown() {
  IngestActions a;
  StopInput();
  Pump(a);
  return a;
}

IngestActions IngestSession::OnEvict() {
  IngestActions a;
  if (phase_ != Phase::kHello || refused_) return a;
  RefuseHello(a, "evicted", "too many connections", kHelloRetryMs);
  return a;
}

IngestActions IngestSession::OnSubmitRefused(bool server_stopping) {
  IngestActions a;
  if (phase_ == Phase::kHelloPending) {
    // Writer queue full (or stopping): retry unless the server is going down.
    if (server_stopping) {
      RefuseHello(a, "shutdown", "server shutting down", kHelloRetryMs);
    } else {
      Arm(a, IngestTimer::kRetry, kSubmitRetry);
    }
    return a;
  }
  if (!in_flight_) return a;
  // Writer queue full: keep the batch (in front of anything read since),
  // stop reading, retry shortly.
  RequeueInFlight();
  retry_armed_ = true;
  Arm(a, IngestTimer::kRetry, kSubmitRetry);
  Pump(a);
  return a;
}

// -------------------------------------------------------------- hello ---

void IngestSession::ConsumeHello(IngestActions& a, std::string_view data) {
  const std::size_t nl = data.find('\n');
  if (nl == std::string_view::npos) {
    partial_.append(data);
    if (partial_.size() > kMaxHelloBytes + 1) {
      RefuseHello(a, "malformed", "hello longer than " + std::to_string(kMaxHelloBytes) + " bytes");
    }
    return;
  }
  partial_.append(data.substr(0, nl));
  carry_.assign(data.substr(nl + 1));
  std::string line = std::move(partial_);
  partial_.clear();
  processed_lines_ = submitted_lines_ = 1;
  Cancel(a, IngestTimer::kHello);
  HandleHello(a, StripCr(line));
}

void IngestSession::HandleHello(IngestActions& a, std::string_view line) {
  // No longer waiting for the hello line, whatever comes of it.
  phase_ = Phase::kHelloPending;
  core::Result<Hello> hello = ParseHello(line);
  if (!hello) return RefuseHello(a, "malformed", hello.error().message);
  if (AuthFailureLimiter* limiter = options_.auth_limiter) {
    if (auto wait = limiter->Blocked(options_.address)) {
      a.auth_rate_limited = true;
      return RefuseHello(a, "rate_limited", "too many failed authentications from this address",
                         wait->count());
    }
  }
  hello_ = std::move(hello).value();
  a.check_hello = hello_;
}

IngestActions IngestSession::OnHelloChecked(const HelloCheck& check, const Status& commit) {
  IngestActions a;
  hello_.reset();
  if (refused_) return a;
  // A failure of the store is temporary for the client: it is told to come
  // back, never that its hello is wrong. Anything else (an invalid gyro
  // serial, say) is final, with the reason.
  if (!commit || check.failed) {
    const core::Error& e = !commit ? commit.error() : *check.failed;
    spdlog::error("ingest {}: hello failed: {}", options_.peer, e.message);
    if (IsStorageFailure(e)) {
      RefuseHello(a, "storage", "storage unavailable: " + e.message, kHelloRetryMs);
    } else {
      RefuseHello(a, "error", e.message);
    }
    return a;
  }
  if (check.bad_token) {
    a.auth_bad_token = true;
    if (options_.auth_limiter != nullptr) options_.auth_limiter->Failure(options_.address);
  }
  if (check.refused || !check.run) {
    RefuseHello(a, "refused", check.refused.value_or("refused"));
    return a;
  }
  run_id_ = *check.run;
  spdlog::info("ingest {}: streaming into run {}{}", options_.peer, run_id_,
               check.created ? " (created)" : "");
  Send(a, FormatHelloOk(run_id_, check.last_t, check.gaps ? &*check.gaps : nullptr));
  phase_ = Phase::kData;
  std::string rest = std::move(carry_);
  carry_.clear();
  ConsumeData(rest);
  Pump(a);
  return a;
}

void IngestSession::RefuseHello(IngestActions& a, std::string_view kind, const std::string& reason,
                                std::optional<std::int64_t> retry_ms) {
  a.hello_refused = true;
  a.hello_refused_reason = kind;
  spdlog::info("ingest {}: hello refused: {}", options_.peer, reason);
  Send(a, FormatHelloRefused(reason, retry_ms));
  refused_ = true;
  fatal_ = true;
  StopInput();
  for (IngestTimer t : {IngestTimer::kHello, IngestTimer::kIdle, IngestTimer::kRetry}) {
    Cancel(a, t);
  }
}

// --------------------------------------------------------------- data ---

void IngestSession::ConsumeData(std::string_view data) {
  while (!data.empty()) {
    const std::size_t nl = data.find('\n');
    if (nl == std::string_view::npos) {
      if (!discarding_) {
        partial_.append(data);
        // +1: a CR before the newline does not count.
        if (partial_.size() > kMaxSampleLineBytes + 1) {
          discarding_ = true;
          partial_.clear();
        }
      }
      return;
    }
    const std::int64_t line_no = ++processed_lines_;
    if (discarding_) {
      discarding_ = false;
      pending_.errors.push_back({line_no, OverlongLineError()});
    } else if (partial_.empty()) {
      HandleLine(line_no, StripCr(data.substr(0, nl)));
    } else {
      partial_.append(data.substr(0, nl));
      HandleLine(line_no, StripCr(partial_));
      partial_.clear();
    }
    data.remove_prefix(nl + 1);
  }
}

void IngestSession::HandleLine(std::int64_t line_no, std::string_view line) {
  Sample s;
  ParsedLine p = ParseSampleLine(line, s);
  switch (p.kind) {
    case LineKind::kSample:
      pending_.samples.push_back(s);
      pending_.lines.push_back(line_no);
      break;
    case LineKind::kSkip:
      break;
    case LineKind::kError:
      pending_.errors.push_back({line_no, std::move(p.error)});
      break;
  }
}

// Decides what to do next; called at the end of every event.
void IngestSession::Pump(IngestActions& a) {
  if (phase_ != Phase::kData || refused_) return;
  if (!fatal_ && !in_flight_ && !retry_armed_) {
    if (!pending_.samples.empty()) {
      SubmitPending(a);
    } else if (!pending_.errors.empty() || (finishing() && processed_lines_ > submitted_lines_)) {
      FlushUncommitted(a);
    }
  }
}

bool IngestSession::WantsInput() const {
  switch (phase_) {
    case Phase::kHello:
      return !finishing() && !refused_;
    case Phase::kHelloPending:
      return false;
    case Phase::kData:
      break;
  }
  // While storage fails, nothing more is read until the kept batch commits:
  // what a connection holds stays bounded by max_pending_samples.
  return !finishing() && !retry_armed_ && storage_backoff_.count() == 0 &&
         pending_.size() < options_.max_pending_samples;
}

IngestSession::Close IngestSession::close() const {
  if (refused_) return Close::kNow;
  switch (phase_) {
    case Phase::kHello:
      return finishing() ? Close::kNow : Close::kNo;
    case Phase::kHelloPending:
      return Close::kNo;
    case Phase::kData:
      break;
  }
  if (finishing() && !in_flight_ && !retry_armed_ && (fatal_ || pending_.size() == 0)) {
    return Close::kAfterInput;
  }
  return Close::kNo;
}

// ------------------------------------------------------------ batches ---

void IngestSession::SubmitPending(IngestActions& a) {
  in_flight_ = std::make_shared<IngestBatch>(std::move(pending_));
  pending_ = IngestBatch{};
  in_flight_->last_line = processed_lines_;
  in_flight_submitted_before_ = submitted_lines_;
  submitted_lines_ = processed_lines_;
  a.submit = in_flight_;
}

IngestActions IngestSession::OnBatchDone(const std::optional<core::Result<InsertResult>>& result,
                                         const Status& commit) {
  IngestActions a;
  if (!in_flight_) return a;
  std::optional<core::Error> failure;
  if (!commit) {
    failure = commit.error();
  } else if (!result) {
    failure = core::Error{core::ErrorCode::kInternal, "write did not run"};
  } else if (!*result) {
    failure = result->error();
  }
  if (failure) {
    // A failure of the store is retried, never rejected per line; anything
    // else (the run finished or gone, a corrupt block) is final.
    if (IsStorageFailure(*failure)) {
      RetryBatch(a, *failure);
    } else {
      FailBatch(a, failure->message);
    }
    Pump(a);
    return a;
  }
  std::shared_ptr<IngestBatch> done = std::move(in_flight_);
  IngestBatch& b = *done;
  storage_backoff_ = std::chrono::milliseconds(0);
  const InsertResult& res = result->value();
  std::vector<LineError> errors = std::move(b.errors);
  for (const auto* list : {&res.invalid, &res.conflicts}) {
    for (const RejectedSample& x : *list) errors.push_back({b.lines.at(x.index), x.reason});
  }
  SortByLine(errors);
  a.samples_accepted += static_cast<std::uint64_t>(res.accepted);
  a.samples_duplicate += static_cast<std::uint64_t>(res.duplicates);
  a.samples_rejected += errors.size();
  a.samples_invalid += res.invalid.size();
  a.samples_conflict += res.conflicts.size();
  count_ += res.accepted + res.duplicates;
  if (res.newest_t_s && (!newest_t_ || *res.newest_t_s > *newest_t_)) newest_t_ = res.newest_t_s;
  SendErrorsAndAck(a, errors, b.last_line);
  Pump(a);
  return a;
}

// Syntax errors with no samples to commit: reported at once, with an ack
// that only advances `lines`.
void IngestSession::FlushUncommitted(IngestActions& a) {
  std::vector<LineError> errors = std::move(pending_.errors);
  pending_ = IngestBatch{};
  a.samples_rejected += errors.size();
  submitted_lines_ = processed_lines_;
  SendErrorsAndAck(a, errors, processed_lines_);
}

void IngestSession::SendErrorsAndAck(IngestActions& a, const std::vector<LineError>& errors,
                                     std::int64_t lines) {
  for (const LineError& e : errors) Send(a, FormatLineError(e.error, e.line));
  Send(a, FormatAck(newest_t_, count_, lines));
}

// The batch in flight goes back in front of the lines read meanwhile, its
// lines unsubmitted again.
void IngestSession::RequeueInFlight() {
  IngestBatch b = std::move(*in_flight_);
  in_flight_.reset();
  const auto append = [](auto& to, auto& from) {
    to.insert(to.end(), std::make_move_iterator(from.begin()), std::make_move_iterator(from.end()));
  };
  append(b.samples, pending_.samples);
  append(b.lines, pending_.lines);
  append(b.errors, pending_.errors);
  pending_ = std::move(b);
  submitted_lines_ = in_flight_submitted_before_;
}

// The batch met a storage failure: nothing of it was stored. It goes back in
// front of the lines read while it was in flight, the client is told
// {"busy":…}, input stops until it commits (WantsInput), and it is submitted
// again after a backoff — until it commits or the connection ends, its lines
// unacked (the client resends them on its next connection).
void IngestSession::RetryBatch(IngestActions& a, const core::Error& e) {
  RequeueInFlight();
  storage_backoff_ = storage_backoff_.count() == 0
                         ? kStorageRetryInitial
                         : std::min(storage_backoff_ * 2, kStorageRetryMax);
  spdlog::warn("ingest {}: run {}: {} samples not stored yet ({}); retrying in {} ms",
               options_.peer, run_id_, pending_.samples.size(), e.message,
               storage_backoff_.count());
  Send(a,
       FormatBusy((IsStorageFailure(e) ? "storage unavailable: " : "not stored yet: ") + e.message,
                  storage_backoff_.count()));
  retry_armed_ = true;
  Arm(a, IngestTimer::kRetry, storage_backoff_);
}

// The batch cannot be stored (the run is not active any more, or gone):
// every one of its lines gets an error line, then the connection closes.
void IngestSession::FailBatch(IngestActions& a, const std::string& why) {
  std::shared_ptr<IngestBatch> failed = std::move(in_flight_);
  const IngestBatch& b = *failed;
  spdlog::warn("ingest {}: run {}: batch of {} samples not stored: {}", options_.peer, run_id_,
               b.samples.size(), why);
  const std::string error = "not stored: " + why;
  std::vector<LineError> all = b.errors;
  for (std::int64_t line : b.lines) all.push_back({line, error});
  SortByLine(all);
  for (const LineError& e : all) Send(a, FormatLineError(e.error, e.line));
  fatal_ = true;
  pending_ = IngestBatch{};
  StopInput();
}

}  // namespace servodrift::server
