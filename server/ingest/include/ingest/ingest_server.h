// The TCP line-protocol ingest listener of `servodrift serve`. The wire
// protocol is wire/ingest_protocol.h; the protocol of a connection, without a
// socket, is IngestSession (ingest/ingest_session.h); this is the I/O.
//
// Boost.Asio, as the HTTP server: the accept loop, the I/O threads, the
// connection register and the graceful drain are net/listener.h's; a
// connection per socket on its own strand, kept alive by its pending
// operations, feeds its session.
//
// Per connection:
//  * Hello (line 1) within limits.read_timeout of the connect, at most
//    kMaxHelloBytes. It is checked by an IngestWriter job, so it is
//    serialised with the writes: by run — the run's token, the run must exist
//    and be active; by table — the table's token, then OpenOrResumeRun. The
//    answer {"ok":true,...} is sent only after that job's COMMIT. A wrong
//    token and an unknown run (or table) get the same refusal, so ids cannot
//    be probed; every refusal is followed by a close.
//  * Data: lines are parsed on the strand (ParseSampleLine) into a pending
//    batch. At most one InsertSamples job per connection is in flight; while
//    it is, reading goes on until the pending batch holds
//    max_pending_samples lines (samples + bad lines; one read chunk of 64 KiB
//    may overshoot it), then stops until the job completes — TCP
//    backpressure. A full writer queue (TrySubmit false) also stops reading;
//    the submit is retried every few ms. After the job's COMMIT the
//    connection writes the batch's error lines in line order, then one ack
//    (see ingest_protocol.h for count/lines). Parse errors with no samples to
//    commit are sent at once, with an ack that advances `lines` only.
//  * A sample line over kMaxSampleLineBytes is reported as an error line and
//    skipped up to its newline (never buffered beyond the limit).
//  * Idle timeout: a connection that sends nothing (blank lines count) for
//    idle_timeout while the server waits for data gets its final ack and is
//    closed. A write that does not complete within limits.read_timeout (a
//    client that does not read its acks) closes the connection.
//  * Client EOF (half-close): pending complete lines are committed and
//    acked, then the server closes. A last line without its newline is not
//    stored (the client resends it after reconnecting).
//  * A failed InsertSamples (run finished meanwhile, SQLite error) or a
//    failed COMMIT: one error line for every line of the failed batch (a
//    sample line gets the storage error; a bad line its own error), no ack,
//    and the connection is closed. Nothing uncommitted is ever acked.
//  * Admission: a connection from an address that already holds
//    limits.max_connections_per_address gets {"ok":false,"error":"too many
//    connections","retry_ms":…} and is closed. Connections that have not
//    sent their hello line yet are capped on their own (max_pending_hellos)
//    and have hello_timeout (or read_timeout, if shorter) to send it. When
//    a new connection finds max_connections or max_pending_hellos reached
//    and some connections are still waiting for their hello, the oldest of
//    those is refused (with retry_ms) to make room; with none waiting, the
//    new connection gets the refusal. So clients that connect and never
//    send a hello cannot keep an authenticated feed out: they are dropped
//    for newcomers, and streams that said hello are never displaced.
//  * Failed hellos (a wrong token, an unknown run or table) count against
//    the address in `auth_limiter`; a hello from a blocked address is
//    refused with retry_ms before its token is checked.
//
// Closing is graceful: after the last message the server shuts down its
// sending side and discards input for up to a second (so that unread client
// data does not turn the close into a reset that could destroy acks the
// client has not read yet).
//
// TLS (options.tls set): every connection is TLS, nothing else is spoken.
// The handshake comes before the hello and counts against the hello deadline
// (limits.read_timeout from the connect); a failed handshake (a plain-text
// client, a client that rejects the certificate) closes the connection. The
// close is TLS's: close_notify, then up to a second for the client's.
// Beyond max_connections the connection is closed without the refusal line,
// which a TLS client could not read.
#pragma once

#include <chrono>
#include <cstddef>
#include <functional>
#include <memory>

#include "core/result.h"
#include "net/listen.h"

namespace servodrift::server {

class AuthFailureLimiter;
class IngestWriter;
struct Metrics;
class TlsContext;

struct IngestServerOptions {
  ListenAddress listen{"127.0.0.1", 0};
  // read_timeout: the hello deadline and the per-write timeout;
  // max_connections: the cap. The HTTP body/header limits do not apply.
  ServerLimits limits;
  std::chrono::milliseconds idle_timeout{600'000};  // data phase, no input
  std::size_t max_pending_samples = 8192;           // per connection, see above
  int io_threads = 1;                               // ≥ 1
  // Called on the writer thread after a batch that stored new samples of
  // `run_id` was committed (the scheduler's Poke). Must not block.
  std::function<void(std::int64_t run_id)> on_committed;
  // Server TLS context (MakeServerTlsContext); null: plain TCP.
  std::shared_ptr<TlsContext> tls;
  // Connections that have not sent their hello line, at most (see above).
  std::size_t max_pending_hellos = 64;
  // A table hello for an unknown gyro serial opens a run without new_gyro
  // (CheckHello).
  bool auto_create_gyros = false;
  std::chrono::milliseconds hello_timeout{5'000};  // from the connect
  // Failed-hello rate limit per client address (net/auth_limiter.h),
  // optional and shareable with the HTTP router.
  std::shared_ptr<AuthFailureLimiter> auth_limiter;
};

class IngestServer {
 public:
  // `writer` must outlive the server; `metrics` (optional) too: it keeps the
  // ingest_connections gauge, the ingest refusal counters and the samples_*
  // counters (as the HTTP POST does).
  IngestServer(IngestServerOptions options, IngestWriter* writer, Metrics* metrics = nullptr);
  // Shutdown(0) if still running, then waits until every job this server
  // submitted has completed (the writer must be running or stopped).
  ~IngestServer();
  IngestServer(const IngestServer&) = delete;
  IngestServer& operator=(const IngestServer&) = delete;

  // Binds, listens and starts the I/O threads. Returns the bound address (the
  // actual port when options.listen.port was 0). Error "listen_failed" (with
  // the OS reason). Call once.
  core::Result<ListenAddress> Start();

  // Graceful stop: closes the acceptor; every connection stops reading,
  // submits its pending complete lines, waits for its jobs, writes their
  // error lines and acks, and closes. Waits up to `drain` for all
  // connections to close, then stops the I/O threads (connections still
  // open are dropped; their data may be committed without an ack). Returns
  // without waiting for the writer beyond `drain`, so it must be called
  // while the IngestWriter still runs, before IngestWriter::Stop().
  // Idempotent. Must not be called from an I/O thread or a writer callback.
  void Shutdown(std::chrono::milliseconds drain);

  // Open connections now (including those still in the hello).
  std::size_t live_connections() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace servodrift::server
