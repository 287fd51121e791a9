// `servodrift backup` while `simulate --live` streams into a running
// server: the copy is a consistent, checked snapshot; restored in place
// of the database, the server resumes from it and the stream completes, so
// the stored record equals the source exactly.
#include "storage/backup.h"

#include <gtest/gtest.h>
#include <signal.h>

#include <chrono>
#include <filesystem>
#include <memory>
#include <string>

#include "storage/sqlite.h"
#include "storage/store.h"
#include "support/live_service.h"
#include "support/temp_dir.h"

namespace servodrift::test_support {
namespace {

class BackupTest : public LiveServiceTest {};

TEST_F(BackupTest, BackupWhileIngestingThenRestoreAndResume) {
  const std::string source = Simulate("campaign.csv", 1, 31);
  StartServer();
  const auto [run, token] = CreateRun("T1", "G-B1");
  // One day at 20 000×: about 4 s of streaming.
  Process live({SERVODRIFT_BINARY, "simulate", "--days", "1", "--seed", "31", "--live", "--server",
                "127.0.0.1:" + std::to_string(ingest_port_), "--run", std::to_string(run),
                "--token", token, "--speed", "20000", "--connect-timeout", "60", "-q"},
               Path("live.out"), Path("live.err"));
  WaitUntilStored(run, 20'000, 60s);

  Process backup({SERVODRIFT_BINARY, "backup", "--db", Path("lab.db"), Path("copy.db")},
                 Path("backup.out"), Path("backup.err"));
  ASSERT_EQ(backup.Wait(60s), 0) << backup.err();
  const std::int64_t after_backup = StoredSamples(run);

  // The copy opens as a migrated database with a prefix of the stream.
  std::int64_t in_copy = 0;
  {
    auto reader = server::StoreReader::Open(Path("copy.db"));
    ASSERT_TRUE(reader.ok()) << reader.error().message;
    auto info = (*reader)->GetRun(run);
    ASSERT_TRUE(info.ok()) << info.error().message;
    in_copy = info->samples;
  }
  EXPECT_GE(in_copy, 20'000);
  EXPECT_LE(in_copy, after_backup);
  EXPECT_LT(in_copy, 86'400) << "the stream ended before the backup: test too weak";

  // Restore: stop, put the copy in place (without the old WAL), start. The
  // streamer reconnects, learns last_t from the restored database and sends
  // the rest again.
  server_->Signal(SIGTERM);
  ASSERT_EQ(server_->Wait(30s), 0) << server_->err();
  namespace fs = std::filesystem;
  fs::remove(Path("lab.db-wal"));
  fs::remove(Path("lab.db-shm"));
  fs::copy_file(Path("copy.db"), Path("lab.db"), fs::copy_options::overwrite_existing);
  {
    // The restored database holds what the backup held (checked on the file:
    // once the server is up the streamer reconnects and adds to it at once).
    auto restored = server::StoreReader::Open(Path("lab.db"));
    ASSERT_TRUE(restored.ok()) << restored.error().message;
    auto info = (*restored)->GetRun(run);
    ASSERT_TRUE(info.ok()) << info.error().message;
    EXPECT_EQ(info->samples, in_copy);
  }
  StartServer();
  ASSERT_EQ(live.Wait(120s), 0) << live.err();
  // What was acknowledged after the backup is gone with the restore (and a
  // running `feed` resends only its unacknowledged window after a
  // reconnect), so the source is sent again over HTTP:
  // what is already stored counts as duplicates, the gap is filled.
  auto again = Fetch(http_port_, "POST", "/api/v1/runs/" + std::to_string(run) + "/samples", token,
                     source, "text/csv", 120s);
  ASSERT_TRUE(again);
  ASSERT_EQ(again->status, 200) << again->body;
  ExpectStoredEqualsSource(run, source);

  Process missing({SERVODRIFT_BINARY, "backup", "--db", Path("nope.db"), Path("x.db")},
                  Path("missing.out"), Path("missing.err"));
  EXPECT_EQ(missing.Wait(30s), 2);
}

// A failing backup names SQLite's result code the way every other SQLite
// failure does (storage/sqlite.h SqliteError), not by its number.
TEST(BackupErrors, MissingSourceIsNamedCantopen) {
  TempDir dir("backup-errors-");
  auto r = server::BackupDatabase(dir.file("nope.db"), dir.file("copy.db"));
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().name(), "sqlite_cantopen") << r.error().message;
  EXPECT_NE(r.error().message.find("nope.db"), std::string::npos) << r.error().message;
  EXPECT_TRUE(server::IsStorageFailure(r.error()));
  EXPECT_FALSE(std::filesystem::exists(dir.file("copy.db")));
}

TEST(BackupErrors, UnwritableDestinationIsNamedCantopen) {
  TempDir dir("backup-errors-");
  {
    auto db = server::Database::Open(dir.file("src.db"));
    ASSERT_TRUE(db.ok()) << db.error().message;
    ASSERT_TRUE(db.value().Exec("CREATE TABLE t(x); INSERT INTO t VALUES (1);").ok());
  }
  auto r = server::BackupDatabase(dir.file("src.db"), dir.file("no/such/dir/copy.db"));
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().name(), "sqlite_cantopen") << r.error().message;
}

}  // namespace
}  // namespace servodrift::test_support
