// A run's stream: the stall rule (storage/run_activity.h ComputeRunStream),
// the writer's record of committed batches, the stored last_ingest_at across
// a reopen, and the "stream" object of GET /api/v1/runs/{id} and the list,
// with no ETA while stalled.
#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <future>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "api/api.h"
#include "metrics/metrics.h"
#include "storage/ingest_writer.h"
#include "storage/run_activity.h"
#include "storage/store.h"
#include "support/api_fixture.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

constexpr double kNow = 1.8e9;
constexpr double kTimeTolS = 1e-6;
constexpr double kWallTolS = 5.0;  // a wall time read back vs the clock around the write

RunInfo OpenRun(double interval_s, std::optional<double> last_ingest_at) {
  RunInfo r;
  r.id = 7;
  r.status = RunStatus::kActive;
  r.created_at = kNow - 3600;
  r.samples = 100;
  r.first_t = kNow - 1000;
  r.last_t = kNow - 100;
  r.sample_interval_s = interval_s;
  r.last_ingest_at = last_ingest_at;
  return r;
}

TEST(ComputeRunStream, IdleWithoutSamplesFinishedWhenClosed) {
  RunInfo r = OpenRun(1.0, std::nullopt);
  r.samples = 0;
  r.first_t = r.last_t = std::nullopt;
  r.sample_interval_s = 0;
  RunStream s = ComputeRunStream(r, {}, kNow, StreamSettings{});
  EXPECT_EQ(s.state, StreamState::kIdle);
  EXPECT_FALSE(s.last_sample_age_s);
  EXPECT_FALSE(s.stalls_at);

  RunInfo done = OpenRun(1.0, kNow - 5);
  done.status = RunStatus::kFinished;
  s = ComputeRunStream(done, {}, kNow, StreamSettings{});
  EXPECT_EQ(s.state, StreamState::kFinished);
  EXPECT_NEAR(*s.last_sample_age_s, 5.0, kTimeTolS);
  EXPECT_FALSE(s.stalled_since);
}

TEST(ComputeRunStream, StallsAfterFactorTimesIntervalAndAtLeastTheFloor) {
  const StreamSettings st{10, 30};
  // 1 s spacing: 10 × 1 s < 30 s, so the floor decides.
  RunInfo fast = OpenRun(1.0, kNow - 29);
  RunStream s = ComputeRunStream(fast, {}, kNow, st);
  EXPECT_EQ(s.state, StreamState::kLive);
  EXPECT_DOUBLE_EQ(s.stall_after_s, 30);
  EXPECT_NEAR(*s.stalls_at, kNow + 1, kTimeTolS);
  fast.last_ingest_at = kNow - 31;
  s = ComputeRunStream(fast, {}, kNow, st);
  EXPECT_EQ(s.state, StreamState::kStalled);
  EXPECT_NEAR(*s.stalled_since, kNow - 31, kTimeTolS);
  EXPECT_FALSE(s.stalls_at);
  EXPECT_FALSE(s.rate_hz) << "no commit seen since start and the newest is within the minute";
  fast.last_ingest_at = kNow - 61;
  s = ComputeRunStream(fast, {}, kNow, st);
  ASSERT_TRUE(s.rate_hz);
  EXPECT_DOUBLE_EQ(*s.rate_hz, 0.0) << "nothing arrived in the last minute";

  // 60 s spacing: the factor decides (600 s).
  RunInfo slow = OpenRun(60.0, kNow - 500);
  s = ComputeRunStream(slow, {}, kNow, st);
  EXPECT_EQ(s.state, StreamState::kLive);
  EXPECT_DOUBLE_EQ(s.stall_after_s, 600);
  slow.last_ingest_at = kNow - 601;
  EXPECT_EQ(ComputeRunStream(slow, {}, kNow, st).state, StreamState::kStalled);
  // A larger factor moves the threshold.
  EXPECT_EQ(ComputeRunStream(slow, {}, kNow, StreamSettings{20, 30}).state, StreamState::kLive);
}

TEST(ComputeRunStream, BatchedUploadsSetTheExpectedInterval) {
  // Samples 1 s apart, uploaded every 300 s: the wall spacing of the
  // commits is what to expect, not the data's.
  RunActivitySnapshot recent;
  for (int i = 0; i < 6; ++i) recent.commits.push_back({kNow - 1500 + 300.0 * i, 300});
  RunInfo r = OpenRun(1.0, std::nullopt);
  r.last_ingest_at = recent.commits.back().wall_s;
  RunStream s = ComputeRunStream(r, recent, kNow + 200, StreamSettings{10, 30});
  EXPECT_NEAR(*s.expected_interval_s, 300, kTimeTolS);
  EXPECT_DOUBLE_EQ(s.stall_after_s, 3000);
  EXPECT_EQ(s.state, StreamState::kLive);
}

TEST(ComputeRunStream, RecentRateInSamplesPerWallSecond) {
  // 10 samples every 0.5 s for 100 s: 20 Hz.
  RunActivitySnapshot recent;
  for (int i = 0; i <= 200; ++i) recent.commits.push_back({kNow - 100 + 0.5 * i, 10});
  while (recent.commits.size() > RunActivity::kMaxCommits) recent.commits.pop_front();
  RunInfo r = OpenRun(0.05, kNow);
  RunStream s = ComputeRunStream(r, recent, kNow, StreamSettings{});
  ASSERT_TRUE(s.rate_hz);
  // The 64 commits kept span 31.5 s of the window: (63 × 10) / 31.5 s.
  EXPECT_NEAR(*s.rate_hz, 20.0, 1e-9);
  EXPECT_EQ(s.state, StreamState::kLive);
  // No commit seen since start (a restart): unknown, not zero.
  EXPECT_FALSE(ComputeRunStream(r, {}, kNow, StreamSettings{}).rate_hz);
}

TEST(RunActivity, KeepsTheNewestCommitsPerRunAndMergesOneGroup) {
  RunActivity a;
  a.Record(1, 0, 10);  // ignored
  EXPECT_TRUE(a.Get(1).commits.empty());
  for (int i = 0; i < 100; ++i) a.Record(1, 2, 100.0 + i);
  a.Record(1, 3, 199.0);  // the same commit time: the same group
  auto snap = a.Get(1);
  ASSERT_EQ(snap.commits.size(), RunActivity::kMaxCommits);
  EXPECT_DOUBLE_EQ(snap.commits.back().wall_s, 199.0);
  EXPECT_EQ(snap.commits.back().samples, 5);
  EXPECT_DOUBLE_EQ(snap.commits.front().wall_s, 199.0 - (RunActivity::kMaxCommits - 1));
  a.Forget(1);
  EXPECT_TRUE(a.Get(1).commits.empty());
}

TEST(RunActivity, WriterRecordsOnlyCommittedSamplesAndTheColumnSurvivesReopen) {
  const auto dir =
      std::filesystem::temp_directory_path() / ("sd_run_stream_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "db.sqlite").string();
  std::int64_t run = 0;
  const double before = NowUnixSeconds();
  {
    auto store = Store::Open(path);
    ASSERT_TRUE(store.ok()) << store.error().message;
    ASSERT_TRUE((*store)->CreateTable("T", 45).ok());
    RunSpec spec;
    spec.table_name = "T";
    spec.gyro_serial = "G";
    auto created = (*store)->CreateRun(spec);
    ASSERT_TRUE(created.ok());
    run = created->id;
    IngestWriter writer(std::move(store).value());
    const double t0 = std::floor(before) - 3600;
    std::vector<Sample> batch = {{t0, 0.1, 0.2}, {t0 + 1, 0.1, 0.2}};
    std::promise<void> done;
    ASSERT_TRUE(writer.TrySubmit([&](Store& s) { ASSERT_TRUE(s.InsertSamples(run, batch).ok()); },
                                 [&](const Status&) { done.set_value(); }, batch.size()));
    done.get_future().wait();
    // A duplicate-only batch stores nothing new: no commit is recorded.
    std::promise<void> again;
    ASSERT_TRUE(writer.TrySubmit([&](Store& s) { ASSERT_TRUE(s.InsertSamples(run, batch).ok()); },
                                 [&](const Status&) { again.set_value(); }, batch.size()));
    again.get_future().wait();
    const auto snap = writer.activity().Get(run);
    ASSERT_EQ(snap.commits.size(), 1u);
    EXPECT_EQ(snap.commits[0].samples, 2);
    EXPECT_NEAR(snap.commits[0].wall_s, before, kWallTolS);
    writer.Stop();
  }
  {
    auto reader = StoreReader::Open(path);
    ASSERT_TRUE(reader.ok()) << reader.error().message;
    auto info = (*reader)->GetRun(run);
    ASSERT_TRUE(info.ok());
    ASSERT_TRUE(info->last_ingest_at) << "runs.last_ingest_at is stored with the batch";
    EXPECT_NEAR(*info->last_ingest_at, before, kWallTolS);
  }
  std::filesystem::remove_all(dir);
}

// The API on a run whose samples are 1 ms apart, under a stall rule of one
// interval and a 0.5 s floor: live right after the post, stalled a second
// later.
class RunStreamApiTest : public test_support::ApiFixture {
 protected:
  void SetUp() override {
    auto store = Store::Open(":memory:");
    ASSERT_TRUE(store.ok()) << store.error().message;
    writer_ = std::make_unique<IngestWriter>(std::move(store).value(), &metrics_);
    ApiOptions o;
    o.admin_token = test_support::kAdminToken;
    o.stall_factor = 1;
    o.stall_min_s = 0.5;
    api_ = std::make_unique<Api>(o, writer_.get(), &metrics_);
  }
};

TEST_F(RunStreamApiTest, LiveThenStalledWithoutEta) {
  ASSERT_EQ(Call("POST", "/api/v1/tables", R"({"name": "T1", "latitude_deg": 45})").status, 201);
  Response r = Call("POST", "/api/v1/runs", R"({"gyro": "G-1", "table": "T1"})");
  ASSERT_EQ(r.status, 201) << r.body;
  const std::int64_t id = Body(r)["id"];
  const std::string token = Body(r)["ingest_token"];
  const std::string url = "/api/v1/runs/" + std::to_string(id);

  json idle = Body(Call("GET", url, "", ""));
  EXPECT_EQ(idle["stream"]["state"], "idle");
  EXPECT_TRUE(idle["stream"]["last_sample_wall"].is_null());

  const double t0 = std::floor(NowUnixSeconds()) - 3600;
  std::string csv = "t,theta_x,theta_y\n";
  for (int i = 0; i < 200; ++i) {
    char line[96];
    std::snprintf(line, sizeof line, "%.6f,0.1,0.2\n", t0 + 0.001 * i);
    csv += line;
  }
  const double before = NowUnixSeconds();
  ASSERT_EQ(Call("POST", url + "/samples", csv, token, "text/csv").status, 200);

  json live = Body(Call("GET", url, "", ""));
  const json& s = live["stream"];
  EXPECT_EQ(s["state"], "live") << s.dump();
  EXPECT_NEAR(s["last_sample_t_s"].get<double>(), t0 + 0.199, kTimeTolS);
  EXPECT_NEAR(s["last_sample_wall_s"].get<double>(), before, kWallTolS);
  EXPECT_EQ(s["last_sample_wall"].get<std::string>().size(), 20u);  // 2026-01-02T00:00:00Z
  EXPECT_NEAR(s["expected_interval_s"].get<double>(), 0.001, kTimeTolS);
  EXPECT_DOUBLE_EQ(s["stall_after_s"].get<double>(), 0.5);
  EXPECT_TRUE(s["stalled_since"].is_null());

  // Wait until the 0.5 s threshold has certainly passed (the answer is
  // cached for at most one second).
  std::this_thread::sleep_for(std::chrono::milliseconds(1200));
  json stalled = Body(Call("GET", url, "", ""));
  EXPECT_EQ(stalled["stream"]["state"], "stalled") << stalled["stream"].dump();
  EXPECT_EQ(stalled["stream"]["stalled_since"], s["last_sample_wall"]);
  EXPECT_GE(stalled["stream"]["last_sample_age_s"].get<double>(), 1.0);
  const json& next = stalled["schedule"]["next_window"];
  ASSERT_TRUE(next.is_object()) << stalled["schedule"].dump();
  EXPECT_TRUE(next["eta_wall_s"].is_null());
  EXPECT_EQ(next["stalled_since"], s["last_sample_wall"]);

  json list = Body(Call("GET", "/api/v1/runs", "", ""));
  ASSERT_EQ(list["runs"].size(), 1u);
  EXPECT_EQ(list["runs"][0]["stream"]["state"], "stalled");

  Response m = Call("GET", "/metrics", "", "");
  const std::string labels = "{run=\"" + std::to_string(id) + "\",table=\"T1\",gyro=\"G-1\"}";
  EXPECT_NE(m.body.find("servodrift_run_stalled" + labels + " 1\n"), std::string::npos) << m.body;
  EXPECT_NE(m.body.find("servodrift_run_last_sample_age_seconds" + labels + " "),
            std::string::npos);

  ASSERT_EQ(Call("POST", url + "/finish").status, 200);
  json done = Body(Call("GET", url, "", ""));
  EXPECT_EQ(done["stream"]["state"], "finished");
  m = Call("GET", "/metrics", "", "");
  EXPECT_EQ(m.body.find("servodrift_run_stalled{run="), std::string::npos)
      << "finished runs have no gauge";
  EXPECT_NE(m.body.find("servodrift_runs_open 0\n"), std::string::npos);
}

}  // namespace
}  // namespace servodrift::server
