// Holes filled end to end: a run stored with holes punched (as a storage
// outage leaves them), the real TCP listener in front of it, and `feed` (the
// library behind it) run on the whole source file. The first hello asks for
// the run's holes; the feed skips what is held and sends the rest, so the run
// ends with every sample exactly once.
#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "client/feed.h"
#include "metrics/metrics.h"
#include "storage/store.h"
#include "support/loopback_ingest.h"
#include "support/temp_dir.h"
#include "wire/ingest_protocol.h"

namespace servodrift::server {
namespace {

using namespace std::chrono_literals;
using servodrift::test_support::TempDir;

constexpr double kT0 = 1.7e9;  // a valid sample time (2023-11)
constexpr double kDt = 0.1;    // 10 Hz

Sample SampleAt(std::int64_t i) {
  return Sample{kT0 + static_cast<double>(i) * kDt, 1e-3 * static_cast<double>(i % 1000),
                -1e-3 * static_cast<double>(i % 777)};
}

class FeedFillTest : public ::testing::Test {
 protected:
  // Stores samples [0, n) for which `stored(i)` holds, writes all of [0,
  // total) to the source file, and starts the listener.
  template <typename F>
  void Prepare(std::int64_t n, std::int64_t total, F stored) {
    StoreOptions so;
    so.max_block_samples = 256;
    auto store = Store::Open(dir_.file("lab.db"), so);
    ASSERT_TRUE(store.ok()) << store.error().message;
    ASSERT_TRUE((*store)->CreateTable("T1", 45.0).ok());
    RunSpec spec;
    spec.gyro_serial = "G1";
    spec.table_name = "T1";
    auto run = (*store)->CreateRun(spec);
    ASSERT_TRUE(run.ok());
    run_ = run->id;
    run_token_ = run->ingest_token;
    std::vector<Sample> batch;
    for (std::int64_t i = 0; i < n; ++i) {
      if (stored(i)) batch.push_back(SampleAt(i));
    }
    held_ = static_cast<std::int64_t>(batch.size());
    auto ins = (*store)->InsertSamples(run_, batch);
    ASSERT_TRUE(ins.ok()) << ins.error().message;
    ASSERT_EQ(ins->accepted, held_);

    std::ofstream csv(dir_.file("source.csv"));
    csv << "t,theta_x,theta_y\n";
    char line[96];
    for (std::int64_t i = 0; i < total; ++i) {
      const Sample s = SampleAt(i);
      std::snprintf(line, sizeof line, "%.6f,%.17g,%.17g\n", s.t_s, s.theta_x_deg, s.theta_y_deg);
      csv << line;
    }
    csv.close();
    total_ = total;

    ingest_.Start(std::move(store).value(), &metrics_);
  }

  void TearDown() override { ingest_.Stop(); }

  FeedSummary Feed() {
    FeedOptions o;
    o.host = "127.0.0.1";
    o.port = ingest_.port();
    o.connect_timeout = 30s;
    o.hello.run = run_;
    o.hello.token = run_token_;
    auto source = FdLineSource::Open(dir_.file("source.csv"), false);
    EXPECT_TRUE(source.ok());
    return RunFeed(o, **source);
  }

  // Every stored key, in order, and the run's holes, read on the writer.
  void ReadBack(std::vector<std::int64_t>& keys, RunGaps& gaps) {
    ingest_.writer().WithStore([&](Store& s) {
      auto n = s.reader().ReadSamples(run_, {}, [&](std::span<const Sample> b) {
        for (const Sample& x : b) keys.push_back(TimeKeyUs(x.t_s));
        return true;
      });
      EXPECT_TRUE(n.ok());
      auto g = s.reader().ListGaps(run_);
      ASSERT_TRUE(g.ok()) << g.error().message;
      gaps = *g;
    });
  }

  // The run holds exactly the source: every key once, none else.
  void ExpectRunIsTheSource() {
    std::vector<std::int64_t> keys;
    RunGaps gaps;
    ReadBack(keys, gaps);
    ASSERT_EQ(static_cast<std::int64_t>(keys.size()), total_);
    for (std::int64_t i = 0; i < total_; ++i) {
      ASSERT_EQ(keys[static_cast<std::size_t>(i)], TimeKeyUs(SampleAt(i).t_s)) << "sample " << i;
    }
    EXPECT_TRUE(gaps.gaps.empty());
    EXPECT_EQ(gaps.samples, total_);
  }

  TempDir dir_{"servodrift_feed_fill_"};
  Metrics metrics_;
  test_support::LoopbackIngest ingest_;
  std::int64_t run_ = 0;
  std::string run_token_;
  std::int64_t held_ = 0;
  std::int64_t total_ = 0;
};

// Holes inside blocks and across them, a single missing sample, and a tail
// the server never got (a truncated first feed).
TEST_F(FeedFillTest, ReRunOnTheFullFileFillsEveryHoleExactlyOnce) {
  constexpr std::int64_t kStored = 28000, kTotal = 30000;
  const auto stored = [](std::int64_t i) {
    return !((i >= 10000 && i < 12000) || (i >= 20000 && i < 20005) || i == 25000);
  };
  ASSERT_NO_FATAL_FAILURE(Prepare(kStored, kTotal, stored));
  {
    std::vector<std::int64_t> keys;
    RunGaps gaps;
    ReadBack(keys, gaps);
    ASSERT_EQ(gaps.gaps.size(), 3u) << "the punched holes are visible";
  }
  const auto start = std::chrono::steady_clock::now();
  const FeedSummary s = Feed();
  const double took =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_FALSE(s.error) << s.error->message;
  EXPECT_EQ(FeedExitCode(s), kFeedExitOk);
  EXPECT_TRUE(s.gaps_known);
  EXPECT_EQ(s.skipped, held_);
  EXPECT_EQ(s.filled, 2000 + 5 + 1);
  EXPECT_EQ(s.sent, kTotal - held_);
  EXPECT_EQ(s.acked, s.sent);
  EXPECT_EQ(s.rejected(), 0);
  const std::string line = FormatFeedSummary(s);
  EXPECT_NE(line.find("skipped " + std::to_string(held_) +
                      " held by the server, 2006 sent to "
                      "fill its holes"),
            std::string::npos)
      << line;
  std::cout << line << " (fill took " << took << " s)\n";
  ExpectRunIsTheSource();

  // A second re-run sends nothing: the run is whole.
  const FeedSummary again = Feed();
  EXPECT_FALSE(again.error);
  EXPECT_EQ(again.sent, 0);
  EXPECT_EQ(again.filled, 0);
  EXPECT_EQ(again.skipped, kTotal);
}

// More holes than a hello lists: the listing stops at kMaxHelloGaps and the
// feed sends everything past where it is exact, so nothing is lost.
TEST_F(FeedFillTest, MoreHolesThanTheHelloListsAreFilledToo) {
  constexpr std::int64_t kTotal = 40000;
  static_assert(kTotal / 100 > kMaxHelloGaps);
  const auto stored = [](std::int64_t i) { return i % 100 != 50; };  // 400 holes
  ASSERT_NO_FATAL_FAILURE(Prepare(kTotal, kTotal, stored));
  const FeedSummary s = Feed();
  EXPECT_FALSE(s.error) << s.error->message;
  EXPECT_EQ(FeedExitCode(s), kFeedExitOk);
  EXPECT_TRUE(s.gaps_known);
  // Held up to the first unlisted hole (after sample 25649): skipped; the
  // rest of the file is sent, duplicates included.
  const std::int64_t listed = static_cast<std::int64_t>(kMaxHelloGaps);
  const std::int64_t held_through = listed * 100 + 49;  // the first unlisted hole's from
  const std::int64_t skipped = held_through + 1 - listed;
  EXPECT_EQ(s.skipped, skipped);
  EXPECT_EQ(s.sent, kTotal - skipped);
  EXPECT_EQ(s.acked, s.sent);
  EXPECT_EQ(s.filled, s.sent);  // all within [first_t, last_t]
  ExpectRunIsTheSource();
}

}  // namespace
}  // namespace servodrift::server
