// The nightly acceptance report (see reports/nightly.h).
#include "reports/nightly.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <system_error>
#include <utility>

#include "reports/report_from_store.h"
#include "storage/ingest_writer.h"
#include "storage/store.h"
#include "storage/store_access.h"

namespace servodrift::server {
namespace {

namespace fs = std::filesystem;

constexpr auto kRetryInterval = std::chrono::milliseconds(100);
constexpr auto kMaxSubmitWait = std::chrono::minutes(1);  // of full writer queue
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

std::time_t NextReportTime(std::time_t now, int hour, int minute, const LabTimeZone& zone) {
  return static_cast<std::time_t>(zone.NextWallClock(static_cast<std::int64_t>(now), hour, minute));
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
    const std::time_t next = NextReportTime(now, options_.hour, options_.minute, options_.zone);
    spdlog::info("next nightly report at {}", options_.zone.Format(static_cast<double>(next)));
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
    req.timezone = options_.zone.name();
    return MakeReport(r, req);
  };
  std::unique_ptr<StoreReader> reader;  // opened for this report, closed after it
  auto built = ReadStore(*writer_, reader, build);
  if (!built) return built.error();
  auto spec = std::make_shared<const ReportSpec>(std::move(built).value());

  // Save through the writer, retrying while its queue is full, until Stop().
  WriteWait wait;
  wait.max_wait = kMaxSubmitWait;
  wait.retry = kRetryInterval;
  wait.pause = [this](std::chrono::milliseconds d) {
    std::unique_lock lock(mu_);
    return cv_.wait_for(lock, d, [this] { return stopping_; });
  };
  auto saved = WriteAndWait<std::int64_t>(
      *writer_, [spec](Store& s) { return s.SaveReport(*spec); }, wait);
  if (!saved) {
    if (saved.error().code == core::ErrorCode::kStopped) {
      return core::Error{core::ErrorCode::kStopped, "stopping: the nightly report was not saved"};
    }
    return saved.error();
  }

  NightlyResult out;
  out.report_id = *saved;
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
  // Models whose fleet control charts fire a rule (reports/model_spc.h).
  const nlohmann::json ooc = summary.value("out_of_control_models", nlohmann::json::array());
  if (ooc.is_array() && !ooc.empty()) {
    spdlog::warn("nightly report {}: out of control: {}", out.report_id, ooc.dump());
  }
  out.out_of_control_models = ooc.is_array() ? ooc.size() : 0;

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
