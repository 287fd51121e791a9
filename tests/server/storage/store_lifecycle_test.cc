// Tests of a run's lifecycle and notes in the store
// (server/storage/store_lifecycle.cc): who/why of finish, metadata edits,
// archive, soft delete and restore, the purge after the grace period with an
// injected clock, the idle timeout with an injected clock, and notes.
#include <gtest/gtest.h>

#include <algorithm>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "storage/store.h"

namespace servodrift::server {
namespace {

constexpr double kT0 = 1.7e9;   // sample time of the first sample (2023-11-14)
constexpr double kNow = 1.8e9;  // the injected wall clock
constexpr double kDay = 86400;

class StoreLifecycleTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto s = Store::Open(":memory:");
    ASSERT_TRUE(s.ok()) << s.error().message;
    store_ = std::move(s).value();
    ASSERT_TRUE(store_->CreateTable("T1", 45).ok());
  }

  std::int64_t MakeRun(const std::string& serial) {
    RunSpec spec;
    spec.gyro_serial = serial;
    spec.table_name = "T1";
    auto run = store_->CreateRun(spec);
    if (!run.ok()) throw std::runtime_error(run.error().message);
    return run->id;
  }

  // n samples at 1 Hz from kT0, committed at wall time `now`.
  void Ingest(std::int64_t run, int n, double now) {
    std::vector<Sample> samples;
    for (int i = 0; i < n; ++i) samples.push_back(Sample{kT0 + i, 0.01 * i, -0.02 * i});
    auto r = store_->InsertSamples(run, samples, now);
    ASSERT_TRUE(r.ok()) << r.error().message;
    ASSERT_EQ(r->accepted, n);
  }

  RunInfo Get(std::int64_t run) {
    auto r = store_->reader().GetRun(run);
    if (!r.ok()) throw std::runtime_error(r.error().message);
    return std::move(r).value();
  }

  std::vector<std::int64_t> Listed(bool archived, bool deleted) {
    RunFilter f;
    f.include_archived = archived;
    f.include_deleted = deleted;
    auto page = store_->reader().ListRuns(f);
    if (!page.ok()) throw std::runtime_error(page.error().message);
    std::vector<std::int64_t> ids;
    for (const RunInfo& r : page->runs) ids.push_back(r.id);
    return ids;
  }

  std::unique_ptr<Store> store_;
};

TEST_F(StoreLifecycleTest, FinishRecordsWhoWhyAndWhen) {
  const auto run = MakeRun("G1");
  ASSERT_TRUE(store_->FinishRun(run, RunStatus::kAborted, {"admin", "table bumped", kNow}).ok());
  const RunInfo r = Get(run);
  EXPECT_EQ(r.status, RunStatus::kAborted);
  EXPECT_EQ(r.finish_reason, "table bumped");
  EXPECT_EQ(r.finished_by, "admin");
  ASSERT_TRUE(r.finished_at.has_value());
  EXPECT_EQ(*r.finished_at, kNow);
  EXPECT_EQ(store_->FinishRun(run, RunStatus::kFinished).error().code,
            core::ErrorCode::kRunNotActive);
}

TEST_F(StoreLifecycleTest, MetadataEditIsRecorded) {
  const auto run = MakeRun("G1");
  ASSERT_TRUE(store_->UpdateRunMetadata(run, R"({"operator":"kim"})", {"admin", "", kNow}).ok());
  const RunInfo r = Get(run);
  EXPECT_EQ(r.metadata_json, R"({"operator":"kim"})");
  EXPECT_EQ(r.metadata_updated_by, "admin");
  EXPECT_EQ(r.metadata_updated_at.value_or(0), kNow);
  EXPECT_EQ(store_->UpdateRunMetadata(999, "{}", {}).error().code, core::ErrorCode::kNotFound);
}

TEST_F(StoreLifecycleTest, ArchiveAndDeleteHideFromListsUntilRestored) {
  const auto a = MakeRun("G1");
  const auto b = MakeRun("G2");
  const auto c = MakeRun("G3");
  // An active run is neither archived nor deleted.
  EXPECT_EQ(store_->ArchiveRun(a, {}).error().code, core::ErrorCode::kRunActive);
  EXPECT_EQ(store_->DeleteRun(a, {}).error().code, core::ErrorCode::kRunActive);
  ASSERT_TRUE(store_->FinishRun(a).ok());
  ASSERT_TRUE(store_->FinishRun(b).ok());
  ASSERT_TRUE(store_->ArchiveRun(a, {"admin", "", kNow}).ok());
  ASSERT_TRUE(store_->DeleteRun(b, {"admin", "", kNow}).ok());
  EXPECT_EQ(Listed(false, false), std::vector<std::int64_t>({c}));
  EXPECT_EQ(Listed(true, false), std::vector<std::int64_t>({c, a}));
  EXPECT_EQ(Listed(false, true), std::vector<std::int64_t>({c, b}));
  EXPECT_EQ(Listed(true, true), std::vector<std::int64_t>({c, b, a}));
  EXPECT_EQ(Get(a).archived_by, "admin");
  EXPECT_EQ(Get(b).deleted_at.value_or(0), kNow);
  // A second delete keeps the first mark: the grace period does not restart.
  ASSERT_TRUE(store_->DeleteRun(b, {"other", "", kNow + kDay}).ok());
  EXPECT_EQ(Get(b).deleted_at.value_or(0), kNow);
  EXPECT_EQ(Get(b).deleted_by, "admin");
  // A deleted run takes no edits or notes, and is not scheduled.
  EXPECT_EQ(store_->UpdateRunMetadata(b, "{}", {}).error().code, core::ErrorCode::kRunDeleted);
  EXPECT_EQ(store_->ArchiveRun(b, {}).error().code, core::ErrorCode::kRunDeleted);
  EXPECT_EQ(store_->AddNote({b, kT0, {}, "x", "admin", {}}).error().code,
            core::ErrorCode::kRunDeleted);
  auto sched = store_->reader().ListRunsToSchedule();
  ASSERT_TRUE(sched.ok());
  EXPECT_EQ(std::count(sched->begin(), sched->end(), b), 0);
  EXPECT_EQ(std::count(sched->begin(), sched->end(), a), 1);  // no campaign result yet
  ASSERT_TRUE(store_->RestoreRun(a, {}).ok());
  ASSERT_TRUE(store_->RestoreRun(b, {}).ok());
  EXPECT_EQ(Listed(false, false), std::vector<std::int64_t>({c, b, a}));
  EXPECT_FALSE(Get(b).deleted_at.has_value());
  EXPECT_EQ(store_->RestoreRun(999, {}).error().code, core::ErrorCode::kNotFound);
}

TEST_F(StoreLifecycleTest, PurgeRemovesOnlyRunsPastTheGracePeriod) {
  const auto old_run = MakeRun("G1");
  const auto young_run = MakeRun("G2");
  const auto kept = MakeRun("G3");
  for (auto id : {old_run, young_run, kept}) {
    Ingest(id, 100, kNow - 40 * kDay);
    ASSERT_TRUE(store_->FinishRun(id).ok());
  }
  ASSERT_TRUE(store_->AddNote({old_run, kT0, {}, "bumped", "admin", {}}).ok());
  ASSERT_TRUE(store_->DeleteRun(old_run, {"admin", "", kNow - 31 * kDay}).ok());
  ASSERT_TRUE(store_->DeleteRun(young_run, {"admin", "", kNow - 29 * kDay}).ok());
  // Grace period 30 days, clock kNow.
  auto purged = store_->PurgeDeletedRuns(kNow - 30 * kDay);
  ASSERT_TRUE(purged.ok()) << purged.error().message;
  EXPECT_EQ(*purged, std::vector<std::int64_t>({old_run}));
  EXPECT_EQ(store_->reader().GetRun(old_run).error().code, core::ErrorCode::kNotFound);
  EXPECT_EQ(store_->reader().ListNotes(old_run).error().code, core::ErrorCode::kNotFound);
  // Its samples are gone with it; the others keep theirs.
  EXPECT_EQ(store_->reader().CountSamples(old_run, {}).error().code, core::ErrorCode::kNotFound);
  EXPECT_EQ(store_->reader().CountSamples(young_run, {}).value(), 100);
  EXPECT_EQ(Get(kept).samples, 100);
  // Nothing more until the young one's grace period ends.
  EXPECT_TRUE(store_->PurgeDeletedRuns(kNow - 30 * kDay)->empty());
  EXPECT_EQ(*store_->PurgeDeletedRuns(kNow + 2 * kDay - 30 * kDay),
            std::vector<std::int64_t>({young_run}));
  EXPECT_EQ(Get(kept).samples, 100);
}

TEST_F(StoreLifecycleTest, PurgeIsBatched) {
  std::vector<std::int64_t> ids;
  for (int i = 0; i < 5; ++i) {
    ids.push_back(MakeRun(std::string("G") + std::to_string(i)));
    ASSERT_TRUE(store_->FinishRun(ids.back()).ok());
    ASSERT_TRUE(store_->DeleteRun(ids.back(), {"admin", "", kNow - 40 * kDay + i}).ok());
  }
  EXPECT_EQ(*store_->PurgeDeletedRuns(kNow, 3),
            std::vector<std::int64_t>({ids[0], ids[1], ids[2]}));
  EXPECT_EQ(*store_->PurgeDeletedRuns(kNow, 3), std::vector<std::int64_t>({ids[3], ids[4]}));
}

TEST_F(StoreLifecycleTest, IdleTimeoutUsesTheLastCommitNotTheSampleTime) {
  const auto fed = MakeRun("G1");
  const auto silent = MakeRun("G2");  // created now (wall clock), no samples
  const auto backfilled = MakeRun("G3");
  Ingest(fed, 10, kNow - 7200);          // last commit 2 h before kNow
  Ingest(backfilled, 10, kNow - 600);    // old samples (kT0), committed 10 min ago
  const double wall = NowUnixSeconds();  // `silent` was created about now
  EXPECT_EQ(store_->FinishIdleRuns(kNow, 0).error().code, core::ErrorCode::kInvalidArgument);
  // Idle timeout 1 h at kNow: only `fed` (silent was created at the real
  // wall clock, long before kNow in 2027: also idle).
  auto finished = store_->FinishIdleRuns(kNow, 3600);
  ASSERT_TRUE(finished.ok()) << finished.error().message;
  std::vector<std::int64_t> expected = {fed};
  if (wall <= kNow - 3600) expected = {fed, silent};
  EXPECT_EQ(*finished, expected);
  const RunInfo r = Get(fed);
  EXPECT_EQ(r.status, RunStatus::kFinished);
  EXPECT_EQ(r.finish_reason, "idle_timeout");
  EXPECT_EQ(r.finished_by, "scheduler");
  EXPECT_EQ(r.finished_at.value_or(0), kNow);
  EXPECT_EQ(r.last_ingest_at.value_or(0), kNow - 7200);
  EXPECT_EQ(Get(backfilled).status, RunStatus::kActive);
  // An ended run takes no more samples; a second pass finishes nothing more.
  EXPECT_EQ(store_->InsertSamples(fed, std::vector<Sample>{{kT0 + 100, 0, 0}}, kNow).error().code,
            core::ErrorCode::kRunNotActive);
  EXPECT_TRUE(store_->FinishIdleRuns(kNow, 3600)->empty());
  // Ten minutes later the backfilled run is idle too.
  EXPECT_EQ(*store_->FinishIdleRuns(kNow + 3000 + 1, 3600),
            std::vector<std::int64_t>({backfilled}));
}

TEST_F(StoreLifecycleTest, NotesAddListRangeAndDelete) {
  const auto a = MakeRun("G1");
  const auto b = MakeRun("G2");
  auto n1 = store_->AddNote({a, kT0 + 100, kT0 + 200, "door open", "kim", kNow});
  auto n2 = store_->AddNote({a, kT0 + 50, {}, "table bumped\nat 14:02", "admin", kNow});
  auto n3 = store_->AddNote({b, kT0 + 5000, {}, "other run", "admin", kNow});
  ASSERT_TRUE(n1.ok() && n2.ok() && n3.ok());
  EXPECT_EQ(n1->author, "kim");
  auto list = store_->reader().ListNotes(a);
  ASSERT_TRUE(list.ok());
  ASSERT_EQ(list->size(), 2u);
  EXPECT_EQ((*list)[0].id, n2->id);  // by time
  EXPECT_FALSE((*list)[0].t_to_s.has_value());
  EXPECT_EQ((*list)[1].t_to_s.value_or(0), kT0 + 200);
  EXPECT_EQ((*list)[0].text, "table bumped\nat 14:02");
  // Overlap with [from, to): a range note that started before `from` is in.
  auto between = store_->reader().ListNotesBetween(kT0 + 150, kT0 + 6000);
  ASSERT_TRUE(between.ok());
  ASSERT_EQ(between->size(), 2u);
  EXPECT_EQ((*between)[0].id, n1->id);
  EXPECT_EQ((*between)[1].id, n3->id);
  EXPECT_TRUE(store_->reader().ListNotesBetween(kT0 + 201, kT0 + 5000)->empty());
  // Bad notes.
  EXPECT_EQ(store_->AddNote({a, kT0, {}, "", "admin", {}}).error().code,
            core::ErrorCode::kInvalidArgument);
  EXPECT_EQ(store_->AddNote({a, kT0, kT0 - 1, "x", "admin", {}}).error().code,
            core::ErrorCode::kInvalidArgument);
  EXPECT_EQ(store_->AddNote({999, kT0, {}, "x", "admin", {}}).error().code,
            core::ErrorCode::kNotFound);
  // Delete.
  auto gone = store_->DeleteNote(n1->id);
  ASSERT_TRUE(gone.ok());
  EXPECT_EQ(gone->text, "door open");
  EXPECT_EQ(store_->reader().ListNotes(a)->size(), 1u);
  EXPECT_EQ(store_->DeleteNote(n1->id).error().code, core::ErrorCode::kNotFound);
}

}  // namespace
}  // namespace servodrift::server
