// Campaigns run by themselves, on the real binaries: two gyros
// stream 3 simulated days at 1 Hz as fast as the link allows, one within its
// limits and one outside, and without any manual fit call the scheduled fit
// and evaluation appear with the right verdicts and the same numbers as
// `servodrift fit` on the same CSV (bit for bit); a server killed while a window's job is
// pending or running leaves exactly one result per window after restart; a
// late sample inside a finished window re-runs it.
#include <gtest/gtest.h>
#include <signal.h>

#include <chrono>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <map>
#include <string>
#include <thread>
#include <vector>

#include "support/html_check.h"
#include "support/live_service.h"
#include "support/wait_for.h"

namespace servodrift::test_support {
namespace {

class CampaignServiceTest : public LiveServiceTest {
 protected:
  // Streams `file` into the run with `feed` and waits for it to exit 0.
  void Feed(std::int64_t run, const std::string& token, const std::string& file) {
    Process feed(FeedArgs(run, token, Path(file)), Path(file + ".feed.out"),
                 Path(file + ".feed.err"));
    ASSERT_EQ(feed.Wait(180s), 0) << feed.err();
  }

  // Polls the run until `pred(run JSON)` holds; returns the last JSON.
  template <typename Pred>
  json WaitForRun(std::int64_t run, Pred pred, std::chrono::seconds timeout) {
    json j;
    if (test_support::WaitFor(
            [&] {
              j = Get("/api/v1/runs/" + std::to_string(run));
              return j.is_object() && pred(j);
            },
            timeout, 10ms)) {
      return j;
    }
    ADD_FAILURE() << "run " << run << " did not reach the expected state: " << j.dump();
    return j;
  }

  static bool Done(const json& run) { return run["schedule"]["stage"] == "done"; }

  // The run's scheduled results: {current ones, all}.
  std::pair<std::vector<json>, std::vector<json>> Scheduled(std::int64_t run) {
    std::vector<json> current, all;
    const json fits = Get("/api/v1/runs/" + std::to_string(run) + "/fits");
    for (const json& f : fits["fits"]) {
      if (f["trigger"] != "schedule") continue;
      all.push_back(f);
      if (f["current"] == true) current.push_back(f);
    }
    return {current, all};
  }

  // `servodrift fit FILE` (the JSON contract).
  json CliFit(const std::string& file) {
    Process fit({SERVODRIFT_BINARY, "fit", Path(file)}, Path(file + ".fit.json"),
                Path(file + ".fit.err"));
    EXPECT_EQ(fit.Wait(120s), 0) << fit.err();
    return json::parse(fit.out(), nullptr, false);
  }
};

// Agreement of two JSON numbers to `rel` (default: bit-for-bit equal).
::testing::AssertionResult Near(const json& a, const json& b, double rel = 0) {
  if (!a.is_number() || !b.is_number()) {
    return ::testing::AssertionFailure() << a.dump() << " vs " << b.dump();
  }
  const double x = a.get<double>(), y = b.get<double>();
  if (std::abs(x - y) <= rel * std::max({std::abs(x), std::abs(y), 1e-300})) {
    return ::testing::AssertionSuccess();
  }
  return ::testing::AssertionFailure() << x << " vs " << y << " (rel " << rel << ")";
}

TEST_F(CampaignServiceTest, ScheduledVerdictsMatchTheCliAndSurviveKillsAndLateSamples) {
  Simulate("good.csv", 3, 21);
  Simulate("bad.csv", 3, 22, {"--noise-x", "20", "--noise-y", "20"});  // > 8.64″
  StartServer();
  const auto [good, good_token] = CreateRun("TA", "GOOD-1");
  const auto [bad, bad_token] = CreateRun("TB", "BAD-1");
  {
    std::thread a([&, run = good, token = good_token] { Feed(run, token, "good.csv"); });
    std::thread b([&, run = bad, token = bad_token] { Feed(run, token, "bad.csv"); });
    a.join();
    b.join();
  }

  // No fit call: the schedule runs the campaign window by itself.
  const json good_run = WaitForRun(good, Done, 120s);
  const json bad_run = WaitForRun(bad, Done, 120s);
  EXPECT_EQ(good_run["verdict"], "pass") << good_run.dump();
  EXPECT_EQ(bad_run["verdict"], "fail") << bad_run.dump();
  EXPECT_DOUBLE_EQ(good_run["schedule"]["progress"]["fraction"].get<double>(), 1.0);

  // The scheduled numbers are `servodrift fit` on the same CSV.
  for (const auto& [run, file] : {std::pair{good, "good.csv"}, std::pair{bad, "bad.csv"}}) {
    auto [current, all] = Scheduled(run);
    ASSERT_EQ(current.size(), 1u);
    ASSERT_EQ(all.size(), 1u);
    EXPECT_EQ(current[0]["window_key"], "campaign");
    const json served = Get("/api/v1/fits/" + std::to_string(current[0]["id"].get<int>()));
    const json cli = CliFit(file);
    ASSERT_TRUE(served.is_object() && cli.is_object());
    EXPECT_EQ(served["verdict"]["result"], cli["verdict"]["result"]) << file;
    EXPECT_EQ(served["model"]["coordinates"], cli["model"]["coordinates"]) << file;
    EXPECT_TRUE(Near(served["model"]["omega_d_rad_s"], cli["model"]["omega_d_rad_s"])) << file;
    for (const char* axis : {"inner", "outer"}) {
      EXPECT_TRUE(
          Near(served["residuals"][axis]["std_arcsec"], cli["residuals"][axis]["std_arcsec"]))
          << file << " " << axis;
      EXPECT_TRUE(
          Near(served["residuals"][axis]["mean_arcsec"], cli["residuals"][axis]["mean_arcsec"]))
          << file << " " << axis;
    }
    for (const char* c : {"a0_deg_per_h", "a2_deg_per_h", "b0_deg_per_h", "b1_deg_per_h"}) {
      const json& a = served["drift"][c];
      const json& b = cli["drift"][c];
      if (a.is_number() || b.is_number()) {
        EXPECT_TRUE(Near(a, b)) << file << " " << c;
      }
    }
  }

  // An on-demand report lists both gyros with their verdicts; its HTML page
  // parses as XML and holds the four figures of each campaign.
  const json made = Call("POST", "/api/v1/reports", kAdminToken, json{{"since", 0}}, 201);
  std::map<std::string, std::string> verdicts;
  for (const json& c : made["report"]["campaigns"]) {
    verdicts[c["serial"].get<std::string>()] = c["verdict"]["result"].get<std::string>();
  }
  EXPECT_EQ(verdicts, (std::map<std::string, std::string>{{"BAD-1", "fail"}, {"GOOD-1", "pass"}}));
  const std::string report_id = std::to_string(made["id"].get<std::int64_t>());
  auto html = Fetch(http_port_, "GET", "/api/v1/reports/" + report_id + ".html");
  ASSERT_TRUE(html);
  ASSERT_EQ(html->status, 200);
  const json page = InspectHtml(dir_, html->body);
  ASSERT_EQ(page["campaigns"].size(), 2u) << page.dump();
  for (const json& c : page["campaigns"]) EXPECT_GE(c["svg"], 4) << "figures per campaign";

  // A late sample inside the finished evaluation window (between two 1 Hz
  // samples, t0 + 60 h + 0.5 s) makes the result stale and re-runs it.
  const double t0 = good_run["first_t"].get<double>();
  const auto [old_current, old_all] = Scheduled(good);
  const std::string late =
      "t,theta_x,theta_y\n" + std::to_string(t0 + 60 * 3600.0 + 0.5) + ",0.0,2.0\n";
  auto posted = Fetch(http_port_, "POST", "/api/v1/runs/" + std::to_string(good) + "/samples",
                      good_token, late, "text/csv");
  ASSERT_TRUE(posted);
  ASSERT_EQ(posted->status, 200) << posted->body;
  WaitForRun(
      good,
      [&](const json& run) {
        auto [current, all] = Scheduled(good);
        return Done(run) && current.size() == 1 && current[0]["id"] != old_current[0]["id"];
      },
      120s);
  {
    auto [current, all] = Scheduled(good);
    ASSERT_EQ(current.size(), 1u);
    EXPECT_EQ(all.size(), 2u);  // the stale one is kept, retired
    EXPECT_EQ(current[0]["window_key"], "campaign");
  }

  // Killed while a window's job is queued or running: after the restart the
  // job runs again and the window still has exactly one result.
  Simulate("third.csv", 3, 23);
  const auto [third, third_token] = CreateRun("TC", "GOOD-2");
  Feed(third, third_token, "third.csv");
  WaitForRun(
      third,
      [](const json& run) {
        const json& w = run["schedule"]["windows"];
        return !w.empty() && w[0]["complete"] == true && w[0]["result"].is_null();
      },
      60s);
  server_->Signal(SIGKILL);
  ASSERT_EQ(server_->Wait(10s), 128 + SIGKILL);
  StartServer();
  const json third_run = WaitForRun(third, Done, 120s);
  EXPECT_EQ(third_run["verdict"], "pass");
  auto [current, all] = Scheduled(third);
  EXPECT_EQ(current.size(), 1u);
  EXPECT_EQ(all.size(), 1u);
}

}  // namespace
}  // namespace servodrift::test_support
