// The real binary under storage trouble: a second `serve` on one database
// refuses to start naming the holder (while `backup` keeps working beside
// the first), and a disk-full episode on a small tmpfs leaves no hole: the
// server answers "retry" instead of rejecting, `feed` keeps its lines and
// finishes with exit 0 once space returns, /readyz says why meanwhile.
#include <gtest/gtest.h>
#include <sys/mount.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "storage/store.h"
#include "support/live_service.h"
#include "support/wait_for.h"

namespace servodrift::test_support {
namespace {

constexpr auto kServeRefusal = 30s;
constexpr auto kDegradedNoticed = 30s;
constexpr auto kFeedAfterEpisode = 120s;
constexpr double kSourceDays = 0.25;  // 21,600 samples at 1 Hz
constexpr const char* kTmpfsSize = "size=12m";

class StorageFailureServiceTest : public LiveServiceTest {};

TEST_F(StorageFailureServiceTest, SecondServeOnOneDatabaseRefusesToStart) {
  StartServer();
  const std::uint16_t http2 = FreePort(), ingest2 = FreePort();
  Process second({SERVODRIFT_BINARY, "serve", "--db", Path("lab.db"), "--http-listen",
                  "127.0.0.1:" + std::to_string(http2), "--ingest-listen",
                  "127.0.0.1:" + std::to_string(ingest2)},
                 Path("second.out"), Path("second.err"),
                 {std::string("SERVODRIFT_ADMIN_TOKEN=") + kAdminToken});
  const auto code = second.Wait(kServeRefusal);
  ASSERT_TRUE(code) << "the second serve kept running:\n" << second.err();
  EXPECT_NE(*code, 0);
  const std::string err = second.err();
  EXPECT_NE(err.find("already open for writing by pid " + std::to_string(server_->pid())),
            std::string::npos)
      << err;
  EXPECT_NE(err.find(Path("lab.db")), std::string::npos) << err;
  EXPECT_EQ(err.find("listening"), std::string::npos) << err;
  // The first one is untouched, and a backup works beside it.
  const auto [run, token] = CreateRun("T1", "G1");
  ASSERT_GT(run, 0);
  Process backup({SERVODRIFT_BINARY, "backup", "--db", Path("lab.db"), Path("copy.db")},
                 Path("backup.out"), Path("backup.err"));
  EXPECT_EQ(backup.Wait(60s), 0) << backup.err();
  EXPECT_TRUE(std::filesystem::exists(Path("copy.db")));
}

// Root only (CI runs as root): a tmpfs small enough to fill.
class DiskFullServiceTest : public LiveServiceTest {
 protected:
  void SetUp() override {
    LiveServiceTest::SetUp();
    if (::geteuid() != 0) GTEST_SKIP() << "needs root to mount a tmpfs";
    fs_ = dir_.path() / "fs";
    std::filesystem::create_directory(fs_);
    if (::mount("tmpfs", fs_.c_str(), "tmpfs", 0, kTmpfsSize) != 0) {
      GTEST_SKIP() << "cannot mount a tmpfs: " << std::strerror(errno);
    }
    mounted_ = true;
    db_path_ = (fs_ / "lab.db").string();
  }
  void TearDown() override {
    if (server_) {
      server_->Signal(SIGTERM);
      server_->Wait(30s);
      server_.reset();
    }
    if (mounted_) ::umount2(fs_.c_str(), MNT_DETACH);
  }

  // Writes a filler file until the tmpfs is full.
  void FillDisk() {
    std::FILE* f = std::fopen((fs_ / "filler").c_str(), "wb");
    ASSERT_NE(f, nullptr);
    std::vector<char> block(64 * 1024, 'x');
    while (std::fwrite(block.data(), 1, block.size(), f) == block.size()) {
    }
    std::fclose(f);
    // Single bytes too: nothing left.
    f = std::fopen((fs_ / "filler2").c_str(), "wb");
    if (f != nullptr) {
      while (std::fputc('x', f) != EOF && std::fflush(f) == 0) {
      }
      std::fclose(f);
    }
  }
  void FreeDisk() {
    std::filesystem::remove(fs_ / "filler");
    std::filesystem::remove(fs_ / "filler2");
  }

  std::filesystem::path fs_;
  bool mounted_ = false;
};

TEST_F(DiskFullServiceTest, EpisodeLeavesNoHoleAndFeedFinishesCleanly) {
  StartServer();
  const auto [run, token] = CreateRun("T1", "G1");
  ASSERT_GT(run, 0);
  const std::string source = Simulate("source.csv", kSourceDays, 7);
  FillDisk();
  Process feed(FeedArgs(run, token, Path("source.csv")), Path("feed.out"), Path("feed.err"));
  // The server notices and says why.
  std::string readyz;
  ASSERT_TRUE(test_support::WaitFor(
      [&] {
        auto r = Fetch(http_port_, "GET", "/readyz");
        if (!r || r->status != 503) return false;
        readyz = r->body;
        return true;
      },
      kDegradedNoticed, 50ms))
      << "readyz never reported the full disk";
  EXPECT_NE(readyz.find("full"), std::string::npos) << readyz;
  auto metrics = Fetch(http_port_, "GET", "/metrics");
  ASSERT_TRUE(metrics && metrics->status == 200);
  EXPECT_NE(metrics->body.find("servodrift_storage_degraded 1"), std::string::npos);
  EXPECT_NE(metrics->body.find("servodrift_storage_errors_total{kind=\"full\"}"),
            std::string::npos);
  // Other writes are refused clearly meanwhile.
  auto table = Fetch(http_port_, "POST", "/api/v1/tables", kAdminToken,
                     R"({"name":"T2","latitude_deg":10})");
  ASSERT_TRUE(table);
  EXPECT_EQ(table->status, 503) << table->body;
  std::this_thread::sleep_for(1s);  // a second into the episode: the point of the check
  EXPECT_TRUE(feed.running()) << "feed gave up during the episode:\n" << feed.err();
  FreeDisk();
  const auto code = feed.Wait(kFeedAfterEpisode);
  ASSERT_TRUE(code) << "feed did not finish";
  EXPECT_EQ(*code, 0) << feed.err();
  EXPECT_NE(feed.err().find("storage unavailable"), std::string::npos) << feed.err();
  auto ready = Fetch(http_port_, "GET", "/readyz");
  ASSERT_TRUE(ready);
  EXPECT_EQ(ready->status, 200) << ready->body;
  ExpectStoredEqualsSource(run, source);
  // Feeding the same file again finds nothing missing.
  Process again(FeedArgs(run, token, Path("source.csv")), Path("again.out"), Path("again.err"));
  EXPECT_EQ(again.Wait(60s), 0) << again.err();
  ExpectStoredEqualsSource(run, source);
}

// A database with corrupt pages behind a valid header: `check` says so,
// `serve` refuses to serve it and points at the restore path; an intact one
// passes both.
TEST_F(StorageFailureServiceTest, CorruptionIsFoundAtStartAndByCheck) {
  const std::string db = Path("lab.db");
  {
    auto store = server::Store::Open(db);
    ASSERT_TRUE(store.ok());
    ASSERT_TRUE((*store)->CreateTable("T1", 45.0).ok());
    server::RunSpec spec;
    spec.gyro_serial = "G1";
    spec.table_name = "T1";
    auto run = (*store)->CreateRun(spec);
    ASSERT_TRUE(run.ok());
    std::vector<server::Sample> samples;
    for (int i = 0; i < 50000; ++i) samples.push_back({1.7e9 + i, 0.001 * (i % 100), 0.0});
    ASSERT_TRUE((*store)->InsertSamples(run->id, samples).ok());
  }
  Process ok_check({SERVODRIFT_BINARY, "check", "--db", db}, Path("check.out"), Path("check.err"));
  EXPECT_EQ(ok_check.Wait(60s), 0) << ok_check.err();
  EXPECT_NE(ok_check.err().find(": ok"), std::string::npos) << ok_check.err();
  // Garbage over pages 3..6 (the header, page 1, stays valid).
  {
    std::FILE* f = std::fopen(db.c_str(), "r+b");
    ASSERT_NE(f, nullptr);
    std::fseek(f, 2 * 4096, SEEK_SET);
    for (int i = 0; i < 4 * 4096; ++i) std::fputc((i * 131 + 7) & 0xff, f);
    std::fclose(f);
  }
  Process bad_check({SERVODRIFT_BINARY, "check", "--db", db}, Path("check2.out"),
                    Path("check2.err"));
  EXPECT_EQ(bad_check.Wait(60s), 2) << bad_check.err();
  EXPECT_NE(bad_check.err().find("CORRUPT"), std::string::npos) << bad_check.err();
  Process serve({SERVODRIFT_BINARY, "serve", "--db", db, "--http-listen",
                 "127.0.0.1:" + std::to_string(http_port_), "--ingest-listen",
                 "127.0.0.1:" + std::to_string(ingest_port_)},
                Path("serve.out"), Path("serve.err"),
                {std::string("SERVODRIFT_ADMIN_TOKEN=") + kAdminToken});
  const auto code = serve.Wait(60s);
  ASSERT_TRUE(code) << "serve started on a corrupt database:\n" << serve.err();
  EXPECT_EQ(*code, 2);
  EXPECT_NE(serve.err().find("is corrupt"), std::string::npos) << serve.err();
  EXPECT_NE(serve.err().find("Backup and restore"), std::string::npos) << serve.err();
}

}  // namespace
}  // namespace servodrift::test_support
