// Tests of the storage layer (server/storage/store.cc) on ":memory:" and on real
// files: entities, tokens, sample semantics (duplicates,
// conflicts, any order, blocks), persistence across reopen, queries, and WAL
// readers next to an open writer transaction.
#include "storage/store.h"

#include <gtest/gtest.h>
#include <stdlib.h>

#include <algorithm>
#include <bit>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <map>
#include <numbers>
#include <random>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "support/temp_dir.h"

namespace servodrift::server {
namespace {

namespace fs = std::filesystem;

constexpr double kT0 = 1.7e9;   // 2023-11-14, a valid Unix time
constexpr double kNow = 1.8e9;  // "now" passed to InsertSamples
constexpr double kDt = 0.1;     // 10 Hz
constexpr double kEps = 1e-12;  // exact storage of doubles is expected
// Tolerances, named for what they bound.
constexpr double kTimeKeyTolS = 1e-6;          // a t read back: times are stored as µs keys
constexpr double kCoverageTol = 1e-6;          // coverage of a run without gaps
constexpr double kGappedCoverageTol = 0.01;    // coverage of a run with a gap
constexpr double kIntervalTolS = 1e-9;         // the sample interval and gap threshold, s
constexpr double kJitteredIntervalRel = 0.05;  // the interval of jittered samples, relative

using servodrift::test_support::TempDir;

std::unique_ptr<Store> OpenStore(const std::string& path, int max_block = 1024) {
  StoreOptions o;
  o.max_block_samples = max_block;
  auto s = Store::Open(path, o);
  if (!s.ok()) throw std::runtime_error(std::string(s.error().name()) + ": " + s.error().message);
  return std::move(s).value();
}

// A smooth signal: a sample at index i of a 10 Hz stream.
Sample At(std::int64_t i) {
  const double t = kT0 + static_cast<double>(i) * kDt;
  return Sample{t, 10 * std::sin(static_cast<double>(i) * 1e-3),
                5 * std::cos(static_cast<double>(i) * 7e-4)};
}

std::vector<Sample> Range(std::int64_t begin, std::int64_t end) {
  std::vector<Sample> out;
  for (std::int64_t i = begin; i < end; ++i) out.push_back(At(i));
  return out;
}

// Order-independent checksum of a set of samples (sum of per-sample mixes).
std::uint64_t Mix(std::uint64_t h) {
  h ^= h >> 33;
  h *= 0xff51afd7ed558ccdULL;
  h ^= h >> 33;
  h *= 0xc4ceb9fe1a85ec53ULL;
  return h ^ (h >> 33);
}
std::uint64_t SampleHash(const Sample& s) {
  return Mix(static_cast<std::uint64_t>(TimeKeyUs(s.t_s)) ^
             Mix(std::bit_cast<std::uint64_t>(s.theta_x_deg) ^
                 Mix(std::bit_cast<std::uint64_t>(s.theta_y_deg))));
}
struct Digest {
  std::int64_t count = 0;
  std::uint64_t sum = 0;
  bool operator==(const Digest&) const = default;
};
Digest DigestOf(std::span<const Sample> samples) {
  Digest d;
  for (const Sample& s : samples) ++d.count, d.sum += SampleHash(s);
  return d;
}

// Everything stored for a run, in the order ReadSamples gives it.
std::vector<Sample> ReadAll(StoreReader& r, std::int64_t run) {
  std::vector<Sample> out;
  auto n = r.ReadSamples(run, {}, [&](std::span<const Sample> b) {
    EXPECT_FALSE(b.empty());
    out.insert(out.end(), b.begin(), b.end());
    return true;
  });
  EXPECT_TRUE(n.ok()) << (n.ok() ? "" : n.error().message);
  if (n.ok()) {
    EXPECT_EQ(*n, static_cast<std::int64_t>(out.size()));
  }
  return out;
}

// Checks the block invariants directly in the table: sorted, non-overlapping,
// within the size limit, summaries consistent, counts matching the run row.
void ExpectBlocksConsistent(Store& store, std::int64_t run) {
  auto st = store.db().Prepare(
      "SELECT block_start_us, block_end_us, count, length(data) FROM sample_blocks "
      "WHERE run_id = ?1 ORDER BY block_start_us");
  ASSERT_TRUE(st.ok());
  st.value().Bind(1, run);
  std::int64_t prev_end = std::numeric_limits<std::int64_t>::min();
  std::int64_t total = 0;
  for (;;) {
    auto row = st.value().Step();
    ASSERT_TRUE(row.ok());
    if (!*row) break;
    const std::int64_t start = st.value().ColumnInt64(0), end = st.value().ColumnInt64(1);
    const std::int64_t count = st.value().ColumnInt64(2);
    EXPECT_GT(start, prev_end);
    EXPECT_GE(end, start);
    EXPECT_GE(count, 1);
    EXPECT_LE(count, store.max_block_samples());
    EXPECT_EQ(st.value().ColumnInt64(3), count * 24);
    prev_end = end;
    total += count;
  }
  auto info = store.reader().GetRun(run);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->samples, total);
}

struct Fixture {
  std::unique_ptr<Store> store;
  std::int64_t run = 0;
  std::string run_token, table_token;
};

Fixture Make(const std::string& path, int max_block = 1024) {
  Fixture f;
  f.store = OpenStore(path, max_block);
  auto table = f.store->CreateTable("T1", 45.5);
  if (!table.ok()) throw std::runtime_error(table.error().message);
  f.table_token = table->ingest_token;
  RunSpec spec;
  spec.gyro_serial = "G-001";
  spec.gyro_model = "FOG-X";
  spec.table_name = "T1";
  auto run = f.store->CreateRun(spec);
  if (!run.ok()) throw std::runtime_error(run.error().message);
  f.run = run->id;
  f.run_token = run->ingest_token;
  return f;
}

InsertResult InsertOk(Store& store, std::int64_t run, std::span<const Sample> s) {
  auto r = store.InsertSamples(run, s, kNow);
  if (!r.ok()) throw std::runtime_error(std::string(r.error().name()) + ": " + r.error().message);
  return std::move(r).value();
}

// --- tokens and validation ----------------------------------------------------

TEST(Tokens, AreRandomHexAndHashedComparisonWorks) {
  auto a = GenerateToken(), b = GenerateToken();
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->size(), 64u);
  EXPECT_NE(*a, *b);
  EXPECT_EQ(a->find_first_not_of("0123456789abcdef"), std::string::npos);
  const std::string h = HashToken(*a);
  EXPECT_EQ(h.size(), 32u);
  EXPECT_TRUE(TokenMatches(*a, h));
  EXPECT_FALSE(TokenMatches(*b, h));
  EXPECT_FALSE(TokenMatches("", h));
  EXPECT_FALSE(TokenMatches(*a, h.substr(0, 31)));
}

TEST(ValidateSample, RejectsWithReasons) {
  EXPECT_EQ(ValidateSample(kT0, 1, 2, kNow), std::nullopt);
  EXPECT_EQ(ValidateSample(kT0, 90, -90, kNow), std::nullopt);
  EXPECT_EQ(ValidateSample(NAN, 1, 2, kNow), "non-finite value");
  EXPECT_EQ(ValidateSample(kT0, INFINITY, 2, kNow), "non-finite value");
  EXPECT_EQ(ValidateSample(kT0, 1, NAN, kNow), "non-finite value");
  EXPECT_EQ(ValidateSample(kT0, 90.001, 0, kNow), "|theta_x| > 90 deg");
  EXPECT_EQ(ValidateSample(kT0, 0, -91, kNow), "|theta_y| > 90 deg");
  EXPECT_EQ(ValidateSample(946684799.9, 0, 0, kNow), "t before 2000-01-01");
  EXPECT_EQ(ValidateSample(946684800.0, 0, 0, kNow), std::nullopt);
  EXPECT_EQ(ValidateSample(kNow + 86400.5, 0, 0, kNow), "t more than one day in the future");
  EXPECT_EQ(ValidateSample(kNow + 86399, 0, 0, kNow), std::nullopt);
}

TEST(TimeKey, RoundsToMicroseconds) {
  EXPECT_EQ(TimeKeyUs(1.0000004), 1000000);
  EXPECT_EQ(TimeKeyUs(1.0000006), 1000001);
  EXPECT_EQ(TimeKeyUs(kT0 + 0.1), 1700000000100000);
}

// --- tables, gyros, runs --------------------------------------------------------

TEST(Store, TablesAreUniqueAndTokensChecked) {
  auto store = OpenStore(":memory:");
  auto t = store->CreateTable("lab-A", 52.2);
  ASSERT_TRUE(t.ok());
  EXPECT_GT(t->id, 0);
  EXPECT_EQ(t->name, "lab-A");
  EXPECT_EQ(t->ingest_token.size(), 64u);
  auto dup = store->CreateTable("lab-A", 1);
  ASSERT_FALSE(dup.ok());
  EXPECT_EQ(dup.error().name(), "already_exists");
  EXPECT_EQ(store->CreateTable("", 1).error().name(), "invalid_argument");
  EXPECT_EQ(store->CreateTable("x", 91).error().name(), "invalid_argument");
  EXPECT_EQ(store->CreateTable("x", NAN).error().name(), "invalid_argument");
  ASSERT_TRUE(store->CreateTable("lab-0", -33.9).ok());

  auto list = store->reader().ListTables();
  ASSERT_TRUE(list.ok());
  ASSERT_EQ(list->size(), 2u);
  EXPECT_EQ((*list)[0].name, "lab-0");
  EXPECT_EQ((*list)[1].latitude_deg, 52.2);

  StoreReader& r = store->reader();
  EXPECT_TRUE(*r.CheckTableToken("lab-A", t->ingest_token));
  EXPECT_FALSE(*r.CheckTableToken("lab-A", t->ingest_token + "0"));
  EXPECT_FALSE(*r.CheckTableToken("lab-0", t->ingest_token));
  EXPECT_FALSE(*r.CheckTableToken("nope", t->ingest_token));
  // The plain token is not stored anywhere.
  auto st = store->db().Prepare("SELECT COUNT(*) FROM servo_tables WHERE token_hash = ?1");
  ASSERT_TRUE(st.ok());
  st.value().Bind(1, t->ingest_token);
  ASSERT_TRUE(*st.value().Step());
  EXPECT_EQ(st.value().ColumnInt64(0), 0);
}

// Names that display alike must be alike: control characters (NUL among
// them), invalid UTF-8 and unbounded lengths are refused with the reason.
TEST(Store, NamesAndSerialsRefuseControlCharactersAndOverlongText) {
  auto store = OpenStore(":memory:");
  using namespace std::string_literals;
  for (const std::string& bad : {"nul\0x"s, "tab\there"s, "del\x7f"s, "c1\xc2\x85"s, "bad\xff"s,
                                 "over\xc0\xafl"s, std::string(129, 'a'), ""s}) {
    auto t = store->CreateTable(bad, 10);
    ASSERT_FALSE(t.ok()) << bad.size();
    EXPECT_EQ(t.error().name(), "invalid_argument");
    EXPECT_NE(t.error().message.find("table name"), std::string::npos) << t.error().message;
    auto g = store->GetOrCreateGyro(bad);
    ASSERT_FALSE(g.ok());
    EXPECT_EQ(g.error().name(), "invalid_argument");
  }
  ASSERT_TRUE(store->CreateTable("T1", 10).ok());
  RunSpec spec;
  spec.table_name = "T1";
  spec.gyro_serial = "G\n1";
  auto r = store->CreateRun(spec);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error().message.find("control character"), std::string::npos) << r.error().message;
  // Non-ASCII text, '/' and exactly the limit are fine.
  EXPECT_TRUE(store->CreateTable("Drehtisch Süd/3 – 角", 10).ok());
  EXPECT_TRUE(store->CreateTable(std::string(128, 'b'), 10).ok());
  EXPECT_TRUE(store->GetOrCreateGyro("ESG/0101", "ESG-2").ok());
}

// Metadata keys are names too (at every depth); the object is bounded in size
// and depth, and must be an object.
TEST(Store, RunMetadataKeysAreNamesAndTheObjectIsBounded) {
  auto store = OpenStore(":memory:");
  ASSERT_TRUE(store->CreateTable("T1", 10).ok());
  RunSpec spec;
  spec.table_name = "T1";
  spec.gyro_serial = "G-1";
  const auto refused = [&](const std::string& metadata, const std::string& why) {
    spec.metadata_json = metadata;
    auto r = store->CreateRun(spec);
    if (r.ok()) return ::testing::AssertionFailure() << metadata << " was accepted";
    if (r.error().name() != "invalid_argument" ||
        r.error().message.find(why) == std::string::npos) {
      return ::testing::AssertionFailure() << r.error().name() << ": " << r.error().message;
    }
    return ::testing::AssertionSuccess();
  };
  EXPECT_TRUE(refused(R"({"op\u0000x": 1})", "metadata key contains a control character"));
  EXPECT_TRUE(refused(R"({"rig": {"a\tb": 1}})", "metadata key contains a control character"));
  EXPECT_TRUE(refused(R"({"list": [{"\u0085": 1}]})", "metadata key contains a control"));
  EXPECT_TRUE(refused(R"({"": 1})", "metadata key is empty"));
  EXPECT_TRUE(refused("{\"" + std::string(129, 'k') + "\": 1}", "longer than 128 bytes"));
  EXPECT_TRUE(refused("[1, 2]", "not a JSON object"));
  EXPECT_TRUE(refused("{nope", "not a JSON object"));
  EXPECT_TRUE(refused(R"({"a":[[[[[[[[[1]]]]]]]]]})", "nested deeper than 8"));
  EXPECT_TRUE(refused("{\"notes\": \"" + std::string(16 * 1024, 'x') + "\"}", "longer than"));
  // Values may hold any text; keys at the limit and nesting at the limit pass.
  spec.metadata_json = "{\"" + std::string(128, 'k') +
                       R"(": "line 1\nline 2", "rig": {"firmware": "4.2/7", "a": [[[[[[1]]]]]]}})";
  auto ok = store->CreateRun(spec);
  ASSERT_TRUE(ok.ok()) << ok.error().message;
  auto run = store->reader().GetRun(ok->id);
  ASSERT_TRUE(run.ok());
  EXPECT_EQ(run->metadata_json, spec.metadata_json);
}

TEST(Store, GyrosAreCreatedImplicitlyAndKeepTheirModel) {
  auto store = OpenStore(":memory:");
  auto g = store->GetOrCreateGyro("S1");
  ASSERT_TRUE(g.ok());
  EXPECT_EQ(g->model, "");
  auto g2 = store->GetOrCreateGyro("S1", "M1");
  ASSERT_TRUE(g2.ok());
  EXPECT_EQ(g2->id, g->id);
  EXPECT_EQ(g2->model, "M1");
  auto g3 = store->GetOrCreateGyro("S1", "M2");  // known model stays
  EXPECT_EQ(g3->model, "M1");
  EXPECT_EQ(store->GetOrCreateGyro("").error().name(), "invalid_argument");
  EXPECT_EQ(store->reader().GetGyro("S9").error().name(), "not_found");
}

TEST(Store, RunsAreCreatedListedFinishedAndAuthenticated) {
  Fixture f = Make(":memory:");
  Store& s = *f.store;
  StoreReader& r = s.reader();

  auto info = r.GetRun(f.run);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->gyro_serial, "G-001");
  EXPECT_EQ(info->gyro_model, "FOG-X");
  EXPECT_EQ(info->table_name, "T1");
  EXPECT_EQ(info->latitude_deg, 45.5);
  EXPECT_EQ(info->status, RunStatus::kActive);
  EXPECT_EQ(info->plan.fit_h, 24);
  EXPECT_EQ(info->samples, 0);
  EXPECT_FALSE(info->first_t);
  EXPECT_EQ(RunStage(*info), "waiting");
  EXPECT_EQ(info->limits_json, "{}");

  EXPECT_TRUE(*r.CheckRunToken(f.run, f.run_token));
  EXPECT_FALSE(*r.CheckRunToken(f.run, f.table_token));
  EXPECT_FALSE(*r.CheckRunToken(f.run, ""));
  EXPECT_FALSE(*r.CheckRunToken(f.run + 100, f.run_token));

  RunSpec bad;
  bad.gyro_serial = "G-002";
  bad.table_name = "missing";
  EXPECT_EQ(s.CreateRun(bad).error().name(), "not_found");
  bad.table_name = "T1";
  bad.plan.fit_h = -1;
  EXPECT_EQ(s.CreateRun(bad).error().name(), "invalid_argument");

  // Five more runs: two gyros, custom plan and JSON.
  std::vector<std::int64_t> ids{f.run};
  for (int i = 0; i < 5; ++i) {
    RunSpec spec;
    spec.gyro_serial = i % 2 == 0 ? "G-002" : "G-003";
    spec.table_name = "T1";
    spec.plan = TestPlan{1, 2, 3};
    spec.limits_json = R"({"bias_deg_h": 0.01})";
    spec.metadata_json = R"({"operator": "kim"})";
    auto run = s.CreateRun(spec);
    ASSERT_TRUE(run.ok());
    EXPECT_NE(run->ingest_token, f.run_token);
    ids.push_back(run->id);
  }
  auto six = r.GetRun(ids[5]);
  ASSERT_TRUE(six.ok());
  EXPECT_EQ(six->plan.eval_h, 3);
  EXPECT_EQ(six->limits_json, R"({"bias_deg_h": 0.01})");
  EXPECT_EQ(six->metadata_json, R"({"operator": "kim"})");

  // Pagination newest first, two at a time.
  RunFilter page_filter;
  page_filter.limit = 2;
  std::vector<std::int64_t> seen;
  for (;;) {
    auto page = r.ListRuns(page_filter);
    ASSERT_TRUE(page.ok());
    for (const RunInfo& run : page->runs) seen.push_back(run.id);
    if (!page->next_cursor) break;
    page_filter.cursor = page->next_cursor;
  }
  std::vector<std::int64_t> expected(ids.rbegin(), ids.rend());
  EXPECT_EQ(seen, expected);

  RunFilter by_gyro;
  by_gyro.gyro_serial = "G-002";
  EXPECT_EQ(r.ListRuns(by_gyro)->runs.size(), 3u);
  by_gyro.table_name = "T1";
  EXPECT_EQ(r.ListRuns(by_gyro)->runs.size(), 3u);
  by_gyro.table_name = "T2";
  EXPECT_EQ(r.ListRuns(by_gyro)->runs.size(), 0u);

  // Finish: status, finished_at, no more samples, not twice.
  ASSERT_TRUE(s.FinishRun(ids[1]).ok());
  ASSERT_TRUE(s.FinishRun(ids[2], RunStatus::kAborted).ok());
  EXPECT_EQ(s.FinishRun(ids[1]).error().name(), "run_not_active");
  EXPECT_EQ(s.FinishRun(9999).error().name(), "not_found");
  EXPECT_EQ(s.FinishRun(ids[3], RunStatus::kActive).error().name(), "invalid_argument");
  auto finished = r.GetRun(ids[1]);
  EXPECT_EQ(finished->status, RunStatus::kFinished);
  EXPECT_TRUE(finished->finished_at);
  RunFilter active;
  active.status = RunStatus::kActive;
  EXPECT_EQ(r.ListRuns(active)->runs.size(), 4u);
  const auto one = Range(0, 1);
  EXPECT_EQ(s.InsertSamples(ids[1], one, kNow).error().name(), "run_not_active");
  EXPECT_EQ(s.InsertSamples(4242, one, kNow).error().name(), "not_found");
  EXPECT_EQ(r.GetRun(4242).error().name(), "not_found");
}

TEST(Store, ActiveRunForTableAndOpenOrResume) {
  Fixture f = Make(":memory:");
  StoreReader& r = f.store->reader();
  auto id = r.ActiveRunForTable("T1", "G-001");
  ASSERT_TRUE(id.ok());
  EXPECT_EQ(*id, f.run);
  EXPECT_EQ(r.ActiveRunForTable("T1", "G-999").error().name(), "not_found");
  bool created = true;
  auto resumed = f.store->OpenOrResumeRun("T1", "G-001", &created);
  ASSERT_TRUE(resumed.ok());
  EXPECT_EQ(*resumed, f.run);
  EXPECT_FALSE(created);
  ASSERT_TRUE(f.store->FinishRun(f.run).ok());
  auto fresh = f.store->OpenOrResumeRun("T1", "G-001", &created);
  ASSERT_TRUE(fresh.ok());
  EXPECT_NE(*fresh, f.run);
  EXPECT_TRUE(created);
  EXPECT_EQ(*r.ActiveRunForTable("T1", "G-001"), *fresh);
  EXPECT_EQ(f.store->OpenOrResumeRun("T9", "G-001").error().name(), "not_found");
}

// --- samples -----------------------------------------------------------------------

TEST(Samples, InOrderBatchesAcrossBlocksReadBackExactly) {
  Fixture f = Make(":memory:", 64);
  const auto all = Range(0, 5000);
  for (std::size_t i = 0; i < all.size(); i += 500) {
    auto r = InsertOk(*f.store, f.run, std::span(all).subspan(i, 500));
    EXPECT_EQ(r.accepted, 500);
    EXPECT_EQ(r.duplicates, 0);
    EXPECT_TRUE(r.conflicts.empty());
    EXPECT_TRUE(r.invalid.empty());
    ASSERT_TRUE(r.newest_t_s);
    EXPECT_NEAR(*r.newest_t_s, all[i + 499].t_s, kTimeKeyTolS);
  }
  const auto back = ReadAll(f.store->reader(), f.run);
  ASSERT_EQ(back.size(), all.size());
  for (std::size_t i = 0; i < all.size(); ++i) {
    EXPECT_NEAR(back[i].t_s, all[i].t_s, kTimeKeyTolS);
    EXPECT_EQ(back[i].theta_x_deg, all[i].theta_x_deg);
    EXPECT_EQ(back[i].theta_y_deg, all[i].theta_y_deg);
  }
  EXPECT_EQ(DigestOf(back), DigestOf(all));
  ExpectBlocksConsistent(*f.store, f.run);
  auto info = f.store->reader().GetRun(f.run);
  EXPECT_EQ(info->samples, 5000);
  EXPECT_NEAR(*info->first_t, all.front().t_s, kTimeKeyTolS);
  EXPECT_NEAR(*info->last_t, all.back().t_s, kTimeKeyTolS);
  EXPECT_NEAR(info->coverage, 1.0, kCoverageTol);
  EXPECT_NEAR(**f.store->reader().LastSampleTime(f.run), all.back().t_s, kTimeKeyTolS);
}

TEST(Samples, DuplicatesAreCountedAndStoredOnce) {
  Fixture f = Make(":memory:", 64);
  const auto batch = Range(0, 300);
  EXPECT_EQ(InsertOk(*f.store, f.run, batch).accepted, 300);
  auto again = InsertOk(*f.store, f.run, batch);
  EXPECT_EQ(again.accepted, 0);
  EXPECT_EQ(again.duplicates, 300);
  ASSERT_TRUE(again.newest_t_s);  // duplicates are stored, so ackable
  // Overlapping batch, and duplicates inside one batch.
  auto overlap = Range(250, 400);
  overlap.push_back(At(399));
  overlap.push_back(At(10));
  auto r = InsertOk(*f.store, f.run, overlap);
  EXPECT_EQ(r.accepted, 100);
  EXPECT_EQ(r.duplicates, 52);
  EXPECT_TRUE(r.conflicts.empty());
  EXPECT_EQ(ReadAll(f.store->reader(), f.run).size(), 400u);
  EXPECT_EQ(f.store->reader().GetRun(f.run)->samples, 400);
  ExpectBlocksConsistent(*f.store, f.run);
}

TEST(Samples, ConflictsAreRejectedAndNeverOverwrite) {
  Fixture f = Make(":memory:", 64);
  const auto batch = Range(0, 200);
  InsertOk(*f.store, f.run, batch);
  std::vector<Sample> bad{At(200), batch[5], batch[150], At(201), At(201)};
  bad[1].theta_x_deg += 1e-9;  // different value at a stored t (old block)
  bad[2].theta_y_deg = 0;      // in the tail block
  bad[4].theta_x_deg = 1;      // in-batch: the first occurrence (index 3) wins
  // Same t after µs rounding but a different value: also a conflict.
  Sample rounded = batch[7];
  rounded.t_s += 2e-7;
  rounded.theta_x_deg = -1;
  bad.push_back(rounded);
  auto r = InsertOk(*f.store, f.run, bad);
  EXPECT_EQ(r.accepted, 2);
  EXPECT_EQ(r.duplicates, 0);
  ASSERT_EQ(r.conflicts.size(), 4u);
  EXPECT_EQ(r.conflicts[0].index, 1u);
  EXPECT_EQ(r.conflicts[1].index, 2u);
  EXPECT_EQ(r.conflicts[2].index, 4u);
  EXPECT_EQ(r.conflicts[3].index, 5u);
  EXPECT_NEAR(r.conflicts[0].t_s, batch[5].t_s, kTimeKeyTolS);
  EXPECT_NE(r.conflicts[0].reason.find("conflict"), std::string::npos);

  const auto back = ReadAll(f.store->reader(), f.run);
  ASSERT_EQ(back.size(), 202u);
  EXPECT_EQ(back[5].theta_x_deg, batch[5].theta_x_deg);
  EXPECT_EQ(back[7].theta_x_deg, batch[7].theta_x_deg);
  EXPECT_EQ(back[150].theta_y_deg, batch[150].theta_y_deg);
  EXPECT_EQ(back[201].theta_x_deg, At(201).theta_x_deg);
}

TEST(Samples, InvalidSamplesAreListedWithTheirIndexAndSkipped) {
  Fixture f = Make(":memory:");
  std::vector<Sample> batch{
      At(0), {NAN, 0, 0}, At(1), {kT0, 95, 0}, {1e8, 0, 0}, {kNow + 2 * 86400, 0, 0}, At(2)};
  auto r = InsertOk(*f.store, f.run, batch);
  EXPECT_EQ(r.accepted, 3);
  ASSERT_EQ(r.invalid.size(), 4u);
  EXPECT_EQ(r.invalid[0].index, 1u);
  EXPECT_EQ(r.invalid[0].reason, "non-finite value");
  EXPECT_EQ(r.invalid[1].reason, "|theta_x| > 90 deg");
  EXPECT_EQ(r.invalid[2].reason, "t before 2000-01-01");
  EXPECT_EQ(r.invalid[3].index, 5u);
  EXPECT_EQ(r.invalid[3].reason, "t more than one day in the future");
  EXPECT_EQ(ReadAll(f.store->reader(), f.run).size(), 3u);
  // All invalid: no error, nothing stored.
  const std::vector<Sample> junk{{NAN, 0, 0}};
  auto j = InsertOk(*f.store, f.run, junk);
  EXPECT_EQ(j.accepted, 0);
  EXPECT_FALSE(j.newest_t_s);
}

// A run's angle unit: samples are converted to degrees before they are
// validated and stored (schema/0004_angle_unit.sql); a resent sample in the
// same unit is a duplicate.
TEST(Samples, TheRunsAngleUnitIsConvertedToDegreesOnIngest) {
  Fixture f = Make(":memory:");
  const double rad = 3.14159265358979323846 / 180;
  for (AngleUnit unit : {AngleUnit::kRad, AngleUnit::kArcsec}) {
    RunSpec spec;
    spec.gyro_serial = std::string("G-") + AngleUnitName(unit);
    spec.table_name = "T1";
    spec.angle_unit = unit;
    auto run = f.store->CreateRun(spec);
    ASSERT_TRUE(run.ok()) << run.error().message;
    EXPECT_EQ(f.store->reader().GetRun(run->id)->angle_unit, unit);
    const double per = unit == AngleUnit::kRad ? rad : 3600.0;  // units per degree
    // 2° and −0.5°; 100° is over the ±90° rule only after conversion.
    const std::vector<Sample> batch{{kT0, 2 * per, -0.5 * per}, {kT0 + 1, 100 * per, 0}};
    auto r = InsertOk(*f.store, run->id, batch);
    EXPECT_EQ(r.accepted, 1);
    ASSERT_EQ(r.invalid.size(), 1u);
    EXPECT_EQ(r.invalid[0].reason, "|theta_x| > 90 deg");
    const auto back = ReadAll(f.store->reader(), run->id);
    ASSERT_EQ(back.size(), 1u);
    EXPECT_NEAR(back[0].theta_x_deg, 2, 1e-12);
    EXPECT_NEAR(back[0].theta_y_deg, -0.5, 1e-12);
    EXPECT_EQ(InsertOk(*f.store, run->id, std::span(batch).first(1)).duplicates, 1);
  }
  // A table's unit is its runs' default, also for a run opened by a TCP
  // hello; a run may name its own.
  ASSERT_TRUE(f.store->CreateTable("T-rad", 45.5, AngleUnit::kRad).ok());
  EXPECT_EQ(f.store->reader().GetTable("T-rad")->angle_unit, AngleUnit::kRad);
  EXPECT_EQ(f.store->reader().GetTable("T1")->angle_unit, AngleUnit::kDeg);
  auto opened = f.store->OpenOrResumeRun("T-rad", "G-hello");
  ASSERT_TRUE(opened.ok()) << opened.error().message;
  EXPECT_EQ(f.store->reader().GetRun(*opened)->angle_unit, AngleUnit::kRad);
  const std::vector<Sample> one_rad{{kT0, 2 * rad, 0}};
  InsertOk(*f.store, *opened, one_rad);
  EXPECT_NEAR(ReadAll(f.store->reader(), *opened)[0].theta_x_deg, 2, 1e-12);
  RunSpec own;
  own.gyro_serial = "G-own";
  own.table_name = "T-rad";
  own.angle_unit = AngleUnit::kDeg;
  auto own_run = f.store->CreateRun(own);
  ASSERT_TRUE(own_run.ok());
  EXPECT_EQ(f.store->reader().GetRun(own_run->id)->angle_unit, AngleUnit::kDeg);
  // The default is degrees, stored as sent.
  EXPECT_EQ(f.store->reader().GetRun(f.run)->angle_unit, AngleUnit::kDeg);
  const std::vector<Sample> deg{{kT0, 2, -0.5}};
  InsertOk(*f.store, f.run, deg);
  EXPECT_EQ(ReadAll(f.store->reader(), f.run)[0].theta_x_deg, 2);
}

TEST(Samples, OutOfOrderArrivalsMergeSplitAndFillGaps) {
  Fixture f = Make(":memory:", 16);
  // Even indices first (in order), then odd ones shuffled, then a prefix
  // before everything: inserts into old blocks, gaps and before the first.
  std::vector<Sample> even, odd, prefix;
  for (std::int64_t i = 100; i < 1100; ++i) (i % 2 == 0 ? even : odd).push_back(At(i));
  for (std::int64_t i = 0; i < 100; ++i) prefix.push_back(At(i));
  std::mt19937 rng(7);
  std::shuffle(odd.begin(), odd.end(), rng);
  std::shuffle(prefix.begin(), prefix.end(), rng);
  EXPECT_EQ(InsertOk(*f.store, f.run, even).accepted, 500);
  for (std::size_t i = 0; i < odd.size(); i += 37) {
    const std::size_t n = std::min<std::size_t>(37, odd.size() - i);
    EXPECT_EQ(InsertOk(*f.store, f.run, std::span(odd).subspan(i, n)).accepted,
              static_cast<std::int64_t>(n));
  }
  EXPECT_EQ(InsertOk(*f.store, f.run, prefix).accepted, 100);
  // And the stream continues in order at the end.
  EXPECT_EQ(InsertOk(*f.store, f.run, Range(1100, 1200)).accepted, 100);

  const auto all = Range(0, 1200);
  const auto back = ReadAll(f.store->reader(), f.run);
  ASSERT_EQ(back.size(), all.size());
  for (std::size_t i = 0; i < all.size(); ++i) {
    ASSERT_EQ(TimeKeyUs(back[i].t_s), TimeKeyUs(all[i].t_s)) << i;
    ASSERT_EQ(back[i].theta_x_deg, all[i].theta_x_deg) << i;
  }
  ExpectBlocksConsistent(*f.store, f.run);
  // Everything again, shuffled: all duplicates.
  auto again = all;
  std::shuffle(again.begin(), again.end(), rng);
  auto r = InsertOk(*f.store, f.run, again);
  EXPECT_EQ(r.accepted, 0);
  EXPECT_EQ(r.duplicates, 1200);
}

// Random batches (random order, duplicates, conflicts, some rolled back)
// against a std::map model of what must be stored.
TEST(Samples, RandomisedAgainstAModelIncludingRolledBackTransactions) {
  for (const int max_block : {16, 100}) {
    Fixture f = Make(":memory:", max_block);
    std::map<std::int64_t, std::pair<double, double>> model;
    std::mt19937 rng(static_cast<unsigned>(max_block));
    std::uniform_int_distribution<std::int64_t> index(0, 3000);
    std::uniform_int_distribution<int> size(1, 200), coin(0, 9);
    for (int round = 0; round < 120; ++round) {
      auto tx = f.store->Begin();
      ASSERT_TRUE(tx.ok());
      auto staged = model;
      for (int batch = 0; batch < 3; ++batch) {
        std::vector<Sample> samples;
        const int n = size(rng);
        // Mostly near the end (append), sometimes anywhere.
        const std::int64_t base = coin(rng) < 7 ? 2000 + round * 10 : index(rng);
        for (int k = 0; k < n; ++k) {
          Sample s = At(base + (coin(rng) < 8 ? k : index(rng)));
          if (coin(rng) == 0) s.theta_y_deg += 0.5;  // a would-be conflict
          samples.push_back(s);
        }
        std::int64_t acc = 0, dup = 0, conf = 0;
        for (const Sample& s : samples) {
          const auto key = TimeKeyUs(s.t_s);
          auto it = staged.find(key);
          if (it == staged.end()) {
            staged.emplace(key, std::make_pair(s.theta_x_deg, s.theta_y_deg));
            ++acc;
          } else if (it->second == std::make_pair(s.theta_x_deg, s.theta_y_deg)) {
            ++dup;
          } else {
            ++conf;
          }
        }
        auto r = InsertOk(*f.store, f.run, samples);
        ASSERT_EQ(r.accepted, acc) << "round " << round;
        ASSERT_EQ(r.duplicates, dup) << "round " << round;
        ASSERT_EQ(static_cast<std::int64_t>(r.conflicts.size()), conf) << "round " << round;
      }
      if (coin(rng) < 2) {
        tx.value().Rollback();  // the model keeps its previous state
      } else {
        ASSERT_TRUE(tx.value().Commit().ok());
        model = std::move(staged);
      }
    }
    const auto back = ReadAll(f.store->reader(), f.run);
    ASSERT_EQ(back.size(), model.size());
    auto it = model.begin();
    for (const Sample& s : back) {
      ASSERT_EQ(TimeKeyUs(s.t_s), it->first);
      ASSERT_EQ(s.theta_x_deg, it->second.first);
      ASSERT_EQ(s.theta_y_deg, it->second.second);
      ++it;
    }
    ExpectBlocksConsistent(*f.store, f.run);
  }
}

TEST(Samples, CallerTransactionsGroupBatchesAndRollbackDropsThemAll) {
  Fixture f = Make(":memory:", 64);
  {
    auto tx = f.store->Begin();
    ASSERT_TRUE(tx.ok());
    InsertOk(*f.store, f.run, Range(0, 100));
    InsertOk(*f.store, f.run, Range(100, 200));
    EXPECT_EQ(f.store->reader().GetRun(f.run)->samples, 200);  // own writes visible
    // Destroyed without Commit(): rolled back, the cached tail with it.
  }
  EXPECT_EQ(f.store->reader().GetRun(f.run)->samples, 0);
  EXPECT_EQ(InsertOk(*f.store, f.run, Range(50, 150)).accepted, 100);
  {
    auto tx = f.store->Begin();
    ASSERT_TRUE(tx.ok());
    InsertOk(*f.store, f.run, Range(150, 300));
    ASSERT_TRUE(tx.value().Commit().ok());
  }
  const auto back = ReadAll(f.store->reader(), f.run);
  EXPECT_EQ(DigestOf(back), DigestOf(Range(50, 300)));
  ExpectBlocksConsistent(*f.store, f.run);
}

// Store::BeginWrite inside a caller's transaction (an IngestWriter group) is
// a savepoint: undone alone — the in-memory tail with it, though a ROLLBACK TO
// fires no rollback hook — or kept with the transaction.
TEST(Samples, AWriteScopeInsideATransactionIsUndoneAloneOrKept) {
  Fixture f = Make(":memory:", 64);
  auto tx = f.store->Begin();
  ASSERT_TRUE(tx.ok());
  InsertOk(*f.store, f.run, Range(0, 100));
  {
    auto scope = f.store->BeginWrite();
    ASSERT_TRUE(scope.ok()) << scope.error().message;
    InsertOk(*f.store, f.run, Range(100, 130));  // into the cached tail block
    ASSERT_TRUE(f.store->SaveReport(0, 1, "{}", "").ok());
    EXPECT_EQ(f.store->reader().GetRun(f.run)->samples, 130);
    // Destroyed without Commit(): only the scope's writes are undone.
  }
  EXPECT_EQ(f.store->reader().GetRun(f.run)->samples, 100);
  EXPECT_TRUE(f.store->reader().ListReports()->empty());
  // The tail was reloaded: appending again neither loses nor duplicates.
  EXPECT_EQ(InsertOk(*f.store, f.run, Range(100, 150)).accepted, 50);
  {
    auto scope = f.store->BeginWrite();
    ASSERT_TRUE(scope.ok());
    InsertOk(*f.store, f.run, Range(150, 200));
    ASSERT_TRUE(scope.value().Commit().ok());
    EXPECT_FALSE(scope.value().Commit().ok());  // once only
  }
  ASSERT_TRUE(tx.value().Commit().ok());
  EXPECT_EQ(DigestOf(ReadAll(f.store->reader(), f.run)), DigestOf(Range(0, 200)));
  ExpectBlocksConsistent(*f.store, f.run);

  // Without a caller's transaction the scope is its own.
  {
    auto scope = f.store->BeginWrite();
    ASSERT_TRUE(scope.ok());
    EXPECT_TRUE(f.store->db().InTransaction());
    InsertOk(*f.store, f.run, Range(200, 220));
  }
  EXPECT_FALSE(f.store->db().InTransaction());
  EXPECT_EQ(f.store->reader().GetRun(f.run)->samples, 200);
  EXPECT_EQ(InsertOk(*f.store, f.run, Range(200, 220)).accepted, 20);
  ExpectBlocksConsistent(*f.store, f.run);
}

TEST(Samples, PersistAcrossReopenIncludingThePartialTailBlock) {
  TempDir dir("servodrift_store_");
  const std::string path = dir.file("p.db");
  std::vector<Sample> source;
  std::int64_t run = 0;
  {
    Fixture f = Make(path, 128);
    run = f.run;
    auto first = Range(0, 1000);  // 7 full blocks and a partial tail of 104
    std::shuffle(first.begin() + 500, first.end(), std::mt19937(3));
    InsertOk(*f.store, run, first);
    source = Range(0, 1000);
  }
  for (int reopen = 0; reopen < 3; ++reopen) {
    auto store = OpenStore(path, 128);
    // Continue in order into the persisted tail; repeat the last 10 (duplicates).
    const std::int64_t begin = 1000 + reopen * 77;
    auto more = Range(begin - 10, begin + 77);
    auto r = InsertOk(*store, run, more);
    EXPECT_EQ(r.accepted, 77);
    EXPECT_EQ(r.duplicates, 10);
    for (std::int64_t i = begin; i < begin + 77; ++i) source.push_back(At(i));
    ExpectBlocksConsistent(*store, run);
  }
  auto store = OpenStore(path, 128);
  auto reader = StoreReader::Open(path);
  ASSERT_TRUE(reader.ok()) << reader.error().message;
  const auto back = ReadAll(**reader, run);
  EXPECT_EQ(DigestOf(back), DigestOf(source));
  EXPECT_EQ((*reader)->GetRun(run)->samples, static_cast<std::int64_t>(source.size()));
}

TEST(Samples, ReadSamplesHonoursRangesAndEarlyStop) {
  Fixture f = Make(":memory:", 64);
  InsertOk(*f.store, f.run, Range(0, 1000));
  StoreReader& r = f.store->reader();
  std::vector<Sample> got;
  TimeRange range{At(100).t_s, At(199).t_s};
  auto n = r.ReadSamples(f.run, range, [&](std::span<const Sample> b) {
    got.insert(got.end(), b.begin(), b.end());
    return true;
  });
  ASSERT_TRUE(n.ok());
  EXPECT_EQ(*n, 100);
  ASSERT_EQ(got.size(), 100u);
  EXPECT_NEAR(got.front().t_s, At(100).t_s, kTimeKeyTolS);
  EXPECT_NEAR(got.back().t_s, At(199).t_s, kTimeKeyTolS);

  int calls = 0;
  auto stopped = r.ReadSamples(f.run, {}, [&](std::span<const Sample>) { return ++calls < 2; });
  ASSERT_TRUE(stopped.ok());
  EXPECT_EQ(calls, 2);
  EXPECT_EQ(*stopped, 128);

  auto series = r.LoadSeries(f.run, {At(990).t_s, 1e12});
  ASSERT_TRUE(series.ok());
  EXPECT_EQ(series->size(), 10u);
  EXPECT_TRUE(std::is_sorted(series->t_s.begin(), series->t_s.end()));
  EXPECT_EQ(r.LoadSeries(f.run, {kT0 - 100, kT0 - 1})->size(), 0u);
  EXPECT_EQ(r.ReadSamples(999, {}, [](auto) { return true; }).error().name(), "not_found");
}

TEST(Samples, CoverageReflectsGaps) {
  Fixture f = Make(":memory:", 64);
  InsertOk(*f.store, f.run, Range(0, 1000));
  InsertOk(*f.store, f.run, Range(2000, 3000));  // a gap as long as the data
  auto info = f.store->reader().GetRun(f.run);
  EXPECT_NEAR(info->coverage, 2000.0 / 3000.0, kGappedCoverageTol);
}

// --- gaps ---------------------------------------------------------------------------

// The gaps of a sorted key list by brute force: consecutive keys more than
// threshold_s apart.
std::vector<std::pair<std::int64_t, std::int64_t>> GapsOf(const std::vector<std::int64_t>& keys,
                                                          double threshold_s) {
  std::vector<std::pair<std::int64_t, std::int64_t>> out;
  for (std::size_t i = 1; i < keys.size(); ++i) {
    if (static_cast<double>(keys[i] - keys[i - 1]) > threshold_s * 1e6) {
      out.emplace_back(keys[i - 1], keys[i]);
    }
  }
  return out;
}

std::vector<std::pair<std::int64_t, std::int64_t>> KeysOf(const RunGaps& g) {
  std::vector<std::pair<std::int64_t, std::int64_t>> out;
  for (const Gap& x : g.gaps) out.emplace_back(TimeKeyUs(x.from_s), TimeKeyUs(x.to_s));
  return out;
}

TEST(Gaps, BetweenAndInsideBlocksAreFoundAndFilledHolesVanish) {
  Fixture f = Make(":memory:", 16);
  // Block 1 holds samples 0..15 (full); samples 16..19 are missing, so the
  // next block starts at 20: a hole between blocks. 28 and 40..42 are
  // missing inside later blocks.
  std::vector<Sample> kept;
  for (std::int64_t i = 0; i < 400; ++i) {
    if ((i >= 16 && i < 20) || i == 28 || (i >= 40 && i <= 42)) continue;
    kept.push_back(At(i));
  }
  InsertOk(*f.store, f.run, kept);
  auto g = f.store->reader().ListGaps(f.run);
  ASSERT_TRUE(g.ok()) << g.error().message;
  EXPECT_EQ(g->samples, static_cast<std::int64_t>(kept.size()));
  EXPECT_NEAR(g->interval_s, kDt, kIntervalTolS);
  EXPECT_NEAR(g->threshold_s, 1.5 * kDt, kIntervalTolS);
  ASSERT_EQ(g->gaps.size(), 3u);
  EXPECT_EQ(TimeKeyUs(g->gaps[0].from_s), TimeKeyUs(At(15).t_s));
  EXPECT_EQ(TimeKeyUs(g->gaps[0].to_s), TimeKeyUs(At(20).t_s));
  EXPECT_EQ(TimeKeyUs(g->gaps[1].from_s), TimeKeyUs(At(27).t_s));
  EXPECT_EQ(TimeKeyUs(g->gaps[1].to_s), TimeKeyUs(At(29).t_s));
  EXPECT_EQ(TimeKeyUs(g->gaps[2].from_s), TimeKeyUs(At(39).t_s));
  EXPECT_EQ(TimeKeyUs(g->gaps[2].to_s), TimeKeyUs(At(43).t_s));
  EXPECT_FALSE(g->truncated);
  EXPECT_EQ(g->complete_through_t, g->last_t);
  EXPECT_EQ(g->first_t, At(0).t_s);
  EXPECT_EQ(g->last_t, At(399).t_s);

  // Filling the holes (out of order) leaves none.
  std::vector<Sample> missing = Range(16, 20);
  missing.push_back(At(28));
  for (const Sample& s : Range(40, 43)) missing.push_back(s);
  InsertOk(*f.store, f.run, missing);
  g = f.store->reader().ListGaps(f.run);
  ASSERT_TRUE(g.ok());
  EXPECT_TRUE(g->gaps.empty());
  EXPECT_EQ(g->samples, 400);
}

TEST(Gaps, RandomHolesRatesJitterAndBlockSizesMatchABruteForceModel) {
  for (const double rate_hz : {1.0, 10.0, 100.0}) {
    for (const double jitter : {0.0, 0.2}) {  // ± fraction of the interval
      for (const int max_block : {16, 64, 1024}) {
        for (std::uint32_t seed = 1; seed <= 3; ++seed) {
          SCOPED_TRACE(::testing::Message() << rate_hz << " Hz, jitter " << jitter << ", blocks "
                                            << max_block << ", seed " << seed);
          std::mt19937 rng(seed);
          const double dt = 1 / rate_hz;
          constexpr std::int64_t kN = 25600;
          // Holes of 1..100 samples in the first 30 % of the run (the typical
          // interval comes from the newest 16 blocks, so they hold none).
          std::vector<bool> hole(kN, false);
          std::vector<std::pair<std::int64_t, std::int64_t>> punched;  // index before, after
          std::int64_t i = 50;
          while (true) {
            i += std::uniform_int_distribution<std::int64_t>(10, 200)(rng);
            const std::int64_t len = std::uniform_int_distribution<std::int64_t>(1, 100)(rng);
            if (i + len >= kN * 3 / 10) break;
            for (std::int64_t k = i; k < i + len; ++k) hole[static_cast<std::size_t>(k)] = true;
            punched.emplace_back(i - 1, i + len);
            i += len;
          }
          ASSERT_GE(punched.size(), 20u);
          std::uniform_real_distribution<double> wobble(-jitter, jitter);
          std::vector<std::int64_t> keys;
          std::vector<std::int64_t> key_of(kN);
          std::vector<Sample> kept;
          for (std::int64_t k = 0; k < kN; ++k) {
            const double t = kT0 + (static_cast<double>(k) + wobble(rng)) * dt;
            key_of[static_cast<std::size_t>(k)] = TimeKeyUs(t);
            if (hole[static_cast<std::size_t>(k)]) continue;
            kept.push_back(Sample{t, 0.001 * static_cast<double>(k % 97), 0});
            keys.push_back(TimeKeyUs(t));
          }
          Fixture f = Make(":memory:", max_block);
          // In random-sized batches, some out of order, so blocks split and merge.
          std::vector<std::vector<Sample>> batches;
          for (std::size_t at = 0; at < kept.size();) {
            const std::size_t n = std::uniform_int_distribution<std::size_t>(1, 700)(rng);
            batches.emplace_back(
                kept.begin() + static_cast<std::ptrdiff_t>(at),
                kept.begin() + static_cast<std::ptrdiff_t>(std::min(kept.size(), at + n)));
            at += n;
          }
          std::shuffle(batches.begin(),
                       batches.begin() + static_cast<std::ptrdiff_t>(batches.size() / 3), rng);
          for (const auto& b : batches) InsertOk(*f.store, f.run, b);
          auto g = f.store->reader().ListGaps(f.run);
          ASSERT_TRUE(g.ok()) << g.error().message;
          EXPECT_EQ(g->samples, static_cast<std::int64_t>(kept.size()));
          EXPECT_NEAR(g->interval_s, dt, kJitteredIntervalRel * dt);
          // Exact on the stored keys with the threshold it used...
          EXPECT_EQ(KeysOf(*g), GapsOf(keys, g->threshold_s));
          // ...and those are exactly the punched holes: none missed, none false.
          std::vector<std::pair<std::int64_t, std::int64_t>> expected;
          for (auto [before, after] : punched) {
            expected.emplace_back(key_of[static_cast<std::size_t>(before)],
                                  key_of[static_cast<std::size_t>(after)]);
          }
          EXPECT_EQ(KeysOf(*g), expected);
          EXPECT_FALSE(g->truncated);
        }
      }
    }
  }
}

TEST(Gaps, TruncatedListingSaysWhereItStopped) {
  Fixture f = Make(":memory:", 64);
  std::vector<Sample> kept;
  for (std::int64_t i = 0; i < 2000; ++i) {
    if (i % 100 == 50) continue;  // holes after samples 49, 149, ..., 1949
    kept.push_back(At(i));
  }
  InsertOk(*f.store, f.run, kept);
  auto all = f.store->reader().ListGaps(f.run);
  ASSERT_TRUE(all.ok());
  EXPECT_EQ(all->gaps.size(), 20u);
  EXPECT_FALSE(all->truncated);
  auto g = f.store->reader().ListGaps(f.run, 3);
  ASSERT_TRUE(g.ok());
  ASSERT_EQ(g->gaps.size(), 3u);
  EXPECT_TRUE(g->truncated);
  EXPECT_EQ(TimeKeyUs(g->gaps[2].from_s), TimeKeyUs(At(249).t_s));
  ASSERT_TRUE(g->complete_through_t);
  EXPECT_EQ(TimeKeyUs(*g->complete_through_t), TimeKeyUs(At(349).t_s));
  auto none = f.store->reader().ListGaps(f.run, 0);
  ASSERT_TRUE(none.ok());
  EXPECT_TRUE(none->gaps.empty());
  EXPECT_TRUE(none->truncated);
  EXPECT_EQ(TimeKeyUs(*none->complete_through_t), TimeKeyUs(At(49).t_s));
}

TEST(Gaps, EmptyAndTinyRunsAndUnknownRuns) {
  Fixture f = Make(":memory:");
  auto g = f.store->reader().ListGaps(f.run);
  ASSERT_TRUE(g.ok());
  EXPECT_EQ(g->samples, 0);
  EXPECT_FALSE(g->first_t);
  EXPECT_FALSE(g->complete_through_t);
  EXPECT_EQ(g->threshold_s, 0);
  EXPECT_TRUE(g->gaps.empty());
  InsertOk(*f.store, f.run, Range(0, 1));
  g = f.store->reader().ListGaps(f.run);
  ASSERT_TRUE(g.ok());
  EXPECT_EQ(g->samples, 1);
  EXPECT_TRUE(g->gaps.empty());
  EXPECT_EQ(f.store->reader().ListGaps(f.run + 100).error().name(), "not_found");
}

TEST(Gaps, AReaderOnItsOwnConnectionSeesThem) {
  TempDir dir("servodrift_gaps_");
  Fixture f = Make(dir.file("lab.db"), 32);
  std::vector<Sample> kept = Range(0, 100);
  for (const Sample& s : Range(150, 300)) kept.push_back(s);
  InsertOk(*f.store, f.run, kept);
  auto reader = StoreReader::Open(dir.file("lab.db"));
  ASSERT_TRUE(reader.ok());
  auto g = (*reader)->ListGaps(f.run);
  ASSERT_TRUE(g.ok()) << g.error().message;
  ASSERT_EQ(g->gaps.size(), 1u);
  EXPECT_EQ(TimeKeyUs(g->gaps[0].from_s), TimeKeyUs(At(99).t_s));
  EXPECT_EQ(TimeKeyUs(g->gaps[0].to_s), TimeKeyUs(At(150).t_s));
  // Twice on one connection: the snapshot transaction was closed.
  EXPECT_TRUE((*reader)->ListGaps(f.run).ok());
}

// --- decimation ---------------------------------------------------------------------

TEST(Decimated, KeepsSpikesAndStaysWithinMaxPoints) {
  Fixture f = Make(":memory:");
  auto all = Range(0, 200000);
  all[123457].theta_x_deg = 80;  // one positive spike in x
  all[54321].theta_y_deg = -70;  // one negative spike in y
  for (std::size_t i = 0; i < all.size(); i += 5000) {
    InsertOk(*f.store, f.run, std::span(all).subspan(i, 5000));
  }
  StoreReader& r = f.store->reader();
  for (const int max_points : {2000, 333, 10, 2}) {
    auto d = r.Decimated(f.run, {}, max_points);
    ASSERT_TRUE(d.ok());
    EXPECT_TRUE(d->decimated);
    EXPECT_EQ(d->source_count, 200000);
    EXPECT_LE(static_cast<int>(d->points.size()), max_points);
    EXPECT_GE(static_cast<int>(d->points.size()), max_points / 2) << max_points;
    const auto& x = d->points.theta_x_deg;
    const auto& y = d->points.theta_y_deg;
    EXPECT_EQ(*std::max_element(x.begin(), x.end()), 80) << max_points;
    EXPECT_EQ(*std::min_element(y.begin(), y.end()), -70) << max_points;
    EXPECT_TRUE(std::is_sorted(d->points.t_s.begin(), d->points.t_s.end()));
    EXPECT_NEAR(d->points.t_s.front(), all.front().t_s, kTimeKeyTolS);
    EXPECT_NEAR(d->points.t_s.back(), all.back().t_s, kTimeKeyTolS);
  }
  // A sub-range whose buckets are smaller than a block (decoded path), with
  // the x spike inside and partial blocks at both ends.
  auto d = r.Decimated(f.run, {all[120000].t_s + 0.05, all[130000].t_s}, 500);
  ASSERT_TRUE(d.ok());
  EXPECT_EQ(d->source_count, 10000);
  EXPECT_LE(d->points.size(), 500u);
  EXPECT_EQ(*std::max_element(d->points.theta_x_deg.begin(), d->points.theta_x_deg.end()), 80);
  EXPECT_GT(d->points.t_s.front(), all[120000].t_s);
  // Few samples: returned raw.
  auto raw = r.Decimated(f.run, {all[10].t_s, all[19].t_s}, 2000);
  ASSERT_TRUE(raw.ok());
  EXPECT_FALSE(raw->decimated);
  ASSERT_EQ(raw->points.size(), 10u);
  EXPECT_EQ(raw->points.theta_x_deg[3], all[13].theta_x_deg);
  EXPECT_EQ(raw->points.theta_y_deg[3], all[13].theta_y_deg);
  // Empty range and unknown run.
  EXPECT_EQ(r.Decimated(f.run, {0, 1}, 100)->points.size(), 0u);
  EXPECT_EQ(r.Decimated(77, {}, 100).error().name(), "not_found");
}

TEST(Decimated, OrdersEachBucketsExtremesAsTheyOccur) {
  Fixture f = Make(":memory:", 64);
  // A rising ramp: in every bucket the minimum comes first.
  std::vector<Sample> ramp;
  for (int i = 0; i < 20000; ++i) ramp.push_back({kT0 + i * kDt, i * 1e-3, -i * 1e-3});
  InsertOk(*f.store, f.run, ramp);
  auto d = f.store->reader().Decimated(f.run, {}, 200);
  ASSERT_TRUE(d.ok());
  EXPECT_TRUE(std::is_sorted(d->points.theta_x_deg.begin(), d->points.theta_x_deg.end()));
  EXPECT_TRUE(std::is_sorted(d->points.theta_y_deg.rbegin(), d->points.theta_y_deg.rend()));
}

// --- fits, jobs, reports --------------------------------------------------------

TEST(Store, FitsAreSavedListedAndMarkedStaleByLateSamples) {
  Fixture f = Make(":memory:");
  InsertOk(*f.store, f.run, Range(0, 100));
  InsertOk(*f.store, f.run, Range(200, 300));
  FitSpec spec{f.run,       "refined",   "manual",    At(0).t_s,
               At(150).t_s, At(150).t_s, At(250).t_s, R"({"ok":true})"};
  auto id = f.store->SaveFit(spec);
  ASSERT_TRUE(id.ok());
  spec.method = "paper";
  spec.fit_from = At(300).t_s;
  spec.fit_to = spec.eval_from = At(400).t_s;
  spec.eval_to = At(500).t_s;
  auto later = f.store->SaveFit(spec);
  ASSERT_TRUE(later.ok());
  spec.run_id = 999;
  EXPECT_EQ(f.store->SaveFit(spec).error().name(), "not_found");

  StoreReader& r = f.store->reader();
  auto fit = r.GetFit(*id);
  ASSERT_TRUE(fit.ok());
  EXPECT_EQ(fit->method, "refined");
  EXPECT_EQ(fit->result_json, R"({"ok":true})");
  EXPECT_FALSE(fit->stale);
  EXPECT_EQ(r.ListFits(f.run)->size(), 2u);
  EXPECT_EQ(r.GetRun(f.run)->latest_fit->id, *later);
  EXPECT_EQ(r.GetFit(12345).error().name(), "not_found");

  // A late sample inside the first fit's window makes it stale, not the other.
  InsertOk(*f.store, f.run, Range(120, 121));
  EXPECT_TRUE(r.GetFit(*id)->stale);
  EXPECT_FALSE(r.GetFit(*later)->stale);
  // Duplicates change nothing.
  InsertOk(*f.store, f.run, Range(350, 351));
  EXPECT_TRUE(r.GetFit(*later)->stale);
}

TEST(Store, JobsAreQueuedClaimedCompletedAndRequeued) {
  Fixture f = Make(":memory:");
  auto a = f.store->EnqueueJob(f.run, "fit", 1, 2, R"({"method":"refined"})");
  auto b = f.store->EnqueueJob(f.run, "fit", 3, 4);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(f.store->EnqueueJob(999, "fit", 0, 1).error().name(), "not_found");
  auto claimed = f.store->ClaimJob();
  ASSERT_TRUE(claimed.ok() && claimed->has_value());
  EXPECT_EQ((*claimed)->id, *a);
  EXPECT_EQ((*claimed)->state, JobState::kRunning);
  EXPECT_EQ((*claimed)->attempts, 1);
  EXPECT_EQ((*claimed)->payload_json, R"({"method":"refined"})");
  ASSERT_TRUE(f.store->CompleteJob(*a, true, R"({"fit":1})").ok());
  EXPECT_EQ(f.store->CompleteJob(*a, true).error().name(), "not_found");
  auto job = f.store->reader().GetJob(*a);
  EXPECT_EQ(job->state, JobState::kDone);
  EXPECT_EQ(job->result_json, R"({"fit":1})");

  auto second = f.store->ClaimJob();
  ASSERT_TRUE(second.ok() && second->has_value());
  EXPECT_EQ((*second)->id, *b);
  EXPECT_FALSE(f.store->ClaimJob()->has_value());
  EXPECT_EQ(*f.store->RequeueRunningJobs(), 1);  // as after a crash
  auto retry = f.store->ClaimJob();
  ASSERT_TRUE(retry.ok() && retry->has_value());
  EXPECT_EQ((*retry)->attempts, 2);
  ASSERT_TRUE(f.store->CompleteJob(*b, false, R"({"error":"x"})").ok());
  EXPECT_EQ(f.store->reader().GetJob(*b)->state, JobState::kFailed);
}

TEST(Store, ReportsAreSavedAndListedNewestFirst) {
  auto store = OpenStore(":memory:");
  auto a = store->SaveReport(1, 2, R"({"a":1})", "<p>a</p>");
  auto b = store->SaveReport(2, 3, R"({"b":2})", "<p>b</p>");
  ASSERT_TRUE(a.ok() && b.ok());
  auto list = store->reader().ListReports();
  ASSERT_TRUE(list.ok());
  ASSERT_EQ(list->size(), 2u);
  EXPECT_EQ((*list)[0].id, *b);
  EXPECT_TRUE((*list)[0].html.empty());
  auto got = store->reader().GetReport(*a);
  ASSERT_TRUE(got.ok());
  EXPECT_EQ(got->html, "<p>a</p>");
  EXPECT_EQ(got->json, R"({"a":1})");
  EXPECT_EQ(got->until, 2);
  EXPECT_EQ(store->reader().GetReport(99).error().name(), "not_found");
}

// --- WAL: readers next to the writer ----------------------------------------------

TEST(Store, ReadersSeeCommittedDataWhileAWriterTransactionIsOpen) {
  TempDir dir("servodrift_store_");
  const std::string path = dir.file("wal.db");
  Fixture f = Make(path, 64);
  InsertOk(*f.store, f.run, Range(0, 500));

  auto reader = StoreReader::Open(path, /*busy_timeout_ms=*/0);  // never waits on a lock
  ASSERT_TRUE(reader.ok()) << reader.error().message;
  StoreReader& r = **reader;

  auto tx = f.store->Begin();
  ASSERT_TRUE(tx.ok());
  InsertOk(*f.store, f.run, Range(500, 1500));
  ASSERT_TRUE(f.store->SaveFit(FitSpec{f.run, "refined", "auto", 0, 1, 1, 2, "{}"}).ok());

  // The writer holds the write lock; the reader is not blocked and sees the
  // committed 500 only.
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(r.GetRun(f.run)->samples, 500);
  EXPECT_EQ(ReadAll(r, f.run).size(), 500u);
  EXPECT_EQ(r.Decimated(f.run, {}, 100)->source_count, 500);
  EXPECT_EQ(r.ListFits(f.run)->size(), 0u);
  EXPECT_TRUE(*r.CheckRunToken(f.run, f.run_token));
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(2));

  // While the reader streams (its read snapshot open), the writer commits.
  bool committed = false;
  std::int64_t streamed = 0;
  auto n = r.ReadSamples(f.run, {}, [&](std::span<const Sample> b) {
    if (!committed) {
      committed = tx.value().Commit().ok();
    }
    streamed += static_cast<std::int64_t>(b.size());
    return true;
  });
  ASSERT_TRUE(n.ok());
  EXPECT_TRUE(committed);
  EXPECT_EQ(streamed, 500);  // a consistent snapshot
  EXPECT_EQ(r.GetRun(f.run)->samples, 1500);
  EXPECT_EQ(ReadAll(r, f.run).size(), 1500u);
  EXPECT_EQ(r.ListFits(f.run)->size(), 1u);
  // A reader cannot write.
  EXPECT_EQ(r.db().Exec("DELETE FROM sample_blocks").error().name(), "sqlite_readonly");
}

TEST(Store, ReaderRefusesAnUnmigratedDatabase) {
  TempDir dir("servodrift_store_");
  {
    auto db = Database::Open(dir.file("empty.db"));
    ASSERT_TRUE(db.ok());
  }
  auto r = StoreReader::Open(dir.file("empty.db"));
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().name(), "schema_too_old");
  EXPECT_EQ(StoreReader::Open(dir.file("missing.db")).error().name(), "sqlite_cantopen");
}

// --- campaigns -----------------------------------------------------------

std::int64_t CountWhere(Store& store, const std::string& sql) {
  auto st = store.db().Prepare(sql);
  if (!st.ok()) throw std::runtime_error(st.error().message);
  auto row = st.value().Step();
  if (!row.ok() || !*row) throw std::runtime_error("no row");
  return st.value().ColumnInt64(0);
}

TEST(Campaigns, PlanJsonKeepsNewFieldsAndReadsOldPlans) {
  TestPlan p{1, 12, 6};
  p.min_coverage = 0.75;
  p.rolling = true;
  const TestPlan back = ParsePlan(PlanJson(p));
  EXPECT_EQ(back.warmup_h, 1);
  EXPECT_EQ(back.fit_h, 12);
  EXPECT_EQ(back.eval_h, 6);
  EXPECT_EQ(back.min_coverage, 0.75);
  EXPECT_TRUE(back.rolling);
  // warmup_h "auto" with its maximum.
  TestPlan a{0, 24, 24};
  a.warmup_auto = true;
  a.warmup_max_h = 30;
  const TestPlan auto_back = ParsePlan(PlanJson(a));
  EXPECT_TRUE(auto_back.warmup_auto);
  EXPECT_EQ(auto_back.warmup_h, 0);
  EXPECT_EQ(auto_back.warmup_max_h, 30);
  EXPECT_FALSE(ParsePlan(PlanJson(p)).warmup_auto);
  RunSpec bad_auto;
  bad_auto.gyro_serial = "G-A";
  bad_auto.table_name = "T1";
  bad_auto.plan = a;
  bad_auto.plan.warmup_max_h = -1;
  {
    Fixture g = Make(":memory:");
    auto refused = g.store->CreateRun(bad_auto);
    ASSERT_FALSE(refused.ok());
    EXPECT_EQ(refused.error().code, core::ErrorCode::kInvalidArgument);
  }
  // A plan stored before min_coverage/rolling existed.
  const TestPlan old = ParsePlan(R"({"warmup_h":2,"fit_h":3,"eval_h":4})");
  EXPECT_EQ(old.warmup_h, 2);
  EXPECT_EQ(old.min_coverage, 0.9);
  EXPECT_FALSE(old.rolling);

  Fixture f = Make(":memory:");
  RunSpec spec;
  spec.gyro_serial = "G-P";
  spec.table_name = "T1";
  spec.plan = p;
  auto run = f.store->CreateRun(spec);
  ASSERT_TRUE(run.ok());
  EXPECT_TRUE(f.store->reader().GetRun(run->id)->plan.rolling);
  EXPECT_EQ(f.store->reader().GetRun(run->id)->plan.min_coverage, 0.75);
  spec.plan.min_coverage = 1.5;
  EXPECT_EQ(f.store->CreateRun(spec).error().name(), "invalid_argument");
}

TEST(Campaigns, ProfilesAndEffectiveLimitsPrecedence) {
  Fixture f = Make(":memory:");  // gyro model FOG-X, run limits "{}"
  StoreReader& r = f.store->reader();
  EXPECT_EQ(r.GetProfile("FOG-X").error().name(), "not_found");
  auto run = r.GetRun(f.run);
  ASSERT_TRUE(run.ok());
  auto eff = r.EffectiveLimitsOf(*run);
  ASSERT_TRUE(eff.ok());
  EXPECT_EQ(eff->source, "default");
  EXPECT_EQ(eff->limits_json, "{}");

  ASSERT_TRUE(f.store->SetProfile("FOG-X", R"({"residual_std_inner_arcsec": 5})").ok());
  ASSERT_TRUE(f.store->SetProfile("FOG-X", R"({"residual_std_inner_arcsec": 4})").ok());
  ASSERT_TRUE(f.store->SetProfile("AAA", R"({})").ok());
  EXPECT_EQ(f.store->SetProfile("", "{}").error().name(), "invalid_argument");
  EXPECT_EQ(f.store->SetProfile("M", "[1]").error().name(), "invalid_argument");
  auto list = r.ListProfiles();
  ASSERT_TRUE(list.ok());
  ASSERT_EQ(list->size(), 2u);
  EXPECT_EQ((*list)[0].model, "AAA");
  EXPECT_EQ((*list)[1].limits_json, R"({"residual_std_inner_arcsec":4})");  // replaced
  eff = r.EffectiveLimitsOf(*run);
  EXPECT_EQ(eff->source, "profile");
  EXPECT_EQ(eff->limits_json, R"({"residual_std_inner_arcsec":4})");

  // A run naming its own limits uses them, whatever its model's profile.
  RunSpec spec;
  spec.gyro_serial = "G-001";
  spec.table_name = "T1";
  spec.limits_json = R"({"residual_std_outer_arcsec":3})";
  auto own = f.store->CreateRun(spec);
  ASSERT_TRUE(own.ok());
  eff = r.EffectiveLimitsOf(*r.GetRun(own->id));
  EXPECT_EQ(eff->source, "run");
  EXPECT_EQ(eff->limits_json, R"({"residual_std_outer_arcsec":3})");

  // null names no limit; a row that is not a JSON object (corrupt) is the
  // run's own, passed on verbatim — never replaced by the profile.
  for (const std::string text : {"null", ""}) {
    spec.limits_json = text;  // CreateRun stores "" as "{}"
    auto none = f.store->CreateRun(spec);
    ASSERT_TRUE(none.ok());
    eff = r.EffectiveLimitsOf(*r.GetRun(none->id));
    EXPECT_EQ(eff->source, "profile") << text;  // G-001 is a FOG-X
  }
  for (const std::string text : {R"({"residual_std_outer_arcsec":)", "[1]", "7", "not json"}) {
    spec.limits_json = text;
    spec.gyro_serial = "G-002";
    spec.gyro_model = "FOG-X";  // has a profile
    auto corrupt = f.store->CreateRun(spec);
    ASSERT_TRUE(corrupt.ok());
    eff = r.EffectiveLimitsOf(*r.GetRun(corrupt->id));
    EXPECT_EQ(eff->source, "run") << text;
    EXPECT_EQ(eff->limits_json, text);
  }
}

TEST(Campaigns, CountSamplesIsExactAcrossBlockEdges) {
  Fixture f = Make(":memory:", 64);
  InsertOk(*f.store, f.run, Range(0, 1000));
  StoreReader& r = f.store->reader();
  for (auto [a, b] : {std::pair<int, int>{0, 999}, {10, 20}, {63, 64}, {100, 900}, {999, 999}}) {
    const TimeRange range{At(a).t_s, At(b).t_s};
    std::int64_t expected = 0;
    ASSERT_TRUE(r.ReadSamples(f.run, range, [&](std::span<const Sample> s) {
                   expected += static_cast<std::int64_t>(s.size());
                   return true;
                 }).ok());
    EXPECT_EQ(*r.CountSamples(f.run, range), expected) << a << ".." << b;
    EXPECT_EQ(expected, b - a + 1);
  }
  EXPECT_EQ(*r.CountSamples(f.run, TimeRange{kT0 - 100, kT0 - 1}), 0);
  EXPECT_EQ(r.CountSamples(999, {}).error().name(), "not_found");
}

WindowResultSpec WindowSpecFor(std::int64_t run, const std::string& key, int from, int to) {
  WindowResultSpec w;
  w.fit = FitSpec{run,
                  "refined",
                  "schedule",
                  At(from).t_s,
                  At((from + to) / 2).t_s,
                  At((from + to) / 2).t_s,
                  At(to).t_s,
                  R"({"n":1})"};
  w.window_key = key;
  return w;
}

TEST(Campaigns, SaveWindowResultKeepsExactlyOneCurrentResult) {
  Fixture f = Make(":memory:");
  InsertOk(*f.store, f.run, Range(0, 500));
  auto first = f.store->SaveWindowResult(WindowSpecFor(f.run, "campaign", 0, 400));
  ASSERT_TRUE(first.ok()) << first.error().message;
  EXPECT_FALSE(first->retired_fit_id);
  WindowResultSpec again = WindowSpecFor(f.run, "campaign", 0, 400);
  again.status = "insufficient_data";
  auto second = f.store->SaveWindowResult(again);
  ASSERT_TRUE(second.ok());
  EXPECT_EQ(second->retired_fit_id, first->fit_id);
  ASSERT_TRUE(f.store->SaveWindowResult(WindowSpecFor(f.run, "day-1", 0, 200)).ok());

  StoreReader& r = f.store->reader();
  EXPECT_FALSE(r.GetFit(first->fit_id)->current);
  const FitRecord now = *r.GetFit(second->fit_id);
  EXPECT_TRUE(now.current);
  EXPECT_EQ(now.status, "insufficient_data");
  EXPECT_EQ(now.window_key, "campaign");
  EXPECT_EQ(now.trigger, "schedule");
  auto results = r.ListWindowResults(f.run);
  ASSERT_TRUE(results.ok());
  ASSERT_EQ(results->size(), 2u);
  EXPECT_EQ(CountWhere(*f.store,
                       "SELECT COUNT(*) FROM fits WHERE window_key = 'campaign' AND current = 1"),
            1);
  // The database itself refuses a second current result of a window.
  EXPECT_FALSE(f.store->db()
                   .Exec("INSERT INTO fits(run_id, method, fit_from, fit_to, eval_from, eval_to, "
                         "result_json, created_at, window_key) VALUES (" +
                         std::to_string(f.run) + ", 'x', 0, 1, 1, 2, '{}', 0, 'campaign')")
                   .ok());
  // Manual fits (no window) are unaffected and stay current.
  ASSERT_TRUE(f.store->SaveFit(WindowSpecFor(f.run, "", 0, 400).fit).ok());
  ASSERT_TRUE(f.store->SaveFit(WindowSpecFor(f.run, "", 0, 400).fit).ok());
  EXPECT_EQ(r.ListWindowResults(f.run)->size(), 2u);

  EXPECT_EQ(f.store->SaveWindowResult(WindowSpecFor(999, "campaign", 0, 400)).error().name(),
            "not_found");
  WindowResultSpec bad = WindowSpecFor(f.run, "campaign", 0, 400);
  bad.status = "maybe";
  EXPECT_EQ(f.store->SaveWindowResult(bad).error().name(), "invalid_argument");
}

TEST(Campaigns, SaveWindowResultStoresStaleWhenTheWindowChangedMidJob) {
  Fixture f = Make(":memory:");
  InsertOk(*f.store, f.run, Range(0, 100));
  InsertOk(*f.store, f.run, Range(150, 400));
  WindowResultSpec spec = WindowSpecFor(f.run, "campaign", 0, 300);
  spec.loaded_samples =
      *f.store->reader().CountSamples(f.run, {spec.fit.fit_from, spec.fit.eval_to});
  EXPECT_EQ(spec.loaded_samples, 251);
  auto same = f.store->SaveWindowResult(spec);
  ASSERT_TRUE(same.ok());
  EXPECT_FALSE(same->stale);
  // Late samples were committed while the "job" ran: stored already stale.
  InsertOk(*f.store, f.run, Range(120, 130));
  auto late = f.store->SaveWindowResult(spec);
  ASSERT_TRUE(late.ok());
  EXPECT_TRUE(late->stale);
  EXPECT_TRUE(f.store->reader().GetFit(late->fit_id)->stale);
  EXPECT_TRUE(f.store->reader().ListWindowResults(f.run)->front().stale);
}

TEST(Campaigns, WindowJobsAreQueuedOnlyWhenNeeded) {
  Fixture f = Make(":memory:");
  InsertOk(*f.store, f.run, Range(0, 500));
  const double from = At(0).t_s, to = At(400).t_s;
  auto a = f.store->EnqueueWindowJob(f.run, "campaign", from, to, R"({"fit_to":1})");
  ASSERT_TRUE(a.ok());
  ASSERT_TRUE(a->has_value());
  // Already queued: not again (partial unique index), nor while running.
  EXPECT_FALSE(f.store->EnqueueWindowJob(f.run, "campaign", from, to)->has_value());
  ASSERT_TRUE(f.store->EnqueueJob(f.run, "other", 0, 1).ok());  // not a window job
  auto claimed = f.store->ClaimWindowJob();
  ASSERT_TRUE(claimed.ok() && claimed->has_value());
  EXPECT_EQ((*claimed)->id, **a);
  EXPECT_EQ((*claimed)->window_key, "campaign");
  EXPECT_EQ((*claimed)->payload_json, R"({"fit_to":1})");
  EXPECT_FALSE(f.store->ClaimWindowJob()->has_value());  // "other" is not claimed
  EXPECT_FALSE(f.store->EnqueueWindowJob(f.run, "campaign", from, to)->has_value());
  // Released (transient failure) → claimable again, attempts keep counting.
  ASSERT_TRUE(f.store->ReleaseJob(**a).ok());
  EXPECT_EQ(f.store->ReleaseJob(**a).error().name(), "not_found");
  claimed = f.store->ClaimWindowJob();
  ASSERT_TRUE(claimed->has_value());
  EXPECT_EQ((*claimed)->attempts, 2);

  // Done with a fresh result of the same bounds: not needed.
  WindowResultSpec spec = WindowSpecFor(f.run, "campaign", 0, 400);
  ASSERT_TRUE(f.store->SaveWindowResult(spec).ok());
  ASSERT_TRUE(f.store->CompleteJob(**a, true).ok());
  EXPECT_FALSE(f.store->EnqueueWindowJob(f.run, "campaign", from, to)->has_value());
  // Other bounds, or a stale result: needed.
  EXPECT_TRUE(f.store->EnqueueWindowJob(f.run, "campaign", from - 5, to)->has_value());
  EXPECT_EQ(f.store->RequeueRunningJobs().value(), 0);
  auto b = f.store->ClaimWindowJob();
  ASSERT_TRUE(b->has_value());
  ASSERT_TRUE(f.store->CompleteJob((*b)->id, true).ok());
  InsertOk(*f.store, f.run, Range(500, 501));  // outside [0, 400]: still fresh
  EXPECT_FALSE(f.store->EnqueueWindowJob(f.run, "campaign", from, to)->has_value());
  ASSERT_TRUE(f.store->db().Exec("UPDATE fits SET stale = 1").ok());
  EXPECT_TRUE(f.store->EnqueueWindowJob(f.run, "campaign", from, to)->has_value());
  EXPECT_EQ(f.store->EnqueueWindowJob(999, "campaign", from, to).error().name(), "not_found");
  EXPECT_EQ(*f.store->reader().CountJobs(JobState::kQueued), 2);  // "other" + this one
}

TEST(Campaigns, ListRunsToScheduleAndReportKinds) {
  Fixture f = Make(":memory:");
  auto ids = f.store->reader().ListRunsToSchedule();
  ASSERT_TRUE(ids.ok());
  EXPECT_EQ(*ids, std::vector<std::int64_t>{f.run});  // active
  ASSERT_TRUE(f.store->FinishRun(f.run).ok());
  EXPECT_EQ(f.store->reader().ListRunsToSchedule()->size(), 1u);  // no campaign result yet
  ASSERT_TRUE(f.store->SaveWindowResult(WindowSpecFor(f.run, "campaign", 0, 10)).ok());
  EXPECT_TRUE(f.store->reader().ListRunsToSchedule()->empty());
  ASSERT_TRUE(f.store->db().Exec("UPDATE fits SET stale = 1").ok());
  EXPECT_EQ(f.store->reader().ListRunsToSchedule()->size(), 1u);

  ReportSpec rep{1, 2, std::nullopt, "{}", "<p/>", "run", f.run};
  auto id = f.store->SaveReport(rep);
  ASSERT_TRUE(id.ok()) << id.error().message;
  EXPECT_EQ(f.store->reader().GetReport(*id)->kind, "run");
  EXPECT_EQ(f.store->reader().GetReport(*id)->run_id, f.run);
  rep.run_id.reset();
  EXPECT_EQ(f.store->SaveReport(rep).error().name(), "invalid_argument");
  rep.kind = "weekly";
  EXPECT_EQ(f.store->SaveReport(rep).error().name(), "invalid_argument");
  auto plain = f.store->SaveReport(1, 2, "{}", "");
  ASSERT_TRUE(plain.ok());
  EXPECT_EQ(f.store->reader().ListReports()->front().kind, "on_demand");
  EXPECT_FALSE(f.store->reader().ListReports()->front().run_id);
}

}  // namespace
}  // namespace servodrift::server
