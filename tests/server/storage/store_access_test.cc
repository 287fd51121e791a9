// The read and write-and-wait helpers of server/storage/store_access.h, on a
// real IngestWriter over a file database and over ":memory:".
#include "storage/store_access.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <future>
#include <memory>
#include <string>
#include <thread>

#include "storage/ingest_writer.h"
#include "storage/store.h"
#include "support/temp_dir.h"

namespace servodrift::server {
namespace {

using test_support::TempDir;
using namespace std::chrono_literals;

std::unique_ptr<IngestWriter> OpenWriter(const std::string& path, IngestWriterOptions o = {}) {
  auto store = Store::Open(path);
  EXPECT_TRUE(store.ok()) << store.error().message;
  return std::make_unique<IngestWriter>(std::move(store).value(), nullptr, o);
}

core::Result<std::int64_t> CreateTable(Store& s, const std::string& name) {
  auto t = s.CreateTable(name, 45);
  if (!t) return t.error();
  return t->id;
}

TEST(StoreAccess, WriteAndWaitReturnsTheResultAfterTheCommitAndReadsSeeIt) {
  for (const bool memory : {false, true}) {
    TempDir dir("servodrift_access_");
    auto writer = OpenWriter(memory ? ":memory:" : dir.file("a.db"));
    EXPECT_EQ(ReadsShareWriterConnection(*writer), memory);
    auto id = WriteAndWait<std::int64_t>(*writer, [](Store& s) { return CreateTable(s, "T1"); });
    ASSERT_TRUE(id.ok()) << id.error().message;
    EXPECT_GT(*id, 0);
    // op's own error comes back as it is (nothing committed by it).
    auto dup = WriteAndWait<std::int64_t>(*writer, [](Store& s) { return CreateTable(s, "T1"); });
    ASSERT_FALSE(dup.ok());
    EXPECT_EQ(dup.error().code, servodrift::core::ErrorCode::kAlreadyExists);

    std::unique_ptr<StoreReader> reader;
    auto tables = ReadStore(*writer, reader, [](StoreReader& r) { return r.ListTables(); });
    ASSERT_TRUE(tables.ok()) << tables.error().message;
    ASSERT_EQ(tables->size(), 1u);
    EXPECT_EQ((*tables)[0].name, "T1");
    // A file database gets its own reader connection, kept for the next read.
    EXPECT_EQ(reader != nullptr, !memory);
    StoreReader* const first = reader.get();
    ASSERT_TRUE(ReadStore(*writer, reader, [](StoreReader& r) { return r.GetTable("T1"); }).ok());
    EXPECT_EQ(reader.get(), first);
    writer->Stop();
  }
}

TEST(StoreAccess, AFullQueueIsRetriedThenGivenUpOrStopped) {
  TempDir dir("servodrift_access_");
  IngestWriterOptions o;
  o.max_queued_jobs = 1;
  auto writer = OpenWriter(dir.file("a.db"), o);
  // Hold the writer thread in a job, then fill the one queue slot.
  std::promise<void> release;
  std::shared_future<void> released = release.get_future().share();
  std::promise<void> entered;
  ASSERT_TRUE(writer->TrySubmit(
      [&entered, released](Store&) {
        entered.set_value();
        released.wait();
      },
      nullptr));
  entered.get_future().wait();
  std::atomic<int> done_calls{0};
  ASSERT_TRUE(SubmitWrite<std::int64_t>(
      *writer, [](Store& s) { return CreateTable(s, "T1"); },
      [&done_calls](core::Result<std::int64_t> r) {
        EXPECT_TRUE(r.ok());
        ++done_calls;
      }));
  // Refused: nothing queued, `done` never called.
  EXPECT_FALSE(SubmitWrite<std::int64_t>(
      *writer, [](Store& s) { return CreateTable(s, "T2"); },
      [&done_calls](core::Result<std::int64_t>) { done_calls += 100; }));

  WriteWait wait;
  wait.max_wait = 100ms;
  wait.retry = 10ms;
  const auto t0 = std::chrono::steady_clock::now();
  auto full = WriteAndWait<std::int64_t>(
      *writer, [](Store& s) { return CreateTable(s, "T3"); }, wait);
  ASSERT_FALSE(full.ok());
  EXPECT_EQ(full.error().code, servodrift::core::ErrorCode::kQueueFull);
  EXPECT_GE(std::chrono::steady_clock::now() - t0, 100ms);

  int pauses = 0;
  wait.max_wait = 60s;
  wait.pause = [&pauses](std::chrono::milliseconds d) {
    EXPECT_EQ(d, 10ms);
    return ++pauses == 3;  // stopping at the third wait
  };
  auto stopped = WriteAndWait<std::int64_t>(
      *writer, [](Store& s) { return CreateTable(s, "T4"); }, wait);
  ASSERT_FALSE(stopped.ok());
  EXPECT_EQ(stopped.error().code, servodrift::core::ErrorCode::kStopped);
  EXPECT_EQ(pauses, 3);

  // Room again: a waiting write goes through once the queue drains.
  std::thread unblock([&release] {
    std::this_thread::sleep_for(50ms);
    release.set_value();
  });
  wait.pause = {};
  auto later = WriteAndWait<std::int64_t>(
      *writer, [](Store& s) { return CreateTable(s, "T5"); }, wait);
  unblock.join();
  ASSERT_TRUE(later.ok()) << later.error().message;
  writer->Stop();
  EXPECT_EQ(done_calls.load(), 1);
  std::unique_ptr<StoreReader> reader;
  auto tables = ReadStore(*writer, reader, [](StoreReader& r) { return r.ListTables(); });
  ASSERT_TRUE(tables.ok());
  ASSERT_EQ(tables->size(), 2u);  // T1 and T5: the refused and given-up writes never ran
  EXPECT_EQ((*tables)[0].name, "T1");
  EXPECT_EQ((*tables)[1].name, "T5");
}

}  // namespace
}  // namespace servodrift::server
