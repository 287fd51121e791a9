// The single writer of server/storage/ingest_writer.h on a file database:
// order of jobs, completions after the COMMIT, group commit, the bounded
// queue, a failing job inside a group, and the drain on Stop(). The writer
// thread is held in a gate job where a test needs jobs to queue up, so
// nothing here depends on timing.
#include "storage/ingest_writer.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <future>
#include <memory>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "storage/store.h"
#include "support/temp_dir.h"
#include "support/wait_for.h"

namespace servodrift::server {
namespace {

// "T<i>", appended rather than "T" + std::to_string(i): GCC 12 warns falsely
// on that operator+ (-Wrestrict).
std::string TableName(int i) {
  std::string name = "T";
  name += std::to_string(i);
  return name;
}

using test_support::TempDir;
using test_support::WaitFor;
using namespace std::chrono_literals;

std::unique_ptr<IngestWriter> OpenWriter(const std::string& path, IngestWriterOptions o = {}) {
  auto store = Store::Open(path);
  EXPECT_TRUE(store.ok()) << store.error().message;
  if (!store.ok()) return nullptr;
  return std::make_unique<IngestWriter>(std::move(store).value(), nullptr, o);
}

bool TableVisible(const std::string& path, const std::string& name) {
  auto reader = StoreReader::Open(path);
  if (!reader.ok()) return false;
  return (*reader)->GetTable(name).ok();
}

// Holds the writer thread inside one job until Release(): what is submitted
// meanwhile queues up and is taken as one group afterwards.
class Gate {
 public:
  explicit Gate(IngestWriter& writer) : released_(release_.get_future().share()) {
    std::shared_future<void> released = released_;
    auto entered = std::make_shared<std::promise<void>>();
    auto in = entered->get_future();
    ok_ = writer.TrySubmit(
        [entered, released](Store&) {
          entered->set_value();
          released.wait();
        },
        nullptr);
    if (ok_) in.wait();
  }
  ~Gate() { Release(); }
  Gate(const Gate&) = delete;
  Gate& operator=(const Gate&) = delete;
  bool ok() const { return ok_; }
  void Release() {
    if (!done_) release_.set_value();
    done_ = true;
  }

 private:
  std::promise<void> release_;
  std::shared_future<void> released_;
  bool ok_ = false;
  bool done_ = false;
};

// Guards: jobs applied and completed in submission order, one after another.
TEST(IngestWriter, RunsJobsAndCompletionsInSubmissionOrder) {
  TempDir dir("servodrift_writer_");
  auto writer = OpenWriter(dir.file("w.db"));
  ASSERT_NE(writer, nullptr);
  std::mutex mu;
  std::vector<int> applied, completed;
  constexpr int kJobs = 50;
  std::promise<void> all_done;
  for (int i = 0; i < kJobs; ++i) {
    ASSERT_TRUE(writer->TrySubmit(
        [&, i](Store&) {
          std::lock_guard l(mu);
          applied.push_back(i);
        },
        [&, i](const Status& c) {
          EXPECT_TRUE(c.ok());
          std::lock_guard l(mu);
          completed.push_back(i);
          if (i == kJobs - 1) all_done.set_value();
        }));
  }
  all_done.get_future().wait();
  std::lock_guard l(mu);
  ASSERT_EQ(applied.size(), static_cast<std::size_t>(kJobs));
  ASSERT_EQ(completed.size(), static_cast<std::size_t>(kJobs));
  for (int i = 0; i < kJobs; ++i) {
    EXPECT_EQ(applied[static_cast<std::size_t>(i)], i);
    EXPECT_EQ(completed[static_cast<std::size_t>(i)], i);
  }
}

// Guards: `done` fires only after COMMIT — a second (reader) connection
// already sees the job's write when its completion runs.
TEST(IngestWriter, CompletionRunsAfterTheCommitIsVisibleToReaders) {
  TempDir dir("servodrift_writer_");
  const std::string path = dir.file("w.db");
  auto writer = OpenWriter(path);
  ASSERT_NE(writer, nullptr);
  for (const std::string name : {"T1", "T2", "T3"}) {
    std::promise<bool> seen;
    ASSERT_TRUE(writer->TrySubmit([name](Store& s) { ASSERT_TRUE(s.CreateTable(name, 45).ok()); },
                                  [&seen, &path, name](const Status& c) {
                                    EXPECT_TRUE(c.ok());
                                    seen.set_value(TableVisible(path, name));
                                  }));
    EXPECT_TRUE(seen.get_future().get()) << name;
  }
}

// Guards: what queued while a group was applied goes into one transaction
// (one generation step, the same for every job), and max_batch_jobs splits
// a longer queue into several groups.
TEST(IngestWriter, QueuedJobsShareOneGroupTransactionUpToMaxBatchJobs) {
  for (const std::size_t max_batch : {std::size_t{1024}, std::size_t{3}}) {
    TempDir dir("servodrift_writer_");
    const std::string path = dir.file("w.db");
    IngestWriterOptions o;
    o.max_batch_jobs = max_batch;
    auto writer = OpenWriter(path, o);
    ASSERT_NE(writer, nullptr);
    constexpr int kJobs = 7;
    std::mutex mu;
    std::vector<std::uint64_t> generations(kJobs, 0);
    std::atomic<int> done{0};
    std::uint64_t gen_before = 0;
    {
      Gate gate(*writer);
      ASSERT_TRUE(gate.ok());
      gen_before = writer->generation();
      for (int i = 0; i < kJobs; ++i) {
        ASSERT_TRUE(
            writer->TrySubmit([i](Store& s) { ASSERT_TRUE(s.CreateTable(TableName(i), 45).ok()); },
                              [&, i](const Status& c) {
                                EXPECT_TRUE(c.ok());
                                std::lock_guard l(mu);
                                generations[static_cast<std::size_t>(i)] = writer->generation();
                                ++done;
                              }));
      }
      EXPECT_EQ(writer->queued_jobs(), static_cast<std::size_t>(kJobs));
    }
    ASSERT_TRUE(WaitFor([&] { return done.load() == kJobs; }));
    std::lock_guard l(mu);
    // The gate's own group is gen_before + 1; the queued jobs follow.
    const std::uint64_t first = gen_before + 2;
    for (int i = 0; i < kJobs; ++i) {
      const std::uint64_t group = static_cast<std::uint64_t>(i) / max_batch;
      EXPECT_EQ(generations[static_cast<std::size_t>(i)], first + group)
          << "job " << i << " max_batch_jobs " << max_batch;
      EXPECT_TRUE(TableVisible(path, TableName(i)));
    }
  }
}

// Guards: the bound in jobs and in samples — TrySubmit refuses without
// queuing (its `done` never runs) and accepts again once the queue drained.
TEST(IngestWriter, AFullQueueRefusesAndRecovers) {
  TempDir dir("servodrift_writer_");
  IngestWriterOptions o;
  o.max_queued_jobs = 2;
  o.max_queued_samples = 10;
  auto writer = OpenWriter(dir.file("w.db"), o);
  ASSERT_NE(writer, nullptr);
  std::atomic<int> done{0};
  std::atomic<int> refused_done{0};
  const auto count = [&done](const Status& c) {
    EXPECT_TRUE(c.ok());
    ++done;
  };
  {
    Gate gate(*writer);
    ASSERT_TRUE(gate.ok());
    // Samples: 8 fit, 8 + 5 do not, 8 + 2 do.
    EXPECT_TRUE(writer->TrySubmit([](Store&) {}, count, 8));
    EXPECT_FALSE(writer->TrySubmit([](Store&) {}, [&](const Status&) { ++refused_done; }, 5));
    EXPECT_TRUE(writer->TrySubmit([](Store&) {}, count, 2));
    // Jobs: two queued, a third (even without samples) is refused.
    EXPECT_EQ(writer->queued_jobs(), 2u);
    EXPECT_FALSE(writer->TrySubmit([](Store&) {}, [&](const Status&) { ++refused_done; }));
    EXPECT_EQ(writer->queued_jobs(), 2u);
  }
  ASSERT_TRUE(WaitFor([&] { return done.load() == 2; }));
  ASSERT_TRUE(WaitFor([&] { return writer->queued_jobs() == 0; }));
  std::promise<void> again;
  EXPECT_TRUE(writer->TrySubmit([](Store&) {}, [&again](const Status&) { again.set_value(); }, 10));
  EXPECT_EQ(again.get_future().wait_for(5s), std::future_status::ready);
  writer->Stop();
  EXPECT_EQ(refused_done.load(), 0);
}

// Guards the header's promise for a failing job: its failure is its own
// result (kept in its captured state), a job that throws is caught, and the
// other jobs of the same group still commit; every completion runs with the
// group's COMMIT status.
TEST(IngestWriter, AFailingJobDoesNotLoseTheOtherJobsOfItsGroup) {
  TempDir dir("servodrift_writer_");
  const std::string path = dir.file("w.db");
  auto writer = OpenWriter(path);
  ASSERT_NE(writer, nullptr);
  std::atomic<int> done{0};
  std::vector<Status> commits(4, OkStatus());
  auto dup_error = std::make_shared<std::optional<core::ErrorCode>>();
  std::uint64_t gen_before = 0;
  {
    Gate gate(*writer);
    ASSERT_TRUE(gate.ok());
    gen_before = writer->generation();
    const auto record = [&](std::size_t i) {
      return [&, i](const Status& c) {
        commits[i] = c;
        ++done;
      };
    };
    ASSERT_TRUE(
        writer->TrySubmit([](Store& s) { ASSERT_TRUE(s.CreateTable("T1", 45).ok()); }, record(0)));
    ASSERT_TRUE(writer->TrySubmit(
        [dup_error](Store& s) {
          auto t = s.CreateTable("T1", 45);  // taken: this job's own failure
          if (!t.ok()) dup_error->emplace(t.error().code);
        },
        record(1)));
    ASSERT_TRUE(writer->TrySubmit(
        [](Store& s) {
          // Writes inside a write scope, then throws: the scope is undone.
          auto scope = s.BeginWrite();
          if (!scope.ok()) return;
          (void)s.CreateTable("Lost", 45);
          throw std::runtime_error("job failed on purpose");
        },
        record(2)));
    ASSERT_TRUE(
        writer->TrySubmit([](Store& s) { ASSERT_TRUE(s.CreateTable("T2", 45).ok()); }, record(3)));
  }
  ASSERT_TRUE(WaitFor([&] { return done.load() == 4; }));
  for (std::size_t i = 0; i < commits.size(); ++i) {
    EXPECT_TRUE(commits[i].ok()) << "job " << i << ": " << commits[i].error().message;
  }
  ASSERT_TRUE(dup_error->has_value());
  EXPECT_EQ(**dup_error, core::ErrorCode::kAlreadyExists);
  EXPECT_TRUE(TableVisible(path, "T1"));
  EXPECT_TRUE(TableVisible(path, "T2"));
  EXPECT_FALSE(TableVisible(path, "Lost"));
  // All four in the one group after the gate's.
  EXPECT_EQ(writer->generation(), gen_before + 2);
  EXPECT_FALSE(writer->degraded());
}

// Guards: Stop() refuses new jobs at once, yet applies, commits and
// completes every job queued before it, then joins; it is idempotent.
TEST(IngestWriter, StopDrainsQueuedJobs) {
  TempDir dir("servodrift_writer_");
  const std::string path = dir.file("w.db");
  auto writer = OpenWriter(path);
  ASSERT_NE(writer, nullptr);
  constexpr int kJobs = 5;
  std::atomic<int> done{0};
  auto gate = std::make_unique<Gate>(*writer);
  ASSERT_TRUE(gate->ok());
  for (int i = 0; i < kJobs; ++i) {
    ASSERT_TRUE(
        writer->TrySubmit([i](Store& s) { ASSERT_TRUE(s.CreateTable(TableName(i), 45).ok()); },
                          [&done](const Status& c) {
                            EXPECT_TRUE(c.ok());
                            ++done;
                          }));
  }
  std::thread stopper([&] { writer->Stop(); });
  // Stopping: refused from now on, while the queued jobs still wait.
  std::atomic<int> late_accepted{0}, late_done{0};
  EXPECT_TRUE(WaitFor([&] {
    if (writer->TrySubmit([](Store&) {}, [&late_done](const Status&) { ++late_done; })) {
      ++late_accepted;  // accepted before Stop() took effect: drained like the rest
      return false;
    }
    return true;
  }));
  EXPECT_EQ(done.load(), 0);
  gate->Release();
  stopper.join();
  EXPECT_EQ(done.load(), kJobs);
  EXPECT_EQ(writer->queued_jobs(), 0u);
  EXPECT_EQ(late_done.load(), late_accepted.load());
  for (int i = 0; i < kJobs; ++i) EXPECT_TRUE(TableVisible(path, TableName(i)));
  writer->Stop();  // idempotent
  EXPECT_FALSE(writer->TrySubmit([](Store&) {}, nullptr));
}

}  // namespace
}  // namespace servodrift::server
