// The one TCP listener of the network servers: the HTTP server
// (net/http_server.h) and the TCP ingest listener (ingest/ingest_server.h)
// each own one (server/ARCHITECTURE.md, "The listener").
//
// A Listener owns the io_context and its I/O threads, binds the acceptor
// (ListenAddress, port 0 for any free port), runs the accept loop on the
// acceptor's strand, and keeps the register of open connections: how many,
// and how many from each client address. It refuses a connection from an
// address that already holds max_connections_per_address itself; every other
// admission rule (a total cap, a reserve, displacing connections still in
// their hello) belongs to the server and is applied in its AcceptHandler,
// which either makes a session of the socket (Connection, then Register) or
// hands it back to Refuse. Shutdown is graceful: stop accepting, tell every
// connection, wait for them to close, then drop the rest.
//
// A session knows nothing of the listener beyond the Connection base: its
// protocol lives in its own type (HTTP in net/http_server.cc, the ingest
// protocol in ingest/ingest_session.h).
#pragma once

#include <atomic>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <thread>
#include <unordered_map>
#include <vector>

#include "core/result.h"
#include "net/listen.h"

namespace servodrift::server {

class Gauge;
class ReasonCounter;

// Why a connection was refused: the `reason` label of the servers' refusal
// counters (metrics/metrics.h), a fixed set so the label stays bounded.
enum class RefusalReason {
  kMaxConnectionsPerAddress,  // the client's address holds max_connections_per_address
  kMaxConnections,            // the server's total cap (HTTP: and its reserve) is full
  kReservedOnly,              // HTTP: a reserved connection whose request is not reserved
  kMaxPendingHellos,          // ingest: max_pending_hellos wait, none could be displaced
  kEvicted,                   // ingest: still waiting for its hello, displaced by a newcomer
  kShutdown,                  // accepted while the server drains
};

// The label value: "max_connections_per_address", "max_connections",
// "reserved_only", "max_pending_hellos", "evicted", "shutdown".
constexpr std::string_view RefusalReasonName(RefusalReason r) {
  switch (r) {
    case RefusalReason::kMaxConnectionsPerAddress:
      return "max_connections_per_address";
    case RefusalReason::kMaxConnections:
      return "max_connections";
    case RefusalReason::kReservedOnly:
      return "reserved_only";
    case RefusalReason::kMaxPendingHellos:
      return "max_pending_hellos";
    case RefusalReason::kEvicted:
      return "evicted";
    case RefusalReason::kShutdown:
      return "shutdown";
  }
  return "unknown";
}

struct ListenerOptions {
  ListenAddress listen{"127.0.0.1", 0};
  int io_threads = 1;  // ≥ 1
  // Open connections from one client address at most; beyond: Refuse. 0: no
  // limit (ServerLimits::max_connections_per_address).
  std::size_t max_connections_per_address = 0;
  // Written to a refused connection before it is closed, over plain TCP only
  // (a TLS client could not read it: the connection just closes).
  std::string refusal;
  bool tls = false;
  // Optional, must outlive the listener: open connections (registered ones)
  // and connections refused (by Refuse), by RefusalReasonName.
  Gauge* connections = nullptr;
  ReasonCounter* refused = nullptr;
  std::string name = "listener";  // in log lines ("http", "ingest")
};

class Listener {
 public:
  using tcp = boost::asio::ip::tcp;

  // Base of a session the listener counts. Its destructor takes it off the
  // register (any thread). The session keeps itself alive by its pending
  // operations; the listener holds only weak references.
  class Connection {
   public:
    Connection() = default;
    virtual ~Connection();
    Connection(const Connection&) = delete;
    Connection& operator=(const Connection&) = delete;

    // Server shutdown: stop taking new work, finish what was received, close.
    // Called on any thread, at most once; must not block.
    virtual void NotifyShutdown() = 0;
    // The drain period is over: close now. Any thread; must not block.
    virtual void Abort() = 0;

    // The client's IP address as registered ("" unknown).
    const std::string& remote() const { return remote_; }

   private:
    friend class Listener;
    Listener* listener_ = nullptr;
    std::string remote_;
  };

  // Called on the acceptor's strand for every connection accepted and not
  // refused for its address (kMaxConnectionsPerAddress) or the drain
  // (kShutdown), with the client's IP address as text (IPv4 for
  // an IPv4-mapped IPv6 peer; "" unknown). The socket's executor is a strand
  // of its own. Must make a session (and Register it) or call Refuse; must
  // not block.
  using AcceptHandler = std::function<void(tcp::socket socket, std::string remote)>;

  Listener(ListenerOptions options, AcceptHandler on_accept);
  // Shutdown(0) if still running.
  ~Listener();
  Listener(const Listener&) = delete;
  Listener& operator=(const Listener&) = delete;

  // Binds, listens and starts the I/O threads. Returns the bound address (the
  // actual port when options.listen.port was 0). Error "listen_failed" (with
  // the OS reason). Call once.
  core::Result<ListenAddress> Start();

  // Counts `c` (against `remote`) until it is destroyed. Any thread.
  void Register(const std::shared_ptr<Connection>& c, std::string remote);

  // Writes options.refusal (plain TCP), shuts the sending side and closes.
  // Counts in options.refused under `reason`. Does not block (the write is
  // non-blocking: a full send buffer drops the refusal).
  void Refuse(tcp::socket& socket, RefusalReason reason) const;

  // Open (registered) connections now; from one address now. Any thread.
  std::size_t live() const;
  std::size_t from_address(const std::string& remote) const;
  // The open connections (those still alive).
  std::vector<std::shared_ptr<Connection>> Connections() const;

  // True once Shutdown has begun.
  bool stopping() const { return stopping_.load(); }

  // Graceful stop: closes the acceptor, calls NotifyShutdown on every open
  // connection, waits up to `drain` for all to close; if some are still
  // open, logs, calls Abort on them and waits up to 200 ms more; then stops
  // the I/O threads. Idempotent. Must not be called from an I/O thread.
  void Shutdown(std::chrono::milliseconds drain);

 private:
  void DoAccept();
  void OnAccept(const boost::system::error_code& ec, tcp::socket socket);
  void Unregister(Connection* c);

  ListenerOptions options_;
  AcceptHandler on_accept_;
  std::atomic<bool> stopping_{false};
  mutable std::mutex mu_;
  std::condition_variable changed_;
  std::unordered_map<Connection*, std::weak_ptr<Connection>> connections_;  // guarded by mu_
  std::unordered_map<std::string, std::size_t> per_address_;                // guarded by mu_
  std::mutex stop_mu_;                                                      // serialises Shutdown
  bool started_ = false;
  bool stopped_ = false;
  // Destroyed first (reverse declaration order): sessions that die with the
  // context's handlers still find the register above alive.
  boost::asio::io_context ioc_;
  std::optional<boost::asio::executor_work_guard<boost::asio::io_context::executor_type>> work_;
  tcp::acceptor acceptor_;
  std::vector<std::thread> threads_;
};

}  // namespace servodrift::server
