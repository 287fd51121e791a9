// The scheduler's lifecycle duties (server/campaigns/scheduler.cc,
// Housekeep) with an injected wall clock, on a real database file: the idle
// timeout ends an incomplete campaign as insufficient_data with its gaps,
// and deleted runs are purged only after the retention grace period.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <functional>
#include <future>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "campaigns/scheduler.h"
#include "metrics/metrics.h"
#include "storage/ingest_writer.h"
#include "storage/store.h"
#include "support/temp_dir.h"
#include "support/writer_apply.h"

namespace servodrift::server {
namespace {

using nlohmann::json;
using servodrift::test_support::TempDir;

constexpr double kH = 3600.0;
constexpr double kDay = 86400.0;
constexpr double kGapEdgeTolS = 11;  // a gap's edge: one sample interval (0.1 Hz) and 1 s
constexpr auto kWait = std::chrono::seconds(20);

class SchedulerLifecycleTest : public ::testing::Test {
 protected:
  void SetUp() override {
    t0_ = std::floor(NowUnixSeconds() / kH) * kH - 3 * kDay;
    clock_.store(NowUnixSeconds());
    path_ = dir_.file("life.db");
    auto store = Store::Open(path_);
    ASSERT_TRUE(store.ok()) << store.error().message;
    ASSERT_TRUE((*store)->CreateTable("T1", 45.5).ok());
    writer_ = std::make_unique<IngestWriter>(std::move(store).value(), &metrics_);
  }
  void TearDown() override {
    if (scheduler_) scheduler_->Stop();
    if (writer_) writer_->Stop();
  }

  void StartScheduler(double idle_timeout_h, double retention_days) {
    SchedulerOptions o;
    o.tick = std::chrono::milliseconds(20);
    o.full_scan_interval = std::chrono::milliseconds(50);
    o.idle_timeout_h = idle_timeout_h;
    o.deleted_retention_days = retention_days;
    o.now = [this] { return clock_.load(); };
    scheduler_ = std::make_unique<Scheduler>(o, writer_.get(), &metrics_);
    auto started = scheduler_->Start();
    ASSERT_TRUE(started.ok()) << started.error().message;
  }

  template <typename T>
  T Apply(std::function<T(Store&)> fn) {
    return test_support::ApplyOnWriter(*writer_, std::move(fn));
  }

  std::int64_t MakeRun(const std::string& serial) {
    RunSpec spec;
    spec.gyro_serial = serial;
    spec.table_name = "T1";
    TestPlan plan;
    plan.warmup_h = 1;
    plan.fit_h = 12;
    plan.eval_h = 6;
    spec.plan = plan;
    auto run = Apply<core::Result<CreatedRun>>([spec](Store& s) { return s.CreateRun(spec); });
    if (!run.ok()) throw std::runtime_error(run.error().message);
    return run->id;
  }

  // Samples at 0.1 Hz over [t0 + from_h, t0 + to_h).
  void Feed(std::int64_t run, double from_h, double to_h) {
    std::vector<Sample> samples;
    for (double t = t0_ + from_h * kH; t < t0_ + to_h * kH; t += 10) {
      samples.push_back(Sample{t, 0.001 * std::sin(t / 5000), 0.002 * std::cos(t / 7000)});
    }
    auto r = Apply<core::Result<InsertResult>>(
        [run, samples](Store& s) { return s.InsertSamples(run, samples); });
    ASSERT_TRUE(r.ok()) << r.error().message;
  }

  template <typename T>
  T Read(std::function<T(StoreReader&)> fn) {
    return Apply<T>([fn](Store& s) { return fn(s.reader()); });
  }

  bool WaitFor(const std::function<bool()>& done) {
    const auto deadline = std::chrono::steady_clock::now() + kWait;
    while (std::chrono::steady_clock::now() < deadline) {
      if (done()) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return done();
  }

  TempDir dir_{"servodrift_life_"};
  std::string path_;
  double t0_ = 0;
  std::atomic<double> clock_{0};
  Metrics metrics_;
  std::unique_ptr<IngestWriter> writer_;
  std::unique_ptr<Scheduler> scheduler_;
};

TEST_F(SchedulerLifecycleTest, IdleTimeoutEndsAnIncompleteCampaignWithItsGaps) {
  const auto idle = MakeRun("G-idle");
  const auto fresh = MakeRun("G-fresh");
  // 8 h of data with a hole from 3 h to 6 h: the 19 h plan is far from done.
  Feed(idle, 0, 3);
  Feed(idle, 6, 8);
  Feed(fresh, 0, 2);
  StartScheduler(/*idle_timeout_h=*/2, /*retention_days=*/30);
  ASSERT_TRUE(scheduler_->WaitIdle(kWait));
  // Within the timeout nothing ends.
  EXPECT_EQ(Read<RunInfo>([&](StoreReader& r) { return *r.GetRun(idle); }).status,
            RunStatus::kActive);
  // Two and a half hours later (injected clock), `idle` has been silent too
  // long; `fresh` got a commit a minute before (stored first, so no scan can
  // see the new clock without it).
  const double later = clock_.load() + 2.5 * kH;
  const double t = t0_ + 2 * kH + 10;
  ASSERT_TRUE(Apply<core::Result<InsertResult>>([fresh, later, t](Store& s) {
                return s.InsertSamples(fresh, std::vector<Sample>{{t, 0, 0}}, later - 60);
              }).ok());
  clock_.store(later);
  ASSERT_TRUE(WaitFor([&] {
    auto results =
        Read<std::vector<WindowResult>>([&](StoreReader& r) { return *r.ListWindowResults(idle); });
    return !results.empty();
  }));
  ASSERT_TRUE(scheduler_->WaitIdle(kWait));
  const RunInfo run = Read<RunInfo>([&](StoreReader& r) { return *r.GetRun(idle); });
  EXPECT_EQ(run.status, RunStatus::kFinished);
  EXPECT_EQ(run.finish_reason, "idle_timeout");
  EXPECT_EQ(run.finished_by, "scheduler");
  EXPECT_EQ(run.finished_at.value_or(0), clock_.load());
  const auto results =
      Read<std::vector<WindowResult>>([&](StoreReader& r) { return *r.ListWindowResults(idle); });
  ASSERT_EQ(results.size(), 1u);
  EXPECT_EQ(results[0].window_key, "campaign");
  EXPECT_EQ(results[0].status, "insufficient_data");
  const FitRecord fit =
      Read<FitRecord>([&](StoreReader& r) { return *r.GetFit(results[0].fit_id); });
  const json j = json::parse(fit.result_json);
  EXPECT_EQ(j["status"], "insufficient_data");
  const json& fw = j["fit_window"];
  EXPECT_LT(fw["coverage"].get<double>(), 0.9);
  // The hole of the fit window [1 h, 13 h) is listed: from 3 h to 6 h.
  bool hole = false;
  for (const json& g : fw["gaps"]) {
    hole = hole || (std::abs(g["from"].get<double>() - (t0_ + 3 * kH)) < kGapEdgeTolS &&
                    std::abs(g["to"].get<double>() - (t0_ + 6 * kH)) < kGapEdgeTolS);
  }
  EXPECT_TRUE(hole) << fw.dump();
  // The run that was fed recently stays active.
  EXPECT_EQ(Read<RunInfo>([&](StoreReader& r) { return *r.GetRun(fresh); }).status,
            RunStatus::kActive);
}

TEST_F(SchedulerLifecycleTest, IdleTimeoutOffByDefault) {
  const auto run = MakeRun("G-1");
  Feed(run, 0, 1);
  clock_.store(clock_.load() + 100 * kDay);
  StartScheduler(/*idle_timeout_h=*/0, /*retention_days=*/30);
  ASSERT_TRUE(scheduler_->WaitIdle(kWait));
  EXPECT_EQ(Read<RunInfo>([&](StoreReader& r) { return *r.GetRun(run); }).status,
            RunStatus::kActive);
}

TEST_F(SchedulerLifecycleTest, DeletedRunsArePurgedAfterTheGracePeriod) {
  const auto gone = MakeRun("G-1");
  const auto kept = MakeRun("G-2");
  Feed(gone, 0, 1);
  Feed(kept, 0, 1);
  const double deleted_at = clock_.load();
  for (auto id : {gone, kept}) {
    ASSERT_TRUE(Apply<Status>([id](Store& s) { return s.FinishRun(id); }).ok());
  }
  ASSERT_TRUE(Apply<Status>([&](Store& s) {
                return s.DeleteRun(gone, {"admin", "", deleted_at});
              }).ok());
  StartScheduler(/*idle_timeout_h=*/0, /*retention_days=*/30);
  ASSERT_TRUE(scheduler_->WaitIdle(kWait));
  // 29 days on: still restorable.
  clock_.store(deleted_at + 29 * kDay);
  std::this_thread::sleep_for(std::chrono::milliseconds(200));  // several full scans
  ASSERT_TRUE(scheduler_->WaitIdle(kWait));
  EXPECT_TRUE(Read<core::Result<RunInfo>>([&](StoreReader& r) { return r.GetRun(gone); }).ok());
  // 30 days on: purged with its samples; the other run keeps its own.
  clock_.store(deleted_at + 30 * kDay + 1);
  ASSERT_TRUE(WaitFor([&] {
    return !Read<core::Result<RunInfo>>([&](StoreReader& r) { return r.GetRun(gone); }).ok();
  }));
  EXPECT_EQ(
      Read<core::Result<std::int64_t>>([&](StoreReader& r) { return r.CountSamples(gone, {}); })
          .error()
          .code,
      core::ErrorCode::kNotFound);
  EXPECT_EQ(Read<RunInfo>([&](StoreReader& r) { return *r.GetRun(kept); }).samples, 360);
}

}  // namespace
}  // namespace servodrift::server
