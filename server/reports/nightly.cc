// The nightly acceptance report (see reports/nightly.h).
#include "reports/nightly.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <future>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <system_error>
#include <utility>

#include "reports/report_from_store.h"
#include "storage/ingest_writer.h"
#include "storage/store.h"

namespace servodrift::server {
namespace {

namespace fs = std::filesystem;

constexpr auto kRetryInterval = std::chrono::milliseconds(100);
constexpr int kMaxSubmitAttempts = 600;  // 100 ms apart: a minute of full queue
// Longest single sleep of the timer, so that a step of the wall clock is
// noticed within a minute.
constexpr double kMaxSleepS = 60;

// Writes `text` to dir/name through a temporary file and a rename.
core::Result<std::monostate> WriteAtomically(const fs::path& dir, const std::string& name,
                                             const std::string& text) {
  const fs::path tmp = dir / (name + ".tmp");
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    out << text;
    out.close();
    if (!out) return core::Error{core::ErrorCode::kIoError, "cannot write " + tmp.string()};
  }
  std::error_code ec;
  fs::rename(tmp, dir / name, ec);
  if (ec) {
    fs::remove(tmp, ec);
    return core::Error{core::ErrorCode::kIoError,
                       "cannot rename " + tmp.string() + ": " + ec.message()};
  }
  return std::monostate{};
}

}  // namespace

std::time_t NextReportTime(std::time_t now, int hour, int minute) {
  std::tm local{};
  localtime_r(&now, &local);
  // Today's hh:mm, else tomorrow's (the day after covers a DST change that
  // mktime resolves to a time not after `now`).
  for (int day = 0; day < 3; ++day) {
    std::tm c = local;
    c.tm_mday += day;
    c.tm_hour = hour;
    c.tm_min = minute;
    c.tm_sec = 0;
    c.tm_isdst = -1;
    const std::time_t t = std::mktime(&c);
    if (t != static_cast<std::time_t>(-1) && t > now) return t;
  }
  return now + 86400;  // mktime failed: try again in a day
}

NightlyReporter::NightlyReporter(NightlyOptions options, IngestWriter* writer)
    : options_(std::move(options)), writer_(writer) {
  if (!options_.now) options_.now = [] { return NowUnixSeconds(); };
}

NightlyReporter::~NightlyReporter() { Stop(); }

void NightlyReporter::Start() {
  std::lock_guard lock(mu_);
  if (started_ || stopping_) return;
  started_ = true;
  thread_ = std::thread([this] { Loop(); });
}

void NightlyReporter::Stop() {
  {
    std::lock_guard lock(mu_);
    stopping_ = true;
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void NightlyReporter::Loop() {
  std::unique_lock lock(mu_);
  while (!stopping_) {
    const auto now = static_cast<std::time_t>(std::floor(options_.now()));
    const std::time_t next = NextReportTime(now, options_.hour, options_.minute);
    std::tm local{};
    char when[32] = "?";
    if (localtime_r(&next, &local) != nullptr) {
      std::strftime(when, sizeof when, "%Y-%m-%d %H:%M %Z", &local);
    }
    spdlog::info("next nightly report at {}", when);
    for (;;) {
      if (stopping_) return;
      const double left = static_cast<double>(next) - options_.now();
      if (left <= 0) break;
      cv_.wait_for(lock, std::chrono::duration<double>(std::min(left, kMaxSleepS)));
    }
    lock.unlock();
    auto made = RunNow();
    if (!made) spdlog::error("nightly report failed: {}", made.error().message);
    lock.lock();
  }
}

core::Result<NightlyResult> NightlyReporter::RunNow() {
  std::lock_guard run_lock(run_mu_);
  const double now = options_.now();

  // Build on a reader connection (the writer's own one for ":memory:").
  const auto build = [&](StoreReader& r) -> core::Result<ReportSpec> {
    auto last = LastNightlyUntil(r);
    if (!last) return last.error();
    ReportRequest req;
    req.kind = "nightly";
    req.until = now;
    req.since = std::min(last->value_or(0.0), now);  // a clock stepped back: empty
    req.generated_at = now;
    req.figure_points = options_.figure_points;
    return MakeReport(r, req);
  };
  std::optional<core::Result<ReportSpec>> built;
  const std::string& path = writer_->db_path();
  if (path.empty() || path == ":memory:") {
    writer_->WithStore([&](Store& s) { built.emplace(build(s.reader())); });
  } else {
    auto reader = StoreReader::Open(path);
    if (!reader) return reader.error();
    built.emplace(build(**reader));
  }
  if (!*built) return built->error();
  auto spec = std::make_shared<const ReportSpec>(std::move(*built).value());

  // Save through the writer, retrying while its queue is full.
  auto saved = std::make_shared<std::optional<core::Result<std::int64_t>>>();
  auto committed = std::make_shared<std::promise<Status>>();
  std::future<Status> commit = committed->get_future();
  for (int attempt = 0;; ++attempt) {
    if (writer_->TrySubmit([spec, saved](Store& s) { saved->emplace(s.SaveReport(*spec)); },
                           [committed](const Status& c) { committed->set_value(c); })) {
      break;
    }
    if (attempt + 1 >= kMaxSubmitAttempts) {
      return core::Error{core::ErrorCode::kQueueFull, "the writer refused the nightly report"};
    }
    std::unique_lock lock(mu_);
    if (cv_.wait_for(lock, kRetryInterval, [this] { return stopping_; })) {
      return core::Error{core::ErrorCode::kStopped, "stopping: the nightly report was not saved"};
    }
  }
  const Status c = commit.get();
  if (!c) return c.error();
  if (!*saved) return core::Error{core::ErrorCode::kInternal, "the save did not run"};
  if (!**saved) return (*saved)->error();

  NightlyResult out;
  out.report_id = ***saved;
  out.since = spec->since;
  out.until = spec->until;
  nlohmann::json summary = nlohmann::json::parse(spec->json, nullptr, false);
  summary = summary.is_object() ? summary.value("summary", nlohmann::json::object())
                                : nlohmann::json::object();
  out.campaigns = summary.value("campaigns", std::int64_t{0});
  spdlog::info(
      "nightly report {}: {} campaigns ({} pass, {} marginal, {} fail, {} not evaluated; "
      "{} with warnings) evaluated in [{:.3f}, {:.3f})",
      out.report_id, out.campaigns, summary.value("pass", 0), summary.value("marginal", 0),
      summary.value("fail", 0), summary.value("not_evaluated", 0),
      summary.value("with_warnings", 0), out.since, out.until);

  if (!options_.reports_dir.empty()) {
    const fs::path dir(options_.reports_dir);
    std::error_code ec;
    fs::create_directories(dir, ec);
    if (ec)
      return core::Error{core::ErrorCode::kIoError,
                         "cannot create " + dir.string() + ": " + ec.message()};
    const std::string base = "report-" + std::to_string(out.report_id);
    auto j = WriteAtomically(dir, base + ".json", spec->json);
    if (!j) return j.error();
    auto h = WriteAtomically(dir, base + ".html", spec->html);
    if (!h) return h.error();
  }
  return out;
}

}  // namespace servodrift::server
