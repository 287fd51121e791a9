// Benchmarks of the storage layer, on files in the temp directory
// (override with SERVODRIFT_BENCH_TMPDIR) with synchronous=FULL, WAL:
//  * RawRowPerSample: the naive baseline, one row per sample, a prepared
//    INSERT, one transaction per 10 k rows.
//  * RawChunkBlob: 4096 samples packed in one BLOB per row, one transaction
//    per 10 rows — the ceiling of block storage.
//  * StoreInsert: Store::InsertSamples as the ingest writer uses it — 16 runs,
//    one transaction ("group commit") per round holding one batch per run.
//  * Decimated: StoreReader::Decimated over 3 days at 10 Hz (2.6 M samples),
//    max_points = 2000 (target ≤ 30 ms median).
//  * ReadSamples: full-resolution scan of the same 2.6 M samples (the CSV
//    export path; target ≥ 1 M samples/s).
//  * ListGaps: the holes of the same run (none): a walk of the summaries
//    that decodes every block, since at a steady rate no summary rules an
//    internal gap out.
// items_per_second are samples/s.
#include <benchmark/benchmark.h>
#include <stdlib.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "storage/sqlite.h"
#include "storage/store.h"
#include "support/temp_dir.h"

namespace {

namespace fs = std::filesystem;
using servodrift::server::Database;
using servodrift::server::Sample;
using servodrift::server::Store;
using servodrift::server::StoreReader;

constexpr double kT0 = 1.7e9;
constexpr double kDt = 0.1;  // 10 Hz

using servodrift::test_support::TempDir;

TempDir& Dir() {
  static TempDir dir("servodrift_bench_", "SERVODRIFT_BENCH_TMPDIR");
  return dir;
}

template <typename T>
T Check(servodrift::core::Result<T> r) {
  if (!r.ok()) throw std::runtime_error(std::string(r.error().name()) + ": " + r.error().message);
  return std::move(r).value();
}

servodrift::server::RunSpec Spec(std::string serial, std::string table) {
  servodrift::server::RunSpec spec;
  spec.gyro_serial = std::move(serial);
  spec.table_name = std::move(table);
  return spec;
}

Sample At(std::int64_t i) {
  const double k = static_cast<double>(i);
  return Sample{kT0 + k * kDt, 10 * std::sin(k * 7.27e-6) + 1e-4 * std::sin(k * 1.3),
                5 * std::cos(k * 7.27e-6) + 1e-4 * std::cos(k * 1.7)};
}

// --- (1) raw one row per sample -------------------------------------------------

void BM_RawRowPerSample(benchmark::State& state) {
  const std::string path = Dir().file("raw_rows.db");
  fs::remove(path);
  Database db = Check(Database::Open(path));
  (void)Check(db.Exec(
      "CREATE TABLE samples(run_id INTEGER NOT NULL, t_us INTEGER NOT NULL, x REAL NOT NULL, "
      "y REAL NOT NULL, PRIMARY KEY (run_id, t_us)) WITHOUT ROWID"));
  auto ins = Check(db.Prepare("INSERT INTO samples VALUES (?1, ?2, ?3, ?4)"));
  constexpr int kRowsPerTx = 10000, kTxPerIteration = 10;
  std::int64_t i = 0;
  for (auto _ : state) {
    for (int t = 0; t < kTxPerIteration; ++t) {
      auto tx = Check(db.Begin());
      for (int k = 0; k < kRowsPerTx; ++k, ++i) {
        const Sample s = At(i);
        ins.Bind(1, 1).Bind(2, servodrift::server::TimeKeyUs(s.t_s));
        ins.Bind(3, s.theta_x_deg).Bind(4, s.theta_y_deg);
        (void)Check(ins.Run());
      }
      (void)Check(tx.Commit());
    }
  }
  state.SetItemsProcessed(state.iterations() * kRowsPerTx * kTxPerIteration);
}
BENCHMARK(BM_RawRowPerSample)->Unit(benchmark::kMillisecond)->UseRealTime();

// --- (2) raw chunk BLOBs ------------------------------------------------------------

void BM_RawChunkBlob(benchmark::State& state) {
  const std::string path = Dir().file("raw_blobs.db");
  fs::remove(path);
  Database db = Check(Database::Open(path));
  (void)Check(
      db.Exec("CREATE TABLE chunks(run_id INTEGER NOT NULL, start_us INTEGER NOT NULL, "
              "count INTEGER NOT NULL, data BLOB NOT NULL, PRIMARY KEY (run_id, start_us)) "
              "WITHOUT ROWID"));
  auto ins = Check(db.Prepare("INSERT INTO chunks VALUES (?1, ?2, ?3, ?4)"));
  constexpr int kPerChunk = 4096, kChunksPerTx = 10, kTxPerIteration = 3;
  std::vector<std::byte> buf(kPerChunk * 24);
  std::int64_t i = 0;
  for (auto _ : state) {
    for (int t = 0; t < kTxPerIteration; ++t) {
      auto tx = Check(db.Begin());
      for (int c = 0; c < kChunksPerTx; ++c) {
        const std::int64_t start = servodrift::server::TimeKeyUs(At(i).t_s);
        for (int k = 0; k < kPerChunk; ++k, ++i) {
          const Sample s = At(i);
          const std::int64_t t_us = servodrift::server::TimeKeyUs(s.t_s);
          std::memcpy(&buf[k * 24], &t_us, 8);
          std::memcpy(&buf[k * 24 + 8], &s.theta_x_deg, 8);
          std::memcpy(&buf[k * 24 + 16], &s.theta_y_deg, 8);
        }
        ins.Bind(1, 1).Bind(2, start).Bind(3, kPerChunk).BindBlob(4, buf);
        (void)Check(ins.Run());
      }
      (void)Check(tx.Commit());
    }
  }
  state.SetItemsProcessed(state.iterations() * kPerChunk * kChunksPerTx * kTxPerIteration);
}
BENCHMARK(BM_RawChunkBlob)->Unit(benchmark::kMillisecond)->UseRealTime();

// --- (3) Store::InsertSamples, group commits over 16 runs -----------------------

// Args: samples per run per commit (500: 50 ms of a feeder catching up at
// 10 kHz; 3125: each of 16 streams' share of 50 ms at 1 M samples/s total),
// page size, WAL auto-checkpoint pages, samples per block.
void BM_StoreInsert(benchmark::State& state) {
  const int batch = static_cast<int>(state.range(0));
  constexpr int kRuns = 16, kCommitsPerIteration = 10;
  const std::string path = Dir().file("store_insert.db");
  for (const char* suffix : {"", "-wal", "-shm"}) fs::remove(path + suffix);
  servodrift::server::StoreOptions options;
  options.page_size = static_cast<int>(state.range(1));
  options.wal_autocheckpoint_pages = static_cast<int>(state.range(2));
  options.max_block_samples = static_cast<int>(state.range(3));
  auto store = Check(Store::Open(path, options));
  (void)Check(store->CreateTable("bench", 45));
  std::vector<std::int64_t> runs;
  for (int r = 0; r < kRuns; ++r) {
    const auto spec = Spec(std::to_string(r), "bench");
    runs.push_back(Check(store->CreateRun(spec)).id);
  }
  std::vector<Sample> samples(static_cast<std::size_t>(batch));
  std::int64_t next = 0;
  std::int64_t accepted = 0;
  for (auto _ : state) {
    for (int c = 0; c < kCommitsPerIteration; ++c) {
      auto tx = Check(store->Begin());
      for (const std::int64_t run : runs) {
        for (int k = 0; k < batch; ++k) samples[static_cast<std::size_t>(k)] = At(next + k);
        accepted += Check(store->InsertSamples(run, samples, 2e9)).accepted;
      }
      (void)Check(tx.Commit());
      next += batch;
    }
  }
  if (accepted != state.iterations() * kCommitsPerIteration * kRuns * batch) {
    state.SkipWithError("samples were not all accepted");
  }
  state.SetItemsProcessed(accepted);
  state.counters["commits_per_s"] = benchmark::Counter(
      static_cast<double>(state.iterations() * kCommitsPerIteration), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_StoreInsert)
    ->ArgNames({"batch", "page", "ckpt", "block"})
    ->Args({500, 4096, 1000, 1024})
    ->Args({3125, 4096, 1000, 1024})
    ->Args({3125, 65536, 1000, 1024})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// --- (4)(5) queries over 3 days at 10 Hz -----------------------------------------------

constexpr std::int64_t kThreeDays10Hz = 3 * 86400 * 10;  // 2 592 000

struct QueryFixture {
  std::string path;
  std::int64_t run = 0;
  std::unique_ptr<Store> store;  // kept open: readers use their own connection
};

QueryFixture& Queries() {
  static QueryFixture f = [] {
    QueryFixture q;
    q.path = Dir().file("query.db");
    q.store = Check(Store::Open(q.path));
    (void)Check(q.store->CreateTable("q", 45));
    const auto spec = Spec("Q1", "q");
    q.run = Check(q.store->CreateRun(spec)).id;
    std::vector<Sample> batch;
    for (std::int64_t i = 0; i < kThreeDays10Hz;) {
      auto tx = Check(q.store->Begin());
      for (int b = 0; b < 20 && i < kThreeDays10Hz; ++b) {
        batch.clear();
        for (int k = 0; k < 5000 && i < kThreeDays10Hz; ++k, ++i) batch.push_back(At(i));
        (void)Check(q.store->InsertSamples(q.run, batch, 2e9));
      }
      (void)Check(tx.Commit());
    }
    return q;
  }();
  return f;
}

void BM_Decimated(benchmark::State& state) {
  QueryFixture& q = Queries();
  auto reader = Check(StoreReader::Open(q.path));
  std::size_t points = 0;
  for (auto _ : state) {
    auto d = Check(reader->Decimated(q.run, {}, static_cast<int>(state.range(0))));
    points = d.points.size();
    if (d.source_count != kThreeDays10Hz) state.SkipWithError("wrong sample count");
    benchmark::DoNotOptimize(d);
  }
  state.counters["points"] = static_cast<double>(points);
  state.SetItemsProcessed(state.iterations() * kThreeDays10Hz);
}
BENCHMARK(BM_Decimated)
    ->Arg(2000)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Repetitions(5)
    ->ReportAggregatesOnly(true);

void BM_ReadSamples(benchmark::State& state) {
  QueryFixture& q = Queries();
  auto reader = Check(StoreReader::Open(q.path));
  for (auto _ : state) {
    double sum = 0;
    const auto n = Check(reader->ReadSamples(q.run, {}, [&](std::span<const Sample> b) {
      sum += b.back().theta_x_deg;
      return true;
    }));
    if (n != kThreeDays10Hz) state.SkipWithError("wrong sample count");
    benchmark::DoNotOptimize(sum);
  }
  state.SetItemsProcessed(state.iterations() * kThreeDays10Hz);
}
BENCHMARK(BM_ReadSamples)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_ListGaps(benchmark::State& state) {
  QueryFixture& q = Queries();
  auto reader = Check(StoreReader::Open(q.path));
  for (auto _ : state) {
    auto g = Check(reader->ListGaps(q.run));
    if (g.samples != kThreeDays10Hz || !g.gaps.empty()) state.SkipWithError("wrong gaps");
    benchmark::DoNotOptimize(g);
  }
  state.SetItemsProcessed(state.iterations() * kThreeDays10Hz);
}
BENCHMARK(BM_ListGaps)->Unit(benchmark::kMillisecond)->UseRealTime();

// What a scheduled or manual fit loads: the whole series in memory. Against
// BM_ReadSamples (the same decode without keeping the samples) it shows the
// cost of building the Series (one reservation; it used to reserve per block
// and copy the series once per 1024 samples).
void BM_LoadSeries(benchmark::State& state) {
  QueryFixture& q = Queries();
  auto reader = Check(StoreReader::Open(q.path));
  for (auto _ : state) {
    servodrift::core::Series s = Check(reader->LoadSeries(q.run, {}));
    if (static_cast<std::int64_t>(s.size()) != kThreeDays10Hz) {
      state.SkipWithError("wrong sample count");
    }
    benchmark::DoNotOptimize(s);
  }
  state.SetItemsProcessed(state.iterations() * kThreeDays10Hz);
}
BENCHMARK(BM_LoadSeries)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
