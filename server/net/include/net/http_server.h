// The HTTP/1.1 server of `servodrift serve` (Boost.Beast, asynchronous, in
// the style of Beast's advanced_server), kept out of this header so that only
// http_server.cc compiles Beast.
//
// Accepting, the I/O threads, the connection register and the drain are the
// listener's (net/listener.h, shared with the ingest listener).
//
// Per connection: a session on its own strand, `expires_after(read_timeout)`
// before every read and write (a slow client is cut off without stalling
// others), a fresh parser per request with the header and body limits (413
// "payload_too_large" / 431 "header_too_large", then close), keep-alive, one
// request at a time (a pipelined request waits until the previous answer is
// written, so at most one pending response per connection).
//
// Admission (limits in net/listen.h): a connection from an address that
// already holds max_connections_per_address gets a 503 and is closed. Up to
// max_connections connections are served normally; the next
// reserved_connections are accepted into a reserve: they must send their
// request head within 2 s (or read_timeout, if shorter), and only a request
// `reserved_request` accepts (health probes, admin calls) is answered, with
// Connection: close; anything else gets the 503. Beyond both a new
// connection gets a 503 at once and is closed. A response with a `stream`
// and stream_poll > 0 (Server-Sent Events) takes one of max_streams slots
// (none free: 503 "too_many_streams") and a 64 KiB send buffer; each of
// its chunks must be written within stream_write_timeout, else the
// connection is dropped (a client that stopped reading).
//
// TLS (options.tls set): every connection is TLS, nothing else is spoken.
// The handshake runs under read_timeout like a read (a client that connects
// and never handshakes is cut off; one that speaks plain HTTP fails the
// handshake and is closed); a connection beyond max_connections is closed
// without the 503, which it could not read. On close the server sends
// close_notify and waits at most a second for the client's.
//
// Requests are handed to a RequestHandler, a plain function of Request →
// Response (see net/router.h) that never sees a socket. It runs on an I/O
// thread and must not block for long: heavy work goes to a worker pool and
// replies later, from any thread.
#pragma once

#include <chrono>
#include <cstddef>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "core/result.h"
#include "net/listen.h"
#include "net/router.h"

namespace servodrift::server {

struct Metrics;
class TlsContext;

// Handles one request and calls `reply` exactly once (now or later, from any
// thread). Exceptions thrown by the call are caught: 500 and a log line.
using RequestHandler = std::function<void(Request req, Reply reply)>;

struct HttpServerOptions {
  ListenAddress listen{"127.0.0.1", 0};
  ServerLimits limits;
  int io_threads = 1;  // ≥ 1
  // Server TLS context (MakeServerTlsContext); null: plain HTTP.
  std::shared_ptr<TlsContext> tls;
  // Whether a request on a reserved connection is served (see above);
  // called on an I/O thread, must be quick. Null: none is.
  std::function<bool(const Request&)> reserved_request;
  // Peers (IP addresses as text, e.g. "127.0.0.1" for a local reverse
  // proxy) whose X-Real-IP header names the client: Request::remote is that
  // header's address when it parses as one. Connection limits still count
  // the peer's own address. Empty: the peer is the client.
  std::vector<std::string> trusted_proxies;
};

class HttpServer {
 public:
  // `metrics` (optional) must outlive the server: live_connections and
  // connections_refused are kept there.
  HttpServer(HttpServerOptions options, RequestHandler handler, Metrics* metrics = nullptr);
  // Shutdown(0) if still running, then joins the I/O threads.
  ~HttpServer();
  HttpServer(const HttpServer&) = delete;
  HttpServer& operator=(const HttpServer&) = delete;

  // Binds, listens and starts the I/O threads. Returns the bound address (the
  // actual port when options.listen.port was 0). Error "listen_failed" (with
  // the OS reason). Call once.
  core::Result<ListenAddress> Start();

  // Graceful stop: closes the acceptor, closes idle keep-alive connections,
  // lets requests already received finish and answer (with Connection:
  // close), waits up to `drain` for every connection to close, then stops the
  // I/O threads (connections still open are dropped). Idempotent. Must not be
  // called from an I/O thread. Replies that arrive after it returns are
  // discarded, provided the server object still exists: stop whatever may
  // still reply (worker pools, the ingest writer) before destroying it.
  void Shutdown(std::chrono::milliseconds drain);

  // Open connections now.
  std::size_t live_connections() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace servodrift::server
