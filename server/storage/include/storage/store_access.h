// How the application rooms (api, campaigns, reports) reach the store: a
// read on a reader connection, and a write through the single writer whose
// result arrives after its COMMIT (server/ARCHITECTURE.md, "Reading and
// writing the store"). One copy of each, so every caller gets the in-memory
// case, the commit check and the full-queue retry the same way.
#pragma once

#include <chrono>
#include <cstddef>
#include <functional>
#include <future>
#include <memory>
#include <optional>
#include <thread>
#include <utility>

#include "core/result.h"
#include "storage/ingest_writer.h"
#include "storage/sqlite.h"
#include "storage/store.h"

namespace servodrift::server {

// True when `writer`'s database has no second connection (":memory:", or no
// path): reads then run on the writer's own connection.
inline bool ReadsShareWriterConnection(const IngestWriter& writer) {
  return writer.db_path().empty() || writer.db_path() == ":memory:";
}

// Runs fn(StoreReader&) and returns its value: on `reader`, which is opened
// on writer.db_path() when null and kept there for the next call; or, for an
// in-memory database, on the writer's connection between group commits
// (IngestWriter::WithStore; `reader` is not used). fn's result type R must
// be constructible from core::Error: a failed open is returned as R(error)
// (sqlite_cantopen, schema_too_old). Any thread but the writer's; one thread
// at a time per `reader`.
template <typename F>
auto ReadStore(IngestWriter& writer, std::unique_ptr<StoreReader>& reader, F&& fn)
    -> decltype(fn(std::declval<StoreReader&>())) {
  using R = decltype(fn(std::declval<StoreReader&>()));
  if (ReadsShareWriterConnection(writer)) {
    // (Not std::optional<R>: GCC 12 warns falsely, -Wfree-nonheap-object.)
    R out = core::Error{core::ErrorCode::kInternal, "the read did not run"};
    writer.WithStore([&](Store& s) { out = fn(s.reader()); });
    return out;
  }
  if (!reader) {
    auto opened = StoreReader::Open(writer.db_path());
    if (!opened) return R(opened.error());
    reader = std::move(opened).value();
  }
  return fn(*reader);
}

// Queues op(Store&) → core::Result<T> as one writer job (IngestWriter::
// TrySubmit, carrying `samples` samples for the queue's bound). After the
// group transaction, done(core::Result<T>) gets op's result once it is
// committed, or the commit's error (then nothing op wrote is stored), on the
// writer thread: it must not block. Returns false — nothing queued, `done`
// never called — when the writer refuses the job (queue full, stopping).
// op and done must be copyable (std::function). Thread-safe.
template <typename T, typename Op, typename Done>
bool SubmitWrite(IngestWriter& writer, Op op, Done done, std::size_t samples = 0) {
  auto result = std::make_shared<std::optional<core::Result<T>>>();
  return writer.TrySubmit(
      [result, op = std::move(op)](Store& s) mutable { result->emplace(op(s)); },
      [result, done = std::move(done)](const Status& commit) mutable {
        if (!commit) return done(core::Result<T>(commit.error()));
        if (!*result)
          return done(
              core::Result<T>(core::Error{core::ErrorCode::kInternal, "the write did not run"}));
        done(std::move(**result));
      },
      samples);
}

// How WriteAndWait waits for room in a full writer queue.
struct WriteWait {
  // Longest time the submission is retried; then "queue_full".
  std::chrono::milliseconds max_wait{10'000};
  std::chrono::milliseconds retry{20};  // between attempts
  // Waits up to the given time before the next attempt and returns true when
  // the caller is stopping (then "stopped"). Empty: sleeps, never stops.
  std::function<bool(std::chrono::milliseconds)> pause;
};

// SubmitWrite, then waits for the commit and returns op's result. Errors:
// op's, the commit's, "queue_full" when the writer refused the job for
// wait.max_wait, "stopped" when wait.pause said so. Blocks: any thread but
// the writer's.
template <typename T, typename Op>
core::Result<T> WriteAndWait(IngestWriter& writer, Op op, const WriteWait& wait = {}) {
  auto promise = std::make_shared<std::promise<core::Result<T>>>();
  std::future<core::Result<T>> committed = promise->get_future();
  const auto deadline = std::chrono::steady_clock::now() + wait.max_wait;
  while (!SubmitWrite<T>(writer, op,
                         [promise](core::Result<T> r) { promise->set_value(std::move(r)); })) {
    if (std::chrono::steady_clock::now() >= deadline) {
      return core::Error{core::ErrorCode::kQueueFull, "the writer did not take the job"};
    }
    if (wait.pause) {
      if (wait.pause(wait.retry))
        return core::Error{core::ErrorCode::kStopped, "stopping: the write was not made"};
    } else {
      std::this_thread::sleep_for(wait.retry);
    }
  }
  return committed.get();
}

}  // namespace servodrift::server
