// The nightly reporter of server/reports/nightly.h on a file database with an
// injected wall clock: the chain of nightly reports, each covering exactly the
// window results stored since the previous one, and Stop() during a run (on
// the caller's thread and on the timer's) while the writer's queue is full.
// The stored results here are "insufficient_data" ones, which the report
// lists under "not_evaluated" by run (reports/report_from_store.h), so no fit
// is needed to tell which results a report covers. Reports of "ok" campaigns
// through the nightly chain are in report_from_store_test.cc.
#include "reports/nightly.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <ctime>
#include <future>
#include <memory>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <thread>

#include "storage/ingest_writer.h"
#include "storage/store.h"
#include "support/temp_dir.h"
#include "support/wait_for.h"
#include "support/writer_apply.h"

namespace servodrift::server {
namespace {

using nlohmann::json;
using test_support::TempDir;
using test_support::WaitFor;
using namespace std::chrono_literals;

constexpr double kH = 3600.0;

class NightlyTest : public ::testing::Test {
 protected:
  void OpenWriter(IngestWriterOptions o = {}) {
    path_ = dir_.file("nightly.db");
    auto store = Store::Open(path_);
    ASSERT_TRUE(store.ok()) << store.error().message;
    ASSERT_TRUE((*store)->CreateTable("T1", 45.5).ok());
    writer_ = std::make_unique<IngestWriter>(std::move(store).value(), nullptr, o);
  }
  void TearDown() override {
    if (writer_) writer_->Stop();
  }

  // Runs fn on the writer thread and waits for its commit.
  template <typename T>
  T Apply(std::function<T(Store&)> fn) {
    return test_support::ApplyOnWriter(*writer_, std::move(fn));
  }

  // A run of its own gyro with an "insufficient_data" campaign result stored
  // now (its created_at is the store's wall clock at the commit).
  std::int64_t RunWithUnevaluatedCampaign(const std::string& serial) {
    RunSpec spec;
    spec.gyro_serial = serial;
    spec.table_name = "T1";
    auto run = Apply<core::Result<CreatedRun>>([spec](Store& s) { return s.CreateRun(spec); });
    EXPECT_TRUE(run.ok());
    if (!run.ok()) return 0;
    WindowResultSpec w;
    w.window_key = "campaign";
    w.status = "insufficient_data";
    w.fit.run_id = run->id;
    w.fit.method = "refined";
    w.fit.trigger = "schedule";
    const double t0 = std::floor(NowUnixSeconds() / kH) * kH - 4 * 86400.0;
    w.fit.fit_from = t0 + 1 * kH;
    w.fit.fit_to = w.fit.eval_from = t0 + 13 * kH;
    w.fit.eval_to = t0 + 19 * kH;
    w.fit.result_json = R"({"status":"insufficient_data","window_key":"campaign",)"
                        R"("error":{"code":"window_too_short","message":"no samples"}})";
    auto saved =
        Apply<core::Result<SavedWindowResult>>([w](Store& s) { return s.SaveWindowResult(w); });
    EXPECT_TRUE(saved.ok()) << saved.error().message;
    return run->id;
  }

  // The run ids a stored report lists as not evaluated.
  std::set<std::int64_t> NotEvaluatedRuns(std::int64_t report_id) {
    std::set<std::int64_t> out;
    auto reader = StoreReader::Open(path_);
    EXPECT_TRUE(reader.ok());
    if (!reader.ok()) return out;
    auto rec = (*reader)->GetReport(report_id);
    EXPECT_TRUE(rec.ok());
    if (!rec.ok()) return out;
    EXPECT_EQ(rec->kind, "nightly");
    const json j = json::parse(rec->json);
    EXPECT_EQ(j["summary"]["not_evaluated"].get<std::size_t>(), j["not_evaluated"].size());
    for (const auto& e : j["not_evaluated"]) out.insert(e["run_id"].get<std::int64_t>());
    return out;
  }

  std::size_t StoredReports() {
    auto reader = StoreReader::Open(path_);
    EXPECT_TRUE(reader.ok());
    if (!reader.ok()) return 0;
    auto l = (*reader)->ListReports();
    EXPECT_TRUE(l.ok());
    return l.ok() ? l->size() : 0;
  }

  // Holds the writer thread in a job and fills its one queue slot, so every
  // TrySubmit is refused until the returned promise is set.
  std::shared_ptr<std::promise<void>> FillWriterQueue() {
    auto release = std::make_shared<std::promise<void>>();
    std::shared_future<void> released = release->get_future().share();
    auto entered = std::make_shared<std::promise<void>>();
    auto in = entered->get_future();
    EXPECT_TRUE(writer_->TrySubmit(
        [entered, released](Store&) {
          entered->set_value();
          released.wait();
        },
        nullptr));
    in.wait();
    EXPECT_TRUE(writer_->TrySubmit([](Store&) {}, nullptr));
    EXPECT_FALSE(writer_->TrySubmit([](Store&) {}, nullptr));
    return release;
  }

  TempDir dir_{"servodrift_nightly_"};
  std::string path_;
  std::unique_ptr<IngestWriter> writer_;
};

// Guards the continuity of nightly.h: each report covers [previous until,
// now), so a result stored before a report is in it and in no later one, a
// result stored after it is in the next one only, and a report with nothing
// new is still made (empty).
TEST_F(NightlyTest, EachReportCoversExactlyTheResultsSinceThePreviousOne) {
  OpenWriter();
  const std::int64_t a = RunWithUnevaluatedCampaign("G-A");
  const std::int64_t b = RunWithUnevaluatedCampaign("G-B");
  std::atomic<double> clock = NowUnixSeconds() + 0.01;
  NightlyOptions o;
  o.now = [&clock] { return clock.load(); };
  NightlyReporter nightly(o, writer_.get());

  auto first = nightly.RunNow();
  ASSERT_TRUE(first.ok()) << first.error().message;
  EXPECT_EQ(first->since, 0);
  EXPECT_EQ(first->until, clock.load());
  EXPECT_EQ(first->campaigns, 0);
  EXPECT_EQ(NotEvaluatedRuns(first->report_id), (std::set<std::int64_t>{a, b}));

  // The store's clock passes the first report's end before the next result.
  ASSERT_TRUE(WaitFor([&] { return NowUnixSeconds() > first->until; }));
  const std::int64_t c = RunWithUnevaluatedCampaign("G-C");
  clock = NowUnixSeconds() + 0.01;
  auto second = nightly.RunNow();
  ASSERT_TRUE(second.ok()) << second.error().message;
  EXPECT_EQ(second->since, first->until);
  EXPECT_EQ(second->until, clock.load());
  EXPECT_EQ(NotEvaluatedRuns(second->report_id), (std::set<std::int64_t>{c}));

  clock = clock.load() + 60;
  auto third = nightly.RunNow();
  ASSERT_TRUE(third.ok()) << third.error().message;
  EXPECT_EQ(third->since, second->until);
  EXPECT_TRUE(NotEvaluatedRuns(third->report_id).empty());
  EXPECT_EQ(StoredReports(), 3u);
}

// Guards: Stop() while RunNow waits for a full writer queue ends that run
// with "stopped" promptly (not after the minute of retries) and stores no
// report.
TEST_F(NightlyTest, StopDuringRunNowEndsItWithStoppedAndStoresNothing) {
  IngestWriterOptions wo;
  wo.max_queued_jobs = 1;
  OpenWriter(wo);
  RunWithUnevaluatedCampaign("G-A");
  NightlyOptions o;
  const double fixed = NowUnixSeconds() + 0.01;
  o.now = [fixed] { return fixed; };
  NightlyReporter nightly(o, writer_.get());
  auto release = FillWriterQueue();

  auto run = std::async(std::launch::async, [&nightly] { return nightly.RunNow(); });
  // Still retrying: the queue stays full, so it cannot have finished.
  EXPECT_EQ(run.wait_for(150ms), std::future_status::timeout);
  const auto t_stop = std::chrono::steady_clock::now();
  nightly.Stop();
  ASSERT_EQ(run.wait_for(2s), std::future_status::ready);
  EXPECT_LT(std::chrono::steady_clock::now() - t_stop, 1s);
  auto made = run.get();
  ASSERT_FALSE(made.ok());
  EXPECT_EQ(made.error().code, core::ErrorCode::kStopped);
  release->set_value();
  ASSERT_TRUE(WaitFor([&] { return writer_->queued_jobs() == 0; }));
  EXPECT_EQ(StoredReports(), 0u);
}

// Guards: the timer's own run at report time, blocked on a full writer
// queue, is ended by Stop(), which joins the thread promptly; nothing is
// stored, and the writer stops cleanly afterwards.
TEST_F(NightlyTest, StopDuringTheTimersRunJoinsPromptly) {
  IngestWriterOptions wo;
  wo.max_queued_jobs = 1;
  OpenWriter(wo);
  RunWithUnevaluatedCampaign("G-A");
  // A clock 50 ms before the next 02:00 (UTC, the default zone); `at_target`
  // counts the reads at or after it: the timer's wake-up check, then RunNow's
  // own read.
  const double real = NowUnixSeconds();
  const auto target =
      static_cast<double>(NextReportTime(static_cast<std::time_t>(real), 2, 0, LabTimeZone()));
  const double offset = target - 0.05 - real;
  std::atomic<int> at_target{0};
  NightlyOptions o;
  o.now = [offset, target, &at_target] {
    const double t = NowUnixSeconds() + offset;
    if (t >= target) ++at_target;
    return t;
  };
  NightlyReporter nightly(o, writer_.get());
  auto release = FillWriterQueue();
  nightly.Start();
  ASSERT_TRUE(WaitFor([&] { return at_target.load() >= 2; }, 5s)) << "the timer did not fire";
  const auto t_stop = std::chrono::steady_clock::now();
  nightly.Stop();
  EXPECT_LT(std::chrono::steady_clock::now() - t_stop, 1s);
  release->set_value();
  writer_->Stop();
  EXPECT_EQ(writer_->queued_jobs(), 0u);
  EXPECT_EQ(StoredReports(), 0u);
  nightly.Stop();  // idempotent
}

}  // namespace
}  // namespace servodrift::server
